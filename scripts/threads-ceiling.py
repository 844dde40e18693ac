#!/usr/bin/env python3
"""The two-thread speed-up at 24k tets against what this machine's cores allow.

    scripts/threads-ceiling.py [--rounds N] [--integrator explicit|implicit|both] BUILD_DIR

The virtual CPUs of a cloud machine are not equally fast, nor steadily so: on the machine this
project is measured on, one of its two cores has run the same one-thread step 5-40 % slower
than the other, in spells. A speed-up "against one thread" then depends on the core that
thread had, and two threads cannot beat 1 + t_fast / t_slow however well the work is split.

Each round runs BUILD_DIR/tests/bf_bench's Threads<Integrator>Step at 24,576 tets three times,
in turn, each in its own process (so that no spinning OpenMP worker shares a core with the
one-thread run): one thread pinned to core A (taskset), one thread pinned to core B, and two
threads unpinned, as a user runs them. Per round it prints

    t_A, t_B, t_2           the mean step times (ms)
    speedup                 min(t_A, t_B) / t_2, against the faster core
    ceiling                 min(t_A, t_B) (1 / t_A + 1 / t_B): the speed-up of a perfect split
                            by speed, with no waiting and no serial work
    efficiency              (1 / (1 / t_A + 1 / t_B)) / t_2 = speedup / ceiling

and the medians over the rounds. The three runs of a round are seconds apart, so the machine's
drift between them is a part of the noise; more rounds make the medians steadier.
"""

import argparse
import os
import re
import statistics
import subprocess
import sys

LINE = re.compile(r"^BM_Threads\w+Step/tets:24000/threads:(\d)/\S+\s+([0-9.]+) (us|ms)")


def run(exe, integrator, threads, cpu):
    name = integrator.capitalize()
    cmd = [exe, f"--benchmark_filter=Threads{name}Step/tets:24000/threads:{threads}/"]
    if cpu is not None:
        cmd = ["taskset", "-c", str(cpu)] + cmd
    out = subprocess.run(cmd, check=True, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                         text=True).stdout
    for line in out.splitlines():
        m = LINE.match(line)
        if m:
            value = float(m.group(2))
            return value / 1000.0 if m.group(3) == "us" else value
    sys.exit(f"{' '.join(cmd)}: no result line in\n{out}")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--integrator", choices=["explicit", "implicit", "both"], default="both")
    ap.add_argument("build")
    args = ap.parse_args()
    exe = os.path.join(args.build, "tests", "bf_bench")
    cpus = sorted(os.sched_getaffinity(0))
    if len(cpus) < 2:
        sys.exit("threads-ceiling.py: needs two cores to run on")
    a, b = cpus[0], cpus[1]
    kinds = ["explicit", "implicit"] if args.integrator == "both" else [args.integrator]
    for kind in kinds:
        speedups, ceilings, effs = [], [], []
        print(f"{kind} step, 24,576 tets: t_cpu{a}, t_cpu{b}, t_2 threads (ms)")
        for r in range(args.rounds):
            ta = run(exe, kind, 1, a)
            tb = run(exe, kind, 1, b)
            t2 = run(exe, kind, 2, None)
            fast = min(ta, tb)
            ideal = 1.0 / (1.0 / ta + 1.0 / tb)
            speedups.append(fast / t2)
            ceilings.append(fast / ideal)
            effs.append(ideal / t2)
            print(f"  round {r + 1}: {ta:.3f} {tb:.3f} {t2:.3f}  speedup {speedups[-1]:.3f}"
                  f"  ceiling {ceilings[-1]:.3f}  efficiency {effs[-1]:.3f}")
        print(f"  median: speedup {statistics.median(speedups):.3f}  ceiling "
              f"{statistics.median(ceilings):.3f}  efficiency {statistics.median(effs):.3f}")


if __name__ == "__main__":
    main()
