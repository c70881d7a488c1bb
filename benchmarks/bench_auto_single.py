"""Benchmark: one posture of the 3-PUU with ``segments: auto`` links against the lumped model
(issue 13's cost target: auto within 5x), at the nine cases of docs/validation.md (Q0, Q1, Q2 x
prescribed displacements (d, d, d, 0, 0, 0), d = 0.5, 2, 5 mm).

Two timings per case, on the compiled (numba) backend after a warm-up call: ``interleaved``
(the lumped model's and auto's calls alternate, ``--repeat`` each: neither runs with the other's
caches cold or warm), and ``back-to-back`` (``--repeat`` calls of one, then of the other: the
usual benchmark loop, which favours the shorter call). Medians in microseconds, the ratio auto /
lumped per case and the median of the nine ratios. Run: python benchmarks/bench_auto_single.py
[--repeat 40]
"""

import argparse
import platform
import time
from pathlib import Path

import numpy as np

import pkmstiff

ROOT = Path(__file__).resolve().parents[1]
POINTS = {"Q0": (0.0, 0.0, 0.0), "Q1": (-73.65,) * 3, "Q2": (126.35,) * 3}


def interleaved(f, g, repeat):
    """Medians (s) of ``repeat`` calls each of f and g, alternating."""
    tf, tg = [], []
    for _ in range(repeat):
        t = time.perf_counter()
        f()
        tf.append(time.perf_counter() - t)
        t = time.perf_counter()
        g()
        tg.append(time.perf_counter() - t)
    return float(np.median(tf)), float(np.median(tg))


def back_to_back(f, repeat):
    """Median (s) of ``repeat`` consecutive calls of f."""
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        f()
        times.append(time.perf_counter() - t)
    return float(np.median(times))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=40)
    args = ap.parse_args()
    pkmstiff.set_backend("numba")
    lumped = pkmstiff.load(ROOT / "examples" / "orthoglide_3puu.yaml")
    auto = pkmstiff.load(ROOT / "examples" / "orthoglide_3puu_links.yaml")
    print(f"{platform.processor() or platform.machine()}, numba backend, one posture, median of "
          f"{args.repeat}\n")
    print("| d (mm) | point | segments | lumped us | auto us | x (interleaved) | lumped us | "
          "auto us | x (back-to-back) |")
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|")
    ratios = {"interleaved": [], "back-to-back": []}
    for d in (0.5, 2.0, 5.0):
        delta = np.array([d, d, d, 0.0, 0.0, 0.0])
        for name, q in POINTS.items():
            pl, pa = lumped.posture(np.array(q)), auto.posture(np.array(q))

            def f():
                return lumped.loaded(pl, displacement=delta)

            def g():
                return auto.loaded(pa, displacement=delta)

            f(), g()
            a, b = interleaved(f, g, args.repeat)
            c, e = back_to_back(f, args.repeat), back_to_back(g, args.repeat)
            ratios["interleaved"].append(b / a)
            ratios["back-to-back"].append(e / c)
            n = int(g().discretisation.segments)
            print(f"| {d} | {name} | {n} | {1e6 * a:.0f} | {1e6 * b:.0f} | {b / a:.2f} | "
                  f"{1e6 * c:.0f} | {1e6 * e:.0f} | {e / c:.2f} |")
    print("\nmedian of the nine ratios: " + ", ".join(
        f"{k} {np.median(v):.2f}x" for k, v in ratios.items()))


if __name__ == "__main__":
    main()
