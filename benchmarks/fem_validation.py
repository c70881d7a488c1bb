"""Validation of pkmstiff's loaded mode against a geometrically nonlinear frame FEM (OpenSees).

The reference is tests/frame_fem.py: the 3-PUU Orthoglide (examples/orthoglide_3puu.yaml) as
corotational Euler-Bernoulli beams, U joints as axles free in torsion (their axes turn with the
bodies), the platform displaced by delta_t = (d, d, d, 0, 0, 0) in load steps (Newton). For
d = 0.5, 2, 5 mm at Q0 = (0, 0, 0), Q1 = (-73.65,)*3, Q2 = (126.35,)*3 mm it prints markdown tables:

1. the FEM's and pkmstiff's (lumped model: one 6-dof spring per link) wrenches, the force error
   |F - F_fem| / |F_fem| (force part of the wrench), the translational loaded compliance error
   (largest entry error of inv(K^F[:3, :3]) over its largest entry) and pkmstiff's ``stable``;
2. the same errors with the links as ``link`` elements of n = 2, 4, 8, 16 segments (springs at
   the segments' middles, alternating rotation orders: pkmstiff.transforms.segment_spring), and split
   by hand into n = 4, 16 pairs ``fixed: {tx: L/n}`` + spring at the segment tip
   (``frame_fem.split_links``, "tip n");
3. the same with ``segments: auto`` links (examples/orthoglide_3puu_links.yaml, the same robot),
   with the number of segments chosen;
4. the time of pkmstiff's loaded solve (equilibrium + loaded stiffness) per posture for each n
   and for auto, and of the FEM.

Needs openseespy (pip install 'openseespy>=3.5'; Debian's libblas3 liblapack3 libgfortran5).
Run: python benchmarks/fem_validation.py [--elements 32] [--splits 2 4 8 16]
"""

import argparse
import copy
import sys
import time
from pathlib import Path

import numpy as np

import pkmstiff
from pkmstiff.robotfile import read_robot_dict

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
import frame_fem  # noqa: E402  (tests/frame_fem.py, the FEM reference)

POSTURES = {"Q0": (0.0, 0.0, 0.0), "Q1": (-73.65,) * 3, "Q2": (126.35,) * 3}
DISPLACEMENTS = (0.5, 2.0, 5.0)


def errors(wrench, K, fem):
    """(force error, translational compliance error) of pkmstiff's wrench (6,) and K^F (6x6)
    against a frame_fem.FemResult."""
    f_err = np.linalg.norm(wrench[:3] - fem.wrench[:3]) / np.linalg.norm(fem.wrench[:3])
    C, C_fem = np.linalg.inv(K[:3, :3]), np.linalg.inv(fem.stiffness)
    return float(f_err), float(np.abs(C - C_fem).max() / np.abs(C_fem).max())


def with_segments(links, n):
    """The robot dict of orthoglide_3puu_links.yaml with its link elements in ``n`` segments."""
    data = copy.deepcopy(links)
    for element in data["chains"][0]["elements"]:
        if "link" in element:
            element["link"]["segments"] = n
    return data


def timed_loaded(robot, position, displacement, repeat=3):
    """pkmstiff's loaded solve and its time (s): the median of ``repeat`` calls after a warm-up
    call (kernels compiled)."""
    posture = robot.posture(np.array(position))
    res = robot.loaded(posture, displacement=displacement)
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        robot.loaded(posture, displacement=displacement)
        times.append(time.perf_counter() - t)
    return res, float(np.median(times))


def fmt_wrench(w):
    """The force and moment of a symmetric case: (f_x, f_y, f_z) are equal along (1, 1, 1), so
    print f_x and m_x, and the spread between the three components."""
    spread = max(np.ptp(w[:3]), np.ptp(w[3:]))
    return f"({w[0]:.2f}, {w[3]:.2f})" + (f" spread {spread:.1g}" if spread > 1e-3 else "")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--elements", type=int, default=32, help="FEM elements per link")
    parser.add_argument("--splits", type=int, nargs="*", default=[2, 4, 8, 16],
                        help="segments of the link elements (midpoint springs)")
    parser.add_argument("--tip-splits", type=int, nargs="*", default=[4, 16],
                        help="links split by hand into fixed + spring pairs (springs at the tips)")
    args = parser.parse_args()
    if frame_fem.ops is None:
        sys.exit(f"openseespy cannot be imported: {frame_fem.IMPORT_ERROR}")
    pkmstiff.set_backend("numba")
    data = read_robot_dict(ROOT / "examples" / "orthoglide_3puu.yaml")
    links = read_robot_dict(ROOT / "examples" / "orthoglide_3puu_links.yaml")
    robots = {1: pkmstiff.robot_from_dict(data)}
    for n in args.tip_splits:
        robots[f"tip {n}"] = pkmstiff.robot_from_dict(frame_fem.split_links(data, n))
    for n in args.splits:
        robots[n] = pkmstiff.robot_from_dict(with_segments(links, n))
    robots["auto"] = pkmstiff.robot_from_dict(links)

    rows, split_rows, times, fem_times = [], [], {n: [] for n in robots}, []
    for d in DISPLACEMENTS:
        delta = [d, d, d, 0.0, 0.0, 0.0]
        for name, q in POSTURES.items():
            t = time.perf_counter()
            fem = frame_fem.solve(data, q, delta, elements_per_link=args.elements)
            fem_times.append(time.perf_counter() - t)
            errs, stable = {}, {}
            for n, robot in robots.items():
                res, dt = timed_loaded(robot, q, delta)
                times[n].append(dt)
                errs[n] = errors(res.wrench, res.stiffness, fem)
                stable[n] = bool(res.stable)
                if n == 1:
                    lumped = res
                if n == "auto":
                    chosen = (f"{int(res.discretisation.segments)}, est. "
                              f"{100 * float(res.discretisation.estimated_error):.2g}")
            f_err, c_err = errs[1]
            rows.append(f"| {d} | {name} | {fmt_wrench(fem.wrench)} | {fmt_wrench(lumped.wrench)} "
                        f"| {100 * f_err:.2f} | {100 * c_err:.2f} | {bool(lumped.stable)} |")
            cells = " | ".join(f"{100 * errs[n][0]:.3g} / {100 * errs[n][1]:.3g}"
                               + (f" ({chosen})" if n == "auto" else "")
                               + ("" if stable[n] else " (unstable)") for n in robots)
            split_rows.append(f"| {d} | {name} | {cells} |")

    print(f"FEM: {args.elements} corotational elements per link, 10 load steps, Newton "
          f"(tol {frame_fem.NEWTON_TOL:g} x L), stiff parts {frame_fem.RIGID_FACTOR:g} x the "
          "stiffest link; K^F by central differences.\n")
    print("Displacement (d, d, d, 0, 0, 0); wrenches as (f_x, m_x) (N, N mm; f_x = f_y = f_z, "
          "m_x = m_y = m_z by symmetry); errors in %.\n")
    print("| d (mm) | posture | FEM wrench | pkmstiff (lumped) | force error % | "
          "compliance error % | stable |")
    print("|---|---|---|---|---|---|---|")
    print("\n".join(rows))
    print("\nForce / compliance error (%) with links in n segments (n = 1: the lumped model; "
          "n: link elements; tip n: split by hand, springs at the segment tips; auto: segments: "
          "auto, the number chosen and its estimated error (%) in parentheses; '(unstable)': "
          "pkmstiff's stable is False):\n")
    print("| d (mm) | posture | "
          + " | ".join((f"n = {n}" if isinstance(n, int) else n) for n in robots) + " |")
    print("|---|---|" + "---|" * len(robots))
    print("\n".join(split_rows))
    print("\nTime per posture (ms), median over the 9 cases of the median of 3 calls "
          "(equilibrium + loaded stiffness; FEM: one call, with its 6 extra solves for K^F):\n")
    print("| model | " + " | ".join((f"n = {n}" if isinstance(n, int) else n) for n in robots)
          + " | FEM |")
    print("|---|" + "---|" * (len(robots) + 1))
    print("| ms | " + " | ".join(f"{1e3 * np.median(times[n]):.3g}" for n in robots)
          + f" | {1e3 * np.median(fem_times):.3g} |")
    base = np.array(times[1])
    print("| x lumped (median of the 9 ratios) | " + " | ".join(
        f"{np.median(np.array(times[n]) / base):.3g}" for n in robots)
          + f" | {np.median(np.array(fem_times) / base):.3g} |")


if __name__ == "__main__":
    main()
