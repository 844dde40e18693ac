#!/usr/bin/env python3
"""The two-thread speed-up at 24k tets against what this machine's cores allow.

    scripts/threads-ceiling.py [--rounds N] [--integrator explicit|implicit|both] [--tets 24000|100000] BUILD_DIR

The two virtual CPUs of a cloud machine are not two steady, equal cores. On the machine this
project is measured on they have been, within one hour, two cores on different dies (a cache
line's round trip between them 510 ns, two compute-bound processes each as fast as one alone)
and two hyperthreads of one core (100 ns, each process 30 % slower beside the other, and two
copies of the one-thread step each 1.7 times slower); and one core has run the same step
5-40 % slower than the other, in spells. A speed-up "against one thread" then depends on what
the two threads had, and no split of the work can beat what two independent processes get.

Each round runs BUILD_DIR/tests/bf_bench's Threads<Integrator>Step at 24,576 tets (--tets 100000:
the explicit step's 105,456-tet box), each run
in its own process (so that no spinning OpenMP worker shares a core with a one-thread run):
one thread pinned to core A (taskset), one thread pinned to core B, one thread on A and one on
B at the same time (two processes), and two threads unpinned, as a user runs them. Per round:

    a, b          the one-thread step alone on core A, on core B (ms)
    a2, b2        the same, the two processes running side by side (ms)
    t2            the two-thread step (ms)
    speedup       min(a, b) / t2, against the faster core alone
    ceiling       min(a, b) (1 / a2 + 1 / b2): the speed-up two threads would reach if they
                  lost nothing to waiting, serial work or the split, each running as fast as
                  a one-thread process beside another
    efficiency    (1 / (1 / a2 + 1 / b2)) / t2 = speedup / ceiling

and the medians over the rounds. The runs of a round are seconds apart, so the machine's drift
between them is a part of the noise; more rounds make the medians steadier.
"""

import argparse
import os
import re
import statistics
import subprocess
import sys

LINE = re.compile(r"^BM_Threads\w+Step/tets:\d+/threads:(\d)/\S+\s+([0-9.]+) (us|ms)")


def command(exe, integrator, threads, cpu, tets=24000):
    name = integrator.capitalize()
    cmd = [exe, f"--benchmark_filter=Threads{name}Step/tets:{tets}/threads:{threads}/"]
    return cmd if cpu is None else ["taskset", "-c", str(cpu)] + cmd


def result(cmd, out):
    for line in out.splitlines():
        m = LINE.match(line)
        if m:
            value = float(m.group(2))
            return value / 1000.0 if m.group(3) == "us" else value
    sys.exit(f"{' '.join(cmd)}: no result line in\n{out}")


def run(*cmds):
    """Runs the commands side by side; their step times in ms."""
    procs = [subprocess.Popen(c, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
             for c in cmds]
    outs = [p.communicate()[0] for p in procs]
    for c, p, o in zip(cmds, procs, outs):
        if p.returncode != 0:
            sys.exit(f"{' '.join(c)} failed:\n{o}")
    return [result(c, o) for c, o in zip(cmds, outs)]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--integrator", choices=["explicit", "implicit", "both"], default="both")
    ap.add_argument("--tets", type=int, choices=[24000, 100000], default=24000,
                    help="box size (100000: explicit only, the benchmark has no such implicit case)")
    ap.add_argument("build")
    args = ap.parse_args()
    exe = os.path.join(args.build, "tests", "bf_bench")
    cpus = sorted(os.sched_getaffinity(0))
    if len(cpus) < 2:
        sys.exit("threads-ceiling.py: needs two cores to run on")
    a, b = cpus[0], cpus[1]
    kinds = ["explicit", "implicit"] if args.integrator == "both" else [args.integrator]
    if args.tets != 24000:
        if args.integrator == "implicit":
            sys.exit("threads-ceiling.py: the implicit step is benchmarked at 24,000 tets only")
        kinds = ["explicit"]
    size = {24000: "24,576", 100000: "105,456"}[args.tets]
    for kind in kinds:
        speedups, ceilings, effs = [], [], []
        print(f"{kind} step, {size} tets (ms): a = core {a} alone, b = core {b} alone, "
              "a2, b2 side by side, t2 two threads")
        for r in range(args.rounds):
            ta, = run(command(exe, kind, 1, a, args.tets))
            tb, = run(command(exe, kind, 1, b, args.tets))
            ta2, tb2 = run(command(exe, kind, 1, a, args.tets), command(exe, kind, 1, b, args.tets))
            t2, = run(command(exe, kind, 2, None, args.tets))
            fast = min(ta, tb)
            ideal = 1.0 / (1.0 / ta2 + 1.0 / tb2)
            speedups.append(fast / t2)
            ceilings.append(fast / ideal)
            effs.append(ideal / t2)
            print(f"  round {r + 1}: a {ta:.3f} b {tb:.3f} a2 {ta2:.3f} b2 {tb2:.3f} t2 {t2:.3f}"
                  f"  speedup {speedups[-1]:.3f}  ceiling {ceilings[-1]:.3f}"
                  f"  efficiency {effs[-1]:.3f}")
        print(f"  median: speedup {statistics.median(speedups):.3f}  ceiling "
              f"{statistics.median(ceilings):.3f}  efficiency {statistics.median(effs):.3f}")


if __name__ == "__main__":
    main()
