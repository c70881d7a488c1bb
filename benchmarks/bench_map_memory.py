"""Benchmark: peak memory of a large stiffness map streamed to disk (``stiffness_map(out=PATH)``).

Evaluates the 3-PUU Orthoglide (examples/orthoglide_3puu.yaml) on a box grid of N points over its
nominal cube Q1..Q2 (every point reachable), keeping the full 6x6 compliance and stiffness matrices
(float64 unless --float32), streamed to a .npz file, and reports the peak resident memory of the
process (``resource.getrusage(RUSAGE_SELF).ru_maxrss``, a high-water mark): after the imports and a
warm-up map of 8 points (which does the lazy imports), after building the grid, after the map, and
after its summary (the statistics read the file in blocks); also the times and the file size. The
in-memory results the file replaces would take N x storage_per_point(...) bytes. Finally it checks
a random sample of the map against an in-memory map of the same points, bit for bit.

Run, on an otherwise idle machine (one thread):
    OPENBLAS_NUM_THREADS=1 nice -n 10 python benchmarks/bench_map_memory.py [N] [--dir /tmp]
N defaults to 10^6 (about 75 s and 0.7 GB of disk here); 10^7 takes about 13 minutes and 7.1 GB.
The file is deleted at the end unless --keep. --in-memory runs the map without ``out`` (results in
memory) and saves it, for comparison.
"""

from __future__ import annotations

import argparse
import os
import platform
import resource
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
CUBE = (-73.65, 126.35)   # the 3-PUU's nominal cube Q1..Q2 (mm), per axis


def peak_mb() -> float:
    """Peak resident set size of this process so far, MB (ru_maxrss is in kB on Linux)."""
    kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return kb / 1024 if sys.platform != "darwin" else kb / 2**20


def current_mb() -> float:
    """Current resident set size, MB (Linux /proc; NaN elsewhere)."""
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024
    except OSError:
        pass
    return float("nan")


def grid_shape(n: int) -> tuple:
    """(nx, ny, nz) with nx * ny * nz == n, as close to a cube as divisors allow."""
    nx = next(k for k in range(max(1, round(n ** (1 / 3))), 0, -1) if n % k == 0)
    rest = n // nx
    ny = next(k for k in range(max(1, round(rest ** 0.5)), 0, -1) if rest % k == 0)
    return nx, ny, rest // ny


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("n", nargs="?", type=float, default=1e6, help="number of points (default 1e6)")
    ap.add_argument("--store", choices=("indices", "compliance"), default="compliance",
                    help="matrices kept: none, or compliance and stiffness (default)")
    ap.add_argument("--float32", action="store_true", help="store float32 (default float64)")
    ap.add_argument("--chunk", type=int, default=None, help="points per chunk (default 1024)")
    ap.add_argument("--dir", default="/tmp", help="directory of the output file (default /tmp)")
    ap.add_argument("--keep", action="store_true", help="keep the output file")
    ap.add_argument("--in-memory", action="store_true",
                    help="compute in memory (no out=) and save afterwards, for comparison")
    ap.add_argument("--robot", default=str(ROOT / "examples" / "orthoglide_3puu.yaml"))
    args = ap.parse_args()

    import pkmstiff
    from pkmstiff.maps import DEFAULT_CHUNK, box_grid, stiffness_map, storage_per_point

    n = int(args.n)
    robot = pkmstiff.load(args.robot)
    matrices = ("compliance", "stiffness") if args.store == "compliance" else ()
    dtype = "float32" if args.float32 else "float64"
    chunk = args.chunk or DEFAULT_CHUNK
    stiffness_map(robot, box_grid(*CUBE, *CUBE, *CUBE, 2), matrices=matrices, dtype=dtype)
    rss_imports = peak_mb()   # the lazy imports (scipy, ...) done by a warm-up map of 8 points
    shape = grid_shape(n)
    grid = box_grid(*CUBE, *CUBE, *CUBE, shape)
    rss_grid = peak_mb()
    path = Path(args.dir) / f"bench_map_memory_{os.getpid()}.npz"
    stored = n * storage_per_point(matrices=matrices, dtype=dtype)

    print(f"robot: {robot.name}; machine: {platform.machine()} {platform.processor()}, "
          f"{os.cpu_count()} CPUs, Python {platform.python_version()}, numpy {np.__version__}, "
          f"OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS', 'unset')}")
    print(f"map: {n} points (box {' x '.join(map(str, shape))}), matrices {list(matrices)}, "
          f"{dtype}, chunk {chunk}, {'in memory, then saved' if args.in_memory else 'streamed'} "
          f"to {path}")
    print(f"results a map keeps in memory without streaming: {stored / 1e9:.3g} GB "
          f"({stored / n:.0f} B per point)")
    print(f"peak RSS after imports and a warm-up map of 8 points: {rss_imports:.0f} MB")
    print(f"peak RSS after the grid:  {rss_grid:8.0f} MB   "
          f"(points: {grid.points.nbytes / 1e6:.0f} MB)")
    try:
        t0 = time.perf_counter()
        if args.in_memory:
            m = stiffness_map(robot, grid, matrices=matrices, dtype=dtype, chunk=chunk)
            m.save(path)
        else:
            m = stiffness_map(robot, grid, matrices=matrices, dtype=dtype, chunk=chunk, out=path)
        t_map = time.perf_counter() - t0
        rss_map = peak_mb()
        t0 = time.perf_counter()
        summary = m.summary()
        t_summary = time.perf_counter() - t0
        rss_summary = peak_mb()
        print(f"peak RSS after the map:   {rss_map:8.0f} MB   (+{rss_map - rss_grid:.0f} MB; "
              f"current {current_mb():.0f} MB); {t_map:.1f} s, {t_map / n * 1e6:.1f} us per point")
        print(f"peak RSS after summary(): {rss_summary:8.0f} MB   ({t_summary:.1f} s)")
        print(f"file: {path.stat().st_size / 1e9:.3g} GB")
        print(summary)
        rng = np.random.default_rng(0)
        idx = np.sort(rng.choice(n, size=min(n, 2000), replace=False))
        ref = stiffness_map(robot, grid.points[idx], matrices=matrices, dtype=dtype, chunk=chunk)
        sub = m.subset(idx)
        same = all(np.array_equal(getattr(sub, g)[k], getattr(ref, g)[k], equal_nan=True)
                   for g in ("indices", "vectors", "matrices") for k in getattr(ref, g))
        same &= np.array_equal(sub.status, ref.status)
        print(f"a sample of {len(idx)} points recomputed in memory: "
              f"{'identical bit for bit' if same else 'DIFFERENT'}")
        if not same:
            sys.exit(1)
    finally:
        if not args.keep:
            path.unlink(missing_ok=True)


if __name__ == "__main__":
    main()
