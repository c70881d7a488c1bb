"""Benchmark: ``pkmstiff map`` of the 3-PUU's cube end to end from the shell, against the peer loop.

Runs, as a user would (a fresh process each, process start and imports included, the kernels in
numba's cache: run ``pkmstiff compile`` once before),

    pkmstiff map examples/orthoglide_3puu.yaml --box -73.65 126.35 -73.65 126.35 -73.65 126.35 \\
        --n N --no-progress [--workers W] [--no-continuation] -o OUT.npz

for each combination of workers (1 and every core) and continuation (on, off), ``--repeat`` times,
and prints the median wall time per point with the peer loop's per-posture time
(benchmarks/peer_pinocchio.py, measured in the same run) and their ratio. Run:
    python benchmarks/bench_map.py [--n 61] [--repeat 3]
"""

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))


def shell_map(n, workers, continuation, out):
    """Wall seconds of one ``pkmstiff map`` process."""
    cmd = [shutil.which("pkmstiff") or "pkmstiff", "map", str(ROOT / "examples" / "orthoglide_3puu.yaml"),
           "--box", "-73.65", "126.35", "-73.65", "126.35", "-73.65", "126.35", "--n", str(n),
           "--no-progress", "--workers", str(workers), "-o", str(out)]
    if not continuation:
        cmd.append("--no-continuation")
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")
    t = time.perf_counter()
    subprocess.run(cmd, check=True, capture_output=True, env=env)
    return time.perf_counter() - t


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=61)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--peer", type=int, default=300)
    args = ap.parse_args()

    import pkmstiff
    from peer_pinocchio import Peer, points, time_per_posture
    from pkmstiff.maps.run import default_workers

    robot = pkmstiff.load(ROOT / "examples" / "orthoglide_3puu.yaml")
    peer = Peer(robot)
    t_peer = time_per_posture(peer, points(args.peer), 5)
    cores = default_workers()
    N = args.n ** 3
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "map.npz"
        shell_map(5, 1, True, out)                       # numba's cache warm, files in the OS cache
        for workers in sorted({1, cores}):
            for continuation in (True, False):
                times = [shell_map(args.n, workers, continuation, out) for _ in range(args.repeat)]
                rows.append((workers, continuation, float(np.median(times))))
    print(f"pkmstiff map, {args.n}^3 = {N:,} points, end to end from the shell (median of "
          f"{args.repeat}); peer loop {t_peer * 1e6:.1f} us/posture; {cores} cores\n")
    print("| workers | continuation | wall s | us/point | peer / this |")
    print("|---:|---|---:|---:|---:|")
    for workers, continuation, t in rows:
        print(f"| {workers} | {'on' if continuation else 'off'} | {t:.2f} | {t / N * 1e6:.2f} | "
              f"{t_peer / (t / N):.1f} |")


if __name__ == "__main__":
    main()
