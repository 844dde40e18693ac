#!/usr/bin/env python3
"""Draws the speed/accuracy trade of `fracture-sim study`: error against cost (CPU seconds per
simulated second), log-log, one panel per problem and one curve per integrator.

Usage: plot-trade.py trade.csv trade.png

Unstable rows are left out (the axis label says how many). An error of exactly 0 (the reference run
itself, or a piece count equal to the reference's) cannot sit on a log axis: it is drawn as a
hollow marker on the panel's floor, half the smallest non-zero error. Each curve joins an
integrator's runs in order of cost, keeping only the runs that no cheaper run beats (its
Pareto front); every run is also a dot.
"""
import csv
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

STYLE = {
    "explicit": ("tab:blue", "o", "explicit (this project)"),
    "explicit_controlled": ("tab:purple", "v", "explicit, error control (this project)"),
    "implicit": ("tab:orange", "s", "implicit (this project)"),
    "implicit_corotational": ("tab:red", "D", "implicit, corotational element (this project)"),
    "bullet_neohookean": ("tab:green", "^", "Bullet 3.24 FEM (neo-Hookean, implicit)"),
}
TITLES = {
    "bar_wave": "bar: first longitudinal period vs 2L/c",
    "cantilever": "cantilever: static tip vs Euler-Bernoulli+shear",
    "slab_bounce": "slab drop: bounce height vs finest explicit",
    "slab_breakable": "breakable slab: pieces vs finest explicit",
}


def main(argv):
    if len(argv) != 3:
        sys.stderr.write(__doc__)
        return 2
    with open(argv[1], newline="") as f:
        rows = list(csv.DictReader(f))
    problems = [p for p in TITLES if any(r["problem"] == p for r in rows)]
    if not problems:
        sys.stderr.write("plot-trade.py: no rows in %s\n" % argv[1])
        return 1
    cols = 2 if len(problems) > 1 else 1
    nrows = (len(problems) + cols - 1) // cols
    fig, axes = plt.subplots(nrows, cols, figsize=(5.2 * cols, 3.8 * nrows), squeeze=False)
    for ax, prob in zip(axes.flat, problems):
        left_out = 0
        positive = [float(r["error"]) for r in rows
                    if r["problem"] == prob and r["stable"] == "1" and float(r["error"]) > 0]
        floor = 0.5 * min(positive) if positive else 1e-3
        for integ, (colour, marker, label) in STYLE.items():
            pts, zeros = [], []
            for r in rows:
                if r["problem"] != prob or r["integrator"] != integ:
                    continue
                err, cost = float(r["error"]), float(r["cpu_s_per_sim_s"])
                if r["stable"] != "1" or cost <= 0:
                    left_out += 1
                    continue
                (pts if err > 0 else zeros).append((cost, max(err, floor)))
            if zeros:
                ax.scatter([c for c, _ in zeros], [e for _, e in zeros], facecolors="none",
                           edgecolors=colour, marker=marker, s=30)
            pts += zeros
            if not pts:
                continue
            pts.sort()
            front, best = [], float("inf")
            for c, e in pts:
                if e < best:
                    front.append((c, e))
                    best = e
            ax.scatter([c for c, _ in pts], [e for _, e in pts], color=colour, marker=marker, s=18, alpha=0.5)
            ax.plot([c for c, _ in front], [e for _, e in front], color=colour, marker=marker, label=label)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_title(TITLES[prob], fontsize=9)
        note = ("%d unstable not drawn; " % left_out if left_out else "") + "hollow: error 0"
        ax.set_xlabel("CPU s per simulated s   (%s)" % note, fontsize=8)
        ax.set_ylabel("relative error")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    for ax in list(axes.flat)[len(problems):]:
        ax.axis("off")
    fig.tight_layout()
    fig.savefig(argv[2], dpi=80)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
