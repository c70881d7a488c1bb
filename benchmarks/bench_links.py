"""Benchmark: the cost of discretised links in the loaded mode, 3-PUU Orthoglide (issue 13).

The lumped model (examples/orthoglide_3puu.yaml), the same robot with its foot arm and leg as
``link`` elements of n = 2, 4, 8, 16 segments, and with ``segments: auto``
(examples/orthoglide_3puu_links.yaml), on the compiled (numba) backend: a batch of postures on a
grid of the cube [-73.65, 126.35]^3 mm and one posture (Q2), for prescribed displacements
(d, d, d, 0, 0, 0), d = 0.5 and 2 mm (5 mm fails to converge in one step at corners of the grid). Medians of repeated calls after a warm-up, microseconds per
posture and the ratio to the lumped model in the same run; for auto, the numbers of segments it
chose. Run: python benchmarks/bench_links.py [--repeat 5] [--n 4]
"""

import argparse
import copy
import platform
import time
from pathlib import Path

import numpy as np

import pkmstiff
from pkmstiff.robotfile import read_robot_dict

ROOT = Path(__file__).resolve().parents[1]


def with_segments(n):
    """The 3-PUU file with its two beam links as ``link: {spring, segments: n}``."""
    data = copy.deepcopy(read_robot_dict(ROOT / "examples" / "orthoglide_3puu_links.yaml"))
    for element in data["chains"][0]["elements"]:
        if "link" in element:
            element["link"]["segments"] = n
    return pkmstiff.robot_from_dict(data)


def median_time(fn, repeat):
    fn()
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return float(np.median(times)), out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--n", type=int, default=4, help="grid points per axis (n^3 postures)")
    args = ap.parse_args()
    pkmstiff.set_backend("numba")
    robots = {"lumped": pkmstiff.load(ROOT / "examples" / "orthoglide_3puu.yaml")}
    for n in (2, 4, 8, 16):
        robots[f"n = {n}"] = with_segments(n)
    robots["auto"] = pkmstiff.load(ROOT / "examples" / "orthoglide_3puu_links.yaml")
    g = np.linspace(-73.65, 126.35, args.n)
    grid = np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1).reshape(-1, 3)
    print(f"{platform.processor() or platform.machine()}, numba backend, {len(grid)} postures "
          f"(grid {args.n}^3) and one (Q2), median of {args.repeat}\n")
    print("| d (mm) | model | batch us/posture | x lumped | one posture us | x lumped | "
          "auto: segments chosen |")
    print("|---|---|---:|---:|---:|---:|---|")
    for d in (0.5, 2.0):
        delta = [d, d, d, 0.0, 0.0, 0.0]
        base = None
        for name, robot in robots.items():
            batch = robot.posture(grid)
            one = robot.posture([126.35] * 3)
            tb, res = median_time(lambda: robot.loaded(batch, displacement=delta), args.repeat)
            t1, _ = median_time(lambda: robot.loaded(one, displacement=delta), args.repeat)
            tb, t1 = 1e6 * tb / len(grid), 1e6 * t1
            if base is None:
                base = (tb, t1)
            chosen = ""
            if res.discretisation is not None:
                values, counts = np.unique(res.discretisation.segments, return_counts=True)
                chosen = ", ".join(f"{int(v)}: {int(c)}" for v, c in zip(values, counts))
            print(f"| {d} | {name} | {tb:.0f} | {tb / base[0]:.1f} | {t1:.0f} | "
                  f"{t1 / base[1]:.1f} | {chosen} |")


if __name__ == "__main__":
    main()
