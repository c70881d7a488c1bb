"""The ``pkmstiff`` command: argument parsing and printing only; every result comes from the library.

Errors of the library (:class:`pkmstiff.PkmstiffError`) are printed as one line, without a traceback,
and the command exits with status 2 (bad input) or 3 (numerical failure).
"""

from __future__ import annotations

import argparse
import json
import re
import sys

import numpy as np

from . import __version__
from .errors import ConvergenceError, NumericalError, PkmstiffError, SingularStiffnessError

__all__ = ["main", "build_parser"]


def _finite(text: str) -> float:
    """argparse type: a finite float (nan and inf are refused with a usage error)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not np.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be a finite number, got {text!r}")
    return value


def _int_range(minimum: int = 1, maximum: int | None = None):
    """argparse type factory: an integer in [minimum, maximum] written in decimal digits; 0 or a
    negative count, 2.5, nan, 1e3 and numbers too long to read are usage errors (exit 2)."""
    def parse(text: str) -> int:
        digits = text.strip().lstrip("+-")
        if not digits.isdigit():
            raise argparse.ArgumentTypeError(f"not an integer: {text[:40]!r}")
        if len(digits) > 30:
            raise argparse.ArgumentTypeError(f"too large: an integer of {len(digits)} digits"
                                             + (f" (at most {maximum})" if maximum else ""))
        value = int(text)
        if value < minimum:
            raise argparse.ArgumentTypeError(f"must be at least {minimum}, got {value}")
        if maximum is not None and value > maximum:
            raise argparse.ArgumentTypeError(f"must be at most {maximum}, got {value}")
        return value

    parse.__name__ = "integer"
    return parse


#: argparse type: a count (an integer >= 1)
_positive_int = _int_range(1)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="pkmstiff",
        description="Stiffness analysis of parallel and serial manipulators (virtual joint method).")
    parser.add_argument("--version", action="version", version=f"pkmstiff {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    a = sub.add_parser("analyze", help="Cartesian stiffness and compliance at one platform pose",
                       description="Inverse kinematics, then the unloaded Cartesian stiffness "
                                   "(bordered system, eq. 9) at one platform pose.")
    a.add_argument("robot", help="robot file (format pkmstiff/1)")
    a.add_argument("--at", nargs=3, type=_finite, required=True, metavar=("X", "Y", "Z"),
                   help="tool point position in the world frame (robot file length unit)")
    a.add_argument("--rotation", nargs=3, type=_finite, default=(0.0, 0.0, 0.0),
                   metavar=("RX", "RY", "RZ"),
                   help="platform orientation as a rotation vector in rad (default 0 0 0)")
    load = a.add_mutually_exclusive_group()
    load.add_argument("--displacement", nargs=6, type=_finite, metavar=("DX", "DY", "DZ", "RX", "RY", "RZ"),
                      help="loaded mode, prescribed platform displacement (length unit; rotation "
                           "vector in rad, applied in the world frame)")
    load.add_argument("--wrench", nargs=6, type=_finite, metavar=("FX", "FY", "FZ", "MX", "MY", "MZ"),
                      help="loaded mode, prescribed external wrench at the tool point (world frame)")
    a.add_argument("--method", choices=("newton", "fixed-point"), default="newton",
                   help="equilibrium solver of the loaded mode (default newton; fixed-point is the "
                        "paper's eq. 14-15 scheme)")
    a.add_argument("--steps", type=_positive_int, default=None, metavar="N",
                   help="load steps of the loaded mode, a positive integer (default 1 for a "
                        "displacement, 5 for a wrench)")
    a.add_argument("--json", action="store_true", help="print the result as JSON")
    a.set_defaults(run=_analyze)
    for register in _command_modules():
        register(sub)
    _accept_negative_numbers(parser)
    return parser


#: what argparse takes for a negative number rather than an option: with exponents (-1e3, -2.5E-4)
_NEGATIVE_NUMBER = re.compile(r"^-(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?$")


def _accept_negative_numbers(parser) -> None:
    """Let every (sub)parser read ``-1e3`` as a number (argparse's own pattern knows only -12 and
    -1.5, so ``--wrench -1e3 0 0 0 0 0`` would fail with "expected 6 arguments")."""
    parser._negative_number_matcher = _NEGATIVE_NUMBER
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for child in action.choices.values():
                _accept_negative_numbers(child)


def _command_modules():
    """``register(subparsers)`` functions of the commands that live in their own modules (each
    imports its heavy dependencies only when run)."""
    from importlib import import_module

    names = ("cli_fea", "cli_identify", "cli_map", "cli_sweep", "cli_report", "cli_paper")
    return [import_module(f".{name}", __package__).register for name in names]


def _matrix_lines(M, scale=1.0, width=10, digits=4):
    """Rows of a matrix as text; entries below 1e-12 of the largest (round-off) print as 0."""
    M = np.asarray(M) * scale
    M = np.where(np.abs(M) < 1e-12 * np.abs(M).max(), 0.0, M)
    return ["  ".join(f"{v:{width}.{digits}g}" for v in row) for row in M]


def _analysis(robot, position, rotation):
    posture = robot.posture(np.array(position), np.array(rotation))
    return posture, robot.stiffness(posture)


def _analysis_json(robot, posture, result) -> dict:
    singular = bool(result.singular)
    return {
        "robot": robot.name,
        "units": dict(robot.units),
        "pose": {"position": posture.position[0].tolist(), "rotation": posture.rotation[0].tolist()},
        "stiffness": result.stiffness.tolist(),
        "compliance": None if singular else result.compliance.tolist(),
        "rank": int(result.rank),
        "unconstrained": result.unconstrained[0].tolist() if singular else [],
        "chains": [
            {"name": chain.name,
             "actuated": posture.actuated(chain.name).tolist(),
             "passive": posture.passive(chain.name).tolist(),
             "stiffness": cs.stiffness[0].tolist()}
            for chain, cs in zip(robot.chains, result.chains)
        ],
    }


def _print_analysis(robot, posture, result, out):
    from .stiffness import describe_twist

    L, F = robot.units["length"], robot.units["force"]
    p, r = posture.position[0], posture.rotation[0]
    print(f"{robot.name}", file=out)
    print(f"pose: position ({', '.join(f'{v:g}' for v in p)}) {L}, "
          f"rotation ({', '.join(f'{v:g}' for v in r)}) rad", file=out)
    for chain in robot.chains:
        act = ", ".join(f"{v:.6g}" for v in posture.actuated(chain.name))
        pas = ", ".join(f"{v:.6g}" for v in posture.passive(chain.name))
        print(f"  chain {chain.name}: actuated [{act}]  passive [{pas}]", file=out)
    print(f"\nCartesian stiffness K (rows Fx Fy Fz Mx My Mz; columns tx ty tz rx ry rz)\n"
          f"  units {F}/{L} (force/translation), {F}/rad and {F} (coupling), {F} {L}/rad (moment/rotation)", file=out)
    for line in _matrix_lines(result.stiffness):
        print("  " + line, file=out)
    print(f"  rank {int(result.rank)}", file=out)
    if bool(result.singular):
        print("\nThe stiffness matrix is singular (manipulator singularity): no compliance.\n"
              "Unconstrained twist directions:", file=out)
        for d in result.unconstrained[0]:
            print(f"  {describe_twist(d)}", file=out)
        return
    C = result.compliance
    print("\nCartesian compliance C = K^-1", file=out)
    for line in _matrix_lines(C):
        print("  " + line, file=out)
    print(f"\n  k_tran x 1e4 [{L}/{F}]{'':18s}k_rot x 1e7 [rad/({F} {L})]", file=out)
    for lt, lr in zip(_matrix_lines(C[:3, :3], 1e4, 8, 3), _matrix_lines(C[3:, 3:], 1e7, 8, 3)):
        print(f"  {lt:36s}{lr}", file=out)


def _loaded_json(robot, loaded) -> dict:
    try:
        compliance = loaded.compliance.tolist()
    except SingularStiffnessError:
        compliance = None
    out = {
        "displacement": loaded.displacement.tolist(),
        "wrench": loaded.wrench.tolist(),
        "stiffness": loaded.stiffness.tolist(),
        "compliance": compliance,
        "stable": bool(loaded.stable),
        "method": loaded.method,
        "iterations": int(loaded.iterations),
        "residual": float(loaded.residual),
        "min_eigenvalue": float(loaded.min_eigenvalue),
        "weakest_direction": loaded.weakest_direction.tolist(),
        "chains": [
            {"name": c.name,
             "wrench": c.wrench[0].tolist(),
             "passive": c.passive[0].tolist(),
             "springs": c.springs[0].tolist(),
             "iterations": int(c.iterations[0])}
            for c in loaded.chains
        ],
    }
    if loaded.curve is not None:
        out["curve"] = [{"load_factor": s.load_factor, "wrench": s.wrench.tolist(),
                         "displacement": s.displacement.tolist(), "stable": bool(s.stable)}
                        for s in loaded.curve]
    return out


#: the solvers' relative accuracy behind a computed compliance: the posture (IK) and the loaded
#: equilibrium are solved to 1e-10 of the length scale / relative (their default tolerances)
_SOLVE_ACCURACY = 1e-10


def _change_threshold(*matrices) -> float:
    """Fraction of a block's largest entry below which an entry's relative change is not printed.

    An entry c of a computed compliance carries an absolute error of about kappa * delta * M,
    where M is the largest entry of its block, delta the relative accuracy of the solves behind it
    (the IK of the posture and the loaded equilibrium, 1e-10; round-off, about eps, is far
    smaller) and kappa the condition number of the equilibrated compliance D C D
    (D = diag(C)^-1/2; scale-free, 1 at the Orthoglide's isotropic Q0, 71 at its Q2). Its change
    ratio after/before - 1 is then uncertain by about kappa * delta * M / |c|; requiring that to be
    at most 1 % (a change printed to the nearest 0.01 % is then right in its leading digits) gives
    |c| >= 100 * kappa * delta * M. The floor 1e-6 (about 100 sqrt(eps)) is two orders below
    what the table's 3 significant digits of the block can show, and hides entries that are zero
    by symmetry but come out at ~1e-9 M (the Gough-Stewart example's x-z coupling at
    (0, 0, 600): 4e-9 M, a "change" of +14,920,000 %): such ratios mean nothing.
    """
    kappa = 1.0
    for C in matrices:
        C = np.asarray(C, dtype=float)
        d = np.sqrt(np.abs(np.diag(C)))
        if not np.all(d > 0) or not np.all(np.isfinite(C)):
            return np.inf                           # no accuracy to speak of: print no change
        kappa = max(kappa, float(np.linalg.cond(C / np.outer(d, d))))
    return max(1e-6, 100.0 * kappa * _SOLVE_ACCURACY)


def _relative_change(before, after, threshold=1e-6):
    """Element-wise after / before - 1 as text ('+12.34%'); '-' where |before| is below
    ``threshold`` times the block's largest entry (see :func:`_change_threshold`)."""
    before, after = np.asarray(before, dtype=float), np.asarray(after, dtype=float)
    small = ~(np.abs(before) >= threshold * np.abs(before).max())
    rel = np.where(small, 0.0, after / np.where(small, 1.0, before) - 1.0)
    return ["  ".join("       -" if z else f"{100 * v:+7.2f}%" for v, z in zip(r, zs))
            for r, zs in zip(rel, small)]


def _print_loaded(robot, result, loaded, out):
    L, F = robot.units["length"], robot.units["force"]
    d, W = loaded.displacement, loaded.wrench
    print(f"\nLoaded mode ({loaded.method}, {int(loaded.iterations)} iterations, residual "
          f"{float(loaded.residual):.2g}):", file=out)
    print(f"  displacement  ({', '.join(f'{v:.6g}' for v in d[:3])}) {L}, "
          f"rotation ({', '.join(f'{v:.6g}' for v in d[3:])}) rad", file=out)
    print(f"  wrench        F = ({', '.join(f'{v:.6g}' for v in W[:3])}) {F}, "
          f"M = ({', '.join(f'{v:.6g}' for v in W[3:])}) {F} {L}", file=out)
    for c in loaded.chains:
        w = c.wrench[0]
        print(f"    chain {c.name}: F = ({', '.join(f'{v:.5g}' for v in w[:3])}), "
              f"M = ({', '.join(f'{v:.5g}' for v in w[3:])}), {int(c.iterations[0])} iterations",
              file=out)
    if not bool(loaded.stable):
        from .stiffness import describe_twist

        print(f"  WARNING: the loaded equilibrium is unstable (smallest eigenvalue "
              f"{float(loaded.min_eigenvalue):.4g} along {describe_twist(loaded.weakest_direction)})",
              file=out)
    try:
        C1 = loaded.compliance
    except SingularStiffnessError as exc:
        print(f"  {exc}", file=out)
        return
    C0 = result.compliance
    threshold = _change_threshold(C0, C1)
    blocks = [(f"k_tran x 1e4 [{L}/{F}]", slice(0, 3), 1e4), (f"k_rot x 1e7 [rad/({F} {L})]",
                                                              slice(3, 6), 1e7)]
    for title, b, scale in blocks:
        print(f"\n  {title}\n  {'unloaded':32s}{'loaded':32s}relative change", file=out)
        rows = zip(_matrix_lines(C0[b, b], scale, 8, 3), _matrix_lines(C1[b, b], scale, 8, 3),
                   _relative_change(C0[b, b], C1[b, b], threshold))
        for u, ld, r in rows:
            print(f"  {u:32s}{ld:32s}{r}", file=out)


def _analyze(args, out):
    from .robotfile import load

    robot = load(args.robot)
    posture, result = _analysis(robot, args.at, args.rotation)
    loaded = None
    if args.displacement is not None or args.wrench is not None:
        if result.singular.any():
            raise SingularStiffnessError("the loaded mode needs a non-singular unloaded posture: "
                                         f"the stiffness has rank {int(result.rank)}")
        steps = args.steps if args.steps is not None else (1 if args.displacement is not None
                                                             else 5)
        loaded = robot.loaded(posture, displacement=args.displacement, wrench=args.wrench,
                              steps=steps, method=args.method)
    if args.json:
        doc = _analysis_json(robot, posture, result)
        if loaded is not None:
            doc["loaded"] = _loaded_json(robot, loaded)
        json.dump(doc, out, indent=2, allow_nan=False)
        print(file=out)
    else:
        _print_analysis(robot, posture, result, out)
        if loaded is not None:
            _print_loaded(robot, result, loaded, out)
    return 0


def main(argv=None, out=None) -> int:
    """Entry point of the ``pkmstiff`` command; returns the exit status."""
    out = out or sys.stdout
    args = build_parser().parse_args(argv)
    try:
        return args.run(args, out)
    except BrokenPipeError:  # e.g. piped into `head`
        return 0
    except (ConvergenceError, NumericalError) as exc:
        print(f"pkmstiff: error: {exc}", file=sys.stderr)
        return 3
    except PkmstiffError as exc:
        print(f"pkmstiff: error: {exc}", file=sys.stderr)
        return 2
    except MemoryError:
        # last line of defence: every size the library can predict is checked before the work
        # starts (ResourceLimitError); this catches what could not be predicted
        print("pkmstiff: error: out of memory: the problem is too large for this machine "
              "(use fewer points, a coarser mesh or smaller chunks)", file=sys.stderr)
        return 2
    except RecursionError:
        print("pkmstiff: error: input nested too deeply to be read", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
