#!/usr/bin/env python3
"""Runs the shatter benchmark's 15-frame implicit case in alternating rounds and summarises it.

    scripts/shatter-rounds.py [--rounds N] [--threads T] BUILD_DIR [BUILD_DIR ...]

Each round runs build/tests/bf_shatter_bench once per build directory, in turn, so that the
machine's drift (a third within minutes on a virtual machine) falls on every build alike. Per
build it prints the run means (ms per 1/60 s frame) sorted, their median, the per-frame minimum
and median over the rounds, and the md5 of the frame lines without their times (equal for
builds that compute the same bits).
"""

import argparse
import hashlib
import re
import statistics
import subprocess
import sys

FILTER = "implicit:1/threads:{threads}/frames:15/tick:60"
FRAME = re.compile(r"^frame +(\d+): +([0-9.]+) ms(.*)$")


def run(build, threads):
    exe = f"{build}/tests/bf_shatter_bench"
    out = subprocess.run([exe, f"--benchmark_filter={FILTER.format(threads=threads)}"],
                         check=True, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True).stdout
    times, lines = [], []
    for line in out.splitlines():
        m = FRAME.match(line)
        if m:
            times.append(float(m.group(2)))
            # The bits: the line without its time and without the page-fault count (rusage).
            lines.append(f"frame {int(m.group(1)):2d}:" + re.sub(r", page faults.*", "", m.group(3)))
    if len(times) != 15:
        sys.exit(f"{exe}: expected 15 frame lines, got {len(times)}")
    return times, hashlib.md5(("\n".join(lines) + "\n").encode()).hexdigest()


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rounds", type=int, default=10)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("builds", nargs="+")
    a = ap.parse_args()
    runs = {b: [] for b in a.builds}
    bits = {}
    for r in range(a.rounds):
        for b in a.builds:
            times, digest = run(b, a.threads)
            runs[b].append(times)
            bits.setdefault(b, set()).add(digest)
        print(f"round {r + 1}/{a.rounds}: " +
              "  ".join(f"{b} {sum(runs[b][-1]) / 15:.1f}" for b in a.builds), flush=True)
    for b in a.builds:
        means = sorted(sum(t) / 15 for t in runs[b])
        frames = list(zip(*runs[b]))
        print(f"\n{b}")
        print("  run means, ms:   " + " ".join(f"{m:.1f}" for m in means) +
              f"   (median {statistics.median(means):.2f})")
        print("  frame minima:    " + " ".join(f"{min(f):.1f}" for f in frames))
        print("  frame medians:   " + " ".join(f"{statistics.median(f):.1f}" for f in frames))
        print("  lines md5:       " + ", ".join(sorted(bits[b])))


if __name__ == "__main__":
    main()
