#!/usr/bin/env python3
"""The work of the shatter benchmark's timed frames, in instructions, at the eleven impact points.

Wall-clock figures on this machine drift by a third between spells that last seconds to
minutes, more than most changes to the code move them. The instructions executed are the same
from run to run (the simulation is deterministic), so two builds compare exactly: this runs
`bf_shatter_bench --benchmark_filter=ImpactPoint/ballx_mm:X/` under callgrind (valgrind,
`apt-get install valgrind`), counting only inside btDiscreteDynamicsWorld::stepSimulation
(the approach and the timed frames; not the scene's set-up), two runs at a time.

    scripts/shatter-work.py BUILD_A [BUILD_B] [--points=-40,20] [--jobs 2]

prints per point the instructions, the shards at the end and the CG iterations per solve, and
for two builds the ratio B/A per point, their geometric mean and the sum's ratio. A build is a
CMake build directory holding tests/bf_shatter_bench. Under callgrind a run takes about 12 s.
"""
import argparse
import concurrent.futures
import math
import os
import re
import subprocess
import sys

POINTS = [-40, -30, -20, -10, 0, 10, 20, 30, 40, 50, 60]


def run(build, point):
    binary = os.path.join(build, "tests", "bf_shatter_bench")
    out = subprocess.run(
        ["valgrind", "--tool=callgrind", "--callgrind-out-file=/dev/null",
         "--toggle-collect=*stepSimulation*", binary,
         f"--benchmark_filter=ImpactPoint/ballx_mm:{point}/"],
        capture_output=True, text=True)
    text = out.stdout + out.stderr
    m = re.search(r"Collected : (\d+)", text)
    if not m:
        sys.exit(f"{binary} at {point} mm: no instruction count (is valgrind installed?)\n{text[-2000:]}")
    shards = re.search(r"shards=(\d+)", text)
    its = [float(x) for x in re.findall(r"^frame.*?CG/solve ([\d.]+)", text, re.M)]
    return int(m.group(1)), int(shards.group(1)) if shards else -1, sum(its) / max(1, len(its))


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("builds", nargs="+")
    ap.add_argument("--points", default=",".join(map(str, POINTS)))
    ap.add_argument("--jobs", type=int, default=2)
    a = ap.parse_args()
    points = [int(p) for p in a.points.split(",")]
    jobs = [(b, p) for b in a.builds for p in points]
    with concurrent.futures.ThreadPoolExecutor(a.jobs) as pool:
        results = dict(zip(jobs, pool.map(lambda j: run(*j), jobs)))
    for p in points:
        cells = [f"{results[(b, p)][0] / 1e9:6.3f} G ({results[(b, p)][1]:3d} shards, CG {results[(b, p)][2]:5.1f})"
                 for b in a.builds]
        ratio = f"  B/A {results[(a.builds[1], p)][0] / results[(a.builds[0], p)][0]:.3f}" if len(a.builds) > 1 else ""
        print(f"{p:4d} mm  " + "  ".join(cells) + ratio)
    if len(a.builds) > 1:
        ratios = [results[(a.builds[1], p)][0] / results[(a.builds[0], p)][0] for p in points]
        total = [sum(results[(b, p)][0] for p in points) for b in a.builds[:2]]
        print(f"B/A: geometric mean {math.exp(sum(map(math.log, ratios)) / len(ratios)):.3f}, "
              f"sum {total[1] / total[0]:.3f}, range {min(ratios):.3f}-{max(ratios):.3f}")


if __name__ == "__main__":
    main()
