"""Benchmark: unloaded stiffness of the 3-PUU Orthoglide, batched vs a per-posture Python loop.

Measures, on one core (run with OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1), the medians of repeated
runs over a grid of postures:
  * inverse kinematics (robot.posture),
  * unloaded stiffness and compliance given the postures (robot.stiffness; eq. 9),
  * the same through a Python loop calling the single-posture API once per posture,
and prints postures/s, microseconds per posture and the ratio, for each compute backend (the numba
kernels of ``pkmstiff[fast]`` and the pure-numpy path) in the same run. Run:
    python benchmarks/bench_unloaded.py [--n 30] [--repeat 5] [--loop 300]
"""

import argparse
import platform
import time
from pathlib import Path

import numpy as np

import pkmstiff
from pkmstiff import _backends

ROOT = Path(__file__).resolve().parents[1]


def median_time(fn, repeat):
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return float(np.median(times))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=30, help="grid points per axis (n^3 postures)")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--loop", type=int, default=300, help="postures for the per-posture loop")
    ap.add_argument("--robot", default=str(ROOT / "examples" / "orthoglide_3puu.yaml"))
    args = ap.parse_args()
    robot = pkmstiff.load(args.robot)
    g = np.linspace(-73.65, 126.35, args.n)
    grid = np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1).reshape(-1, 3)
    N = len(grid)
    posture = robot.posture(grid)
    backends = ["numba", "numpy"] if _backends._numba_available() else ["numpy"]
    rows = []
    for backend in backends:
        with pkmstiff.backend(backend):
            robot.stiffness(posture.select(np.arange(3)))  # compile / load the kernels first
            t_ik = median_time(lambda: robot.posture(grid), args.repeat)
            t_k = median_time(lambda: robot.stiffness(posture).compliance, args.repeat)
            few = grid[: args.loop]
            singles = [robot.posture(p) for p in few]
            t_loop = median_time(lambda: [robot.stiffness(s).compliance for s in singles], 3) / len(few)
            t_loop_ik = median_time(lambda: [robot.posture(p) for p in few], 1) / len(few)
        rows += [(f"inverse kinematics [{backend}]", t_ik / N, t_loop_ik),
                 (f"unloaded stiffness + compliance [{backend}]", t_k / N, t_loop)]
    print(f"robot: {robot.name}; machine: {platform.machine()} {platform.processor()}, "
          f"Python {platform.python_version()}, numpy {np.__version__}")
    print(f"{N} postures, median of {args.repeat} runs; per-posture loop over {len(few)} postures")
    print(f"{'step':44s} {'postures/s':>12s} {'us/posture':>11s} {'loop us/posture':>16s} {'speed-up':>9s}")
    for name, t, tl in rows:
        print(f"{name:44s} {1 / t:12.0f} {t * 1e6:11.2f} {tl * 1e6:16.1f} {tl / t:9.1f}")


if __name__ == "__main__":
    main()
