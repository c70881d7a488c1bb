"""Benchmark: loaded equilibrium + loaded stiffness vs unloaded stiffness, 3-PUU Orthoglide.

Grid of 1000 postures (10 x 10 x 10 over the cube [-73.65, 126.35]^3 mm), prescribed displacement
delta_t = (0.5, 0.5, 0.5, 0, 0, 0) (the paper's experiment). Reports the median of repeated runs,
postures per second, microseconds per posture, the ratio loaded / unloaded, and the iterations used
by each solver, for each compute backend (numba kernels, pure numpy) in the same run. Run:
python benchmarks/bench_loaded.py [--repeat 5]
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
        out = fn()
        times.append(time.perf_counter() - t)
    return float(np.median(times)), out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--n", type=int, default=10, help="grid points per axis (n^3 postures)")
    args = ap.parse_args()
    robot = pkmstiff.load(ROOT / "examples" / "orthoglide_3puu.yaml")
    g = np.linspace(-73.65, 126.35, args.n)
    grid = np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1).reshape(-1, 3)
    N = len(grid)
    dt = np.array([0.5, 0.5, 0.5, 0.0, 0.0, 0.0])
    t_ik, posture = median_time(lambda: robot.posture(grid), args.repeat)
    backends = ["numba", "numpy"] if _backends._numba_available() else ["numpy"]
    rows = [("inverse kinematics", t_ik, None, None)]
    for backend in backends:
        with pkmstiff.backend(backend):
            few = posture.select(np.arange(3))
            robot.stiffness(few)  # compile / load the kernels first
            robot.loaded(few, displacement=dt)
            t_un, _ = median_time(lambda: robot.stiffness(posture), args.repeat)
            rows.append((f"unloaded stiffness (eq. 9) [{backend}]", t_un, None, t_un))
            for method in ("newton", "fixed-point"):
                t, res = median_time(lambda: robot.loaded(posture, displacement=dt, method=method),
                                     args.repeat)
                its = np.concatenate([c.iterations for c in res.chains])
                rows.append((f"loaded, {method} (eq. 11 + 21) [{backend}]", t, its, t_un))
    print(f"machine: {platform.processor() or platform.machine()}, Python {platform.python_version()}, "
          f"numpy {np.__version__}; {N} postures, median of {args.repeat}")
    print(f"{'step':46s} {'postures/s':>12s} {'us/posture':>11s} {'x unloaded':>11s}  iterations")
    for name, t, its, t_ref in rows:
        it = "" if its is None else f"median {np.median(its):.0f}, max {its.max()}"
        ratio = "" if t_ref is None else f"{t / t_ref:.1f}"
        print(f"{name:46s} {N / t:12.0f} {t / N * 1e6:11.1f} {ratio:>11s}  {it}")


if __name__ == "__main__":
    main()
