"""Benchmark: pkmstiff against the peer loop (benchmarks/peer_pinocchio.py), in one run.

Measures on one core (run with OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1; the numba batches also
on every core, pkmstiff.get_workers() threads), medians of repeated runs, for the 3-PUU
Orthoglide:
  * the peer loop (closed-form IK, Pinocchio Jacobians, numpy eq. 9) per posture;
  * one posture, ``robot.stiffness(robot.posture(p))``, called once per point in a Python loop
    (and the loaded mode of one posture, ``robot.loaded(posture, displacement=...)``);
  * a batch: IK + stiffness and compliance of N postures in one call; the unloaded stiffness alone
    (postures given); the loaded Newton solve + eq. 21 of 1,000 postures (the prescribed
    displacement (0.5, 0.5, 0.5, 0, 0, 0) mm of bench_loaded.py); a map's unloaded indices
    of the batch (pkmstiff.maps.indices._unloaded_indices: three symmetric 3 x 3 eigenproblems
    a point);
each on both backends (kernels compiled or loaded from numba's cache before timing), and prints a
table with the ratio to the peer. Run:
    OPENBLAS_NUM_THREADS=1 python benchmarks/bench_single.py [--single 2000] [--batch 27000]
"""

import argparse
import platform
import sys
import time
from pathlib import Path

import numpy as np

import pkmstiff
from pkmstiff import _backends

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
ROOT = HERE.parent


def median_per(fn, count, repeat):
    """Median over ``repeat`` runs of fn(), divided by ``count`` (s per item)."""
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return float(np.median(times)) / count


def cube(n):
    g = np.linspace(-73.65, 126.35, n)
    return np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1).reshape(-1, 3)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--single", type=int, default=2000, help="points of the one-posture loop")
    ap.add_argument("--batch", type=int, default=30, help="grid points per axis of the batch")
    ap.add_argument("--loaded", type=int, default=10, help="grid points per axis, loaded batch")
    ap.add_argument("--peer", type=int, default=300, help="points of the peer loop")
    ap.add_argument("--repeat", type=int, default=7)
    args = ap.parse_args()

    from peer_pinocchio import Peer, check, points
    from pkmstiff.maps.indices import _unloaded_indices

    robot = pkmstiff.load(ROOT / "examples" / "orthoglide_3puu.yaml")
    peer = Peer(robot)
    pts = points(max(args.single, args.peer), seed=1)
    check(robot, peer, pts[:20])
    grid, grid_loaded = cube(args.batch), cube(args.loaded)
    dt = [0.5, 0.5, 0.5, 0.0, 0.0, 0.0]
    # this VM's speed drifts over minutes: the peer is timed before, between and after the
    # backends, and every ratio is to the median of those
    peers = [median_per(lambda: peer.loop(pts[:args.peer]), args.peer, args.repeat)]
    rows = []
    backends = ["numba", "numpy"] if _backends._numba_available() else ["numpy"]
    for name in backends:
        with pkmstiff.backend(name):
            posture = robot.posture(grid)                      # compile / load, then time
            robot.stiffness(posture)
            loaded_posture = robot.posture(grid_loaded)
            robot.loaded(loaded_posture, displacement=dt)
            robot.stiffness(robot.posture(pts[0]))
            n_single = args.single if name == "numba" else max(args.single // 20, 50)
            single = pts[:n_single]

            def one_by_one():
                for p in single:
                    robot.stiffness(robot.posture(p))

            def ik_only():
                for p in single:
                    robot.posture(p)

            rows.append(("one posture: IK + stiffness", name,
                         median_per(one_by_one, n_single, args.repeat)))
            rows.append(("one posture: IK alone", name, median_per(ik_only, n_single, args.repeat)))
            one = robot.posture(pts[0])
            rows.append(("one posture: stiffness alone", name,
                         median_per(lambda: [robot.stiffness(one) for _ in range(n_single)],
                                    n_single, args.repeat)))
            n_loaded = max(n_single // 10, 20)
            rows.append(("one posture: loaded Newton + eq. 21 (posture given)", name,
                         median_per(lambda: [robot.loaded(one, displacement=dt)
                                             for _ in range(n_loaded)], n_loaded, args.repeat)))
            # the kernels' batches on one thread, then on every core (pkmstiff.get_workers();
            # the numpy backend has one thread)
            cores = pkmstiff.get_workers()
            for threads in ([1, cores] if name == "numba" and cores > 1 else [1]):
                label = name if name != "numba" else f"numba, {threads} thread(s)"
                with pkmstiff.workers(threads):
                    rows.append((f"batch of {len(grid):,}: IK + stiffness", label,
                                 median_per(lambda: robot.stiffness(robot.posture(grid)),
                                            len(grid), args.repeat)))
                    rows.append((f"batch of {len(grid):,}: unloaded stiffness alone", label,
                                 median_per(lambda: robot.stiffness(posture), len(grid),
                                            args.repeat)))
                    rows.append((f"batch of {len(grid_loaded):,}: loaded Newton + eq. 21",
                                 label, median_per(lambda: robot.loaded(loaded_posture,
                                                                        displacement=dt),
                                                   len(grid_loaded), args.repeat)))
            st = robot.stiffness(posture)
            C, K = st.compliance, st.stiffness
            with _backends.pinned(name):   # as a map pins its backend
                rows.append((f"batch of {len(grid):,}: a map's indices (3 eigenproblems 3 x 3)",
                             name, median_per(lambda: _unloaded_indices(C, K, ()), len(grid),
                                              args.repeat)))
        peers.append(median_per(lambda: peer.loop(pts[:args.peer]), args.peer, args.repeat))
    t_peer = float(np.median(peers))
    rows.insert(0, ("peer loop (per posture; median of "
                    + ", ".join(f"{t * 1e6:.1f}" for t in peers) + " us)", "pinocchio", t_peer))
    print(f"{platform.processor() or platform.machine()}, Python {platform.python_version()}, "
          f"numpy {np.__version__}, {robot.name}; medians of {args.repeat} runs\n")
    print("| what | backend | us/posture | peer / this |")
    print("|---|---|---:|---:|")
    for what, name, t in rows:
        print(f"| {what} | {name} | {t * 1e6:.2f} | {t_peer / t:.1f} |")


if __name__ == "__main__":
    main()
