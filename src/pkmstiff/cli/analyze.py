"""The ``pkmstiff analyze`` command: the Cartesian stiffness and compliance at one platform pose,
and (with ``--displacement``, ``--wrench`` or ``--gravity``) the loaded mode there (library: the
:class:`pkmstiff.Robot` methods ``posture``, ``stiffness`` and ``loaded``)."""

from __future__ import annotations

import numpy as np

from ..errors import SingularStiffnessError
from ..loaded.segments import LINK_TOL
from ._common import angle, dump_json, finite, joint_value, matrix_lines, positive_int

__all__ = ["register", "run"]


def register(subparsers) -> None:
    """Add the ``analyze`` subcommand."""
    a = subparsers.add_parser(
        "analyze", help="Cartesian stiffness and compliance at one platform pose",
        description="Inverse kinematics, then the unloaded Cartesian stiffness "
                    "(bordered system, eq. 9) at one platform pose.")
    a.add_argument("robot", help="robot file (format pkmstiff/1)")
    where = a.add_mutually_exclusive_group(required=True)
    where.add_argument("--at", nargs=3, type=finite, metavar=("X", "Y", "Z"),
                       help="tool point position in the world frame (robot file length unit)")
    where.add_argument("--joints", nargs="+", type=joint_value, metavar="Q",
                       help="instead of --at: the actuated joint values, chain after chain "
                            "(lengths, or angles in rad or e.g. 10deg); the posture by forward "
                            "(serial robot) or direct kinematics (parallel robot)")
    a.add_argument("--rotation", nargs=3, type=angle, default=None,
                   metavar=("RX", "RY", "RZ"),
                   help="with --at: platform orientation as a rotation vector in rad, or e.g. "
                        "90deg (default 0 0 0)")
    load = a.add_mutually_exclusive_group()
    load.add_argument("--displacement", nargs=6, type=finite, metavar=("DX", "DY", "DZ", "RX", "RY", "RZ"),
                      help="loaded mode, prescribed platform displacement (length unit; rotation "
                           "vector in rad, applied in the world frame)")
    load.add_argument("--wrench", nargs=6, type=finite, metavar=("FX", "FY", "FZ", "MX", "MY", "MZ"),
                      help="loaded mode, prescribed external wrench at the tool point (world frame)")
    a.add_argument("--gravity", nargs=3, type=finite, metavar=("GX", "GY", "GZ"),
                   help="loaded mode under gravity (world frame, force unit per mass unit, e.g. "
                        "0 0 -9.81 for N and kg): the weights of the robot file's masses and "
                        "payload, alone or with --wrench or --displacement")
    a.add_argument("--method", choices=("newton", "fixed-point"), default="newton",
                   help="equilibrium solver of the loaded mode (default newton; fixed-point is the "
                        "paper's eq. 14-15 scheme)")
    a.add_argument("--steps", type=positive_int, default=None, metavar="N",
                   help="load steps of the loaded mode, a positive integer (default 1 for a "
                        "displacement, 5 for a wrench)")
    a.add_argument("--link-tol", type=finite, default=LINK_TOL, metavar="TOL",
                   help="relative tolerance of the loaded mode's segments: auto links on the "
                        f"wrench and the loaded compliance (default {LINK_TOL:g}, 1e-8 to 0.1)")
    a.add_argument("--json", action="store_true", help="print the result as JSON")
    a.set_defaults(run=run)


def run(args, out) -> int:
    """Run ``pkmstiff analyze``: print the analysis (text or JSON) on ``out``; exit status 0."""
    from ..robotfile import load

    robot = load(args.robot)
    posture = _posture(robot, args)
    result = robot.stiffness(posture)
    loaded = None
    if args.displacement is not None or args.wrench is not None or args.gravity is not None:
        loaded = _loaded(robot, posture, result, args)
    if args.json:
        dump_json(result.to_dict(loaded=loaded), out)
    else:
        _print_analysis(robot, posture, result, out)
        if loaded is not None:
            _print_loaded(robot, result, loaded, out)
    return 0


def _posture(robot, args):
    """The posture the arguments ask for: inverse kinematics at ``--at`` (and ``--rotation``),
    or forward / direct kinematics at ``--joints``."""
    from ..errors import InputError

    if args.joints is None:
        return robot.posture(np.array(args.at), np.array(args.rotation or (0.0, 0.0, 0.0)))
    if args.rotation is not None:
        raise InputError("--rotation goes with --at; with --joints the platform pose follows "
                         "from the joint values", argument="rotation")
    joints = [(c, v) for c in robot.chains for v in c.actuated]
    if len(args.joints) != len(joints):
        per = ", ".join(f"{c.name}: {len(c.actuated)}" for c in robot.chains[:12])
        raise InputError(f"--joints needs {len(joints)} values, one per actuated joint, chain "
                         f"after chain ({per}), got {len(args.joints)}", argument="joints")
    for (chain, v), (_, unit) in zip(joints, args.joints):
        if unit and chain.variables[v].prismatic:
            raise InputError(f"--joints: joint {chain.variables[v].label!r} of chain "
                             f"{chain.name!r} is prismatic; give its value as a length, without "
                             "an angle unit", argument="joints")
    return robot.posture(actuated=np.array([value for value, _ in args.joints]))


def _loaded(robot, posture, result, args):
    """The loaded mode the arguments ask for (one step for a displacement, five for a wrench
    unless --steps), refused at a singular unloaded posture."""
    if result.singular.any():
        raise SingularStiffnessError("the loaded mode needs a non-singular unloaded posture: "
                                     f"the stiffness has rank {int(result.rank)}")
    steps = args.steps if args.steps is not None else (1 if args.displacement is not None else 5)
    return robot.loaded(posture, displacement=args.displacement, wrench=args.wrench,
                        gravity=args.gravity, steps=steps, method=args.method,
                        link_tol=args.link_tol)


# -- text ------------------------------------------------------------------------------------------
def _print_analysis(robot, posture, result, out):
    """The pose, the chains' joint values, K and (unless singular) C with its blocks, as text."""
    L, F = robot.units["length"], robot.units["force"]
    p, r = posture.position[0], posture.rotation[0]
    print(f"{robot.name}", file=out)
    print(f"pose: position ({', '.join(f'{v:g}' for v in p)}) {L}, "
          f"rotation ({', '.join(f'{v:g}' for v in r)}) rad", file=out)
    for i, chain in enumerate(robot.chains):
        act = ", ".join(f"{v:.6g}" for v in posture.actuated(chain.name))
        pas = ", ".join(f"{v:.6g}" for v in posture.passive(chain.name))
        print(f"  chain {chain.name}: actuated [{act}]  passive [{pas}]", file=out)
        if posture.internal is not None:       # an assembled state: the chain's internal wrench
            w = posture.internal[i][0]
            print(f"    internal wrench (preload): F = ({', '.join(f'{v:.6g}' for v in w[:3])}) "
                  f"{robot.units['force']}, M = ({', '.join(f'{v:.6g}' for v in w[3:])}) "
                  f"{robot.units['force']} {robot.units['length']}", file=out)
    print(f"\nCartesian stiffness K (rows Fx Fy Fz Mx My Mz; columns tx ty tz rx ry rz)\n"
          f"  units {F}/{L} (force/translation), {F}/rad and {F} (coupling), {F} {L}/rad (moment/rotation)", file=out)
    for line in matrix_lines(result.stiffness):
        print("  " + line, file=out)
    print(f"  rank {int(result.rank)}", file=out)
    if bool(result.singular):
        from ..stiffness import describe_twist

        print("\nThe stiffness matrix is singular (manipulator singularity): no compliance.\n"
              "Unconstrained twist directions:", file=out)
        for d in result.unconstrained[0]:
            print(f"  {describe_twist(d)}", file=out)
        return
    C = result.compliance
    print("\nCartesian compliance C = K^-1", file=out)
    for line in matrix_lines(C):
        print("  " + line, file=out)
    print(f"\n  k_tran x 1e4 [{L}/{F}]{'':18s}k_rot x 1e7 [rad/({F} {L})]", file=out)
    for lt, lr in zip(matrix_lines(C[:3, :3], 1e4, 8, 3), matrix_lines(C[3:, 3:], 1e7, 8, 3)):
        print(f"  {lt:36s}{lr}", file=out)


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
    """The loaded equilibrium (displacement, wrench, chain wrenches, stability) and its compliance
    blocks beside the unloaded ones with the relative changes, as text."""
    L, F = robot.units["length"], robot.units["force"]
    d, W = loaded.displacement, loaded.wrench
    print(f"\nLoaded mode ({loaded.method}, {int(loaded.iterations)} iterations, residual "
          f"{float(loaded.residual):.2g}):", file=out)
    print(f"  displacement  ({', '.join(f'{v:.6g}' for v in d[:3])}) {L}, "
          f"rotation ({', '.join(f'{v:.6g}' for v in d[3:])}) rad", file=out)
    print(f"  wrench        F = ({', '.join(f'{v:.6g}' for v in W[:3])}) {F}, "
          f"M = ({', '.join(f'{v:.6g}' for v in W[3:])}) {F} {L}", file=out)
    if loaded.gravity is not None:
        from ..gravity import total_mass

        g = ", ".join(f"{v:g}" for v in loaded.gravity)
        print(f"  gravity       ({g}) {F}/{robot.units.get('mass', 'kg')} on "
              f"{total_mass(robot):.6g} {robot.units.get('mass', 'kg')} of masses (the wrench "
              "above is the load besides the weights)", file=out)
    for c in loaded.chains:
        w = c.wrench[0]
        print(f"    chain {c.name}: F = ({', '.join(f'{v:.5g}' for v in w[:3])}), "
              f"M = ({', '.join(f'{v:.5g}' for v in w[3:])}), {int(c.iterations[0])} iterations",
              file=out)
    disc = loaded.discretisation
    if disc is not None:
        print(f"  links         segments: auto -> {int(disc.segments)} segments per link (estimated "
              f"error {float(disc.estimated_error):.2g}, tolerance {disc.tolerance:g})", file=out)
    if not bool(loaded.stable):
        from ..stiffness import describe_twist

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
        rows = zip(matrix_lines(C0[b, b], scale, 8, 3), matrix_lines(C1[b, b], scale, 8, 3),
                   _relative_change(C0[b, b], C1[b, b], threshold))
        for u, ld, r in rows:
            print(f"  {u:32s}{ld:32s}{r}", file=out)
