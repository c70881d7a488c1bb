"""Compliance error compensation: the actuator inputs that put the loaded tool where it should be.

Under a process wrench and gravity the tool of a posture commanded at its target pose t* deflects
to a pose a(c) != t*. Compensation commands a shifted pose c instead, so that the loaded
equilibrium there reaches the target: a(c) = t*. Solved per posture by the fixed-point iteration
of the "mirror" method (Pashkevich, Klimchik, Chablat's compliance error compensation)::

    c_0 = t*,   c_{k+1} = c_k (+) (t* (-) a(c_k))

(+) adding a twist (translation, rotation vector on the left), (-) the twist between two poses.
Each step is an inverse kinematics at c_k (:func:`pkmstiff.posture.solve_posture`) and a loaded
solve there (:func:`pkmstiff.loaded.solve_loaded`); the error falls by the factor |d(a - c)/dc|,
the relative change of the deflection with the pose (~1e-3 for a stiff machine: 2-3 steps), until
it is at most ``tol`` times the uncompensated deflection |t* (-) a(t*)| (lengths; rotations
weighed by the robot's length scale L).

A target that cannot be compensated is flagged in ``status``, never dropped: unreachable (its
commanded pose, or the target itself, outside the workspace or the joint limits), unstable
(the loaded equilibrium is), or not converged (the iteration limit, or a loaded solve that
fails).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._numerics import twist_scale
from ._util.checks import finite_array, positive_float, positive_int
from .errors import ConvergenceError, InputError, InstabilityError, NumericalError
from .loaded import solve_loaded
from .posture import solve_posture
from .transforms import matrix_from_rotvec, rotvec_from_matrix

__all__ = ["CompensationResult", "compensate", "motion_projector", "STATUS"]

#: status codes of :attr:`CompensationResult.status`
STATUS = {0: "compensated", 1: "unreachable", 2: "unstable", 3: "not converged"}


@dataclass(frozen=True, eq=False)
class CompensationResult:
    """Compensated postures for a batch of target poses (flat batch axis N).

    Attributes
    ----------
    target_position : (N, 3), target_rotation : (N, 3) the targets (rotation vectors).
    posture : Posture, the compensated (commanded) postures: their ``position``/``rotation`` are
        the commanded poses c, their joint values the actuator inputs.
    actuated : (N, n_actuated) the compensated actuator inputs, chain after chain (length unit or
        rad).
    nominal_actuated : (N, n_actuated) the inputs of the uncompensated postures (at the targets).
    deflection : (N, 6) the uncompensated deflection a(t*) (-) t* (length unit, rad; world frame).
    residual : (N, 6) the compensated pose error a(c) (-) t* left: within ``tol`` of the
        deflection in the directions the actuators command (:attr:`commandable`); a robot of
        fewer than six degrees of freedom keeps its deflection in the others (the rotations of
        a 3-PUU's platform).
    commandable : (N, 6, 6) projectors onto the commandable platform motions, in twists with
        rotations times L (the identity for six degrees of freedom).
    iterations : (N,) compensation steps taken.
    status : (N,) int, :data:`STATUS` (0 compensated, 1 unreachable, 2 unstable, 3 not converged).
    stable : (N,) bool, the loaded equilibrium at the compensated posture is stable.
    tol : float, the relative tolerance used.
    length_scale : float, L weighing rotations in the tolerance.
    """

    target_position: np.ndarray
    target_rotation: np.ndarray
    posture: object
    actuated: np.ndarray
    nominal_actuated: np.ndarray
    deflection: np.ndarray
    residual: np.ndarray
    iterations: np.ndarray
    status: np.ndarray
    stable: np.ndarray
    tol: float
    length_scale: float
    commandable: np.ndarray

    @property
    def converged(self) -> np.ndarray:
        """(N,) bool: compensated within the tolerance, reachable and stable."""
        return self.status == 0

    def message(self, i: int) -> str:
        """What happened at target ``i``, in words."""
        s = int(self.status[i])
        size = _size(self.residual[i:i + 1], self.length_scale)[0]
        before = _size(self.deflection[i:i + 1], self.length_scale)[0]
        return (f"{STATUS[s]}: deflection {before:.4g} -> residual {size:.4g} (length unit, "
                f"rotations times L = {self.length_scale:.4g}) after {int(self.iterations[i])} "
                "steps")


def _size(twist, L) -> np.ndarray:
    """|twist| with rotations times L (N,)."""
    return np.linalg.norm(np.asarray(twist) * twist_scale(L), axis=-1)


def _pose_error(p_target, R_target, p, R) -> np.ndarray:
    """The twist (N, 6) from the pose (p, R) to the target: (p* - p, log(R* R^T))."""
    return np.concatenate([p_target - p, rotvec_from_matrix(R_target @ np.swapaxes(R, 1, 2))],
                          axis=1)


def motion_projector(robot, posture) -> np.ndarray:
    """Projectors (N, 6, 6), in twists scaled by the twist scale D (rotations times L), onto the
    platform motions the actuators can command at each posture: the twists orthogonal to every
    chain's constraint wrenches (the wrenches w with J_i^T w = 0 over its actuated and passive
    joints). The identity for a robot of six degrees of freedom; the translations for a 3-PUU,
    whose orientation the mechanism fixes (a rotation of its deflection cannot be compensated)."""
    from .kinematics import mobility_projector

    return mobility_projector(robot.chains, posture.variables, robot.length_scale,
                              lambda c: np.concatenate([c.actuated, c.passive]))


def _project(P, e, L) -> np.ndarray:
    """The twists e (n, 6) projected by P (n, 6, 6) (scaled coordinates) onto the commandable
    motions, back in length unit and rad."""
    D = twist_scale(L)
    return np.einsum("nij,nj->ni", P, e * D) / D


def _all_actuated(robot, posture) -> np.ndarray:
    return np.concatenate([posture.variables[i][:, c.actuated] for i, c in enumerate(robot.chains)],
                          axis=1)


def _reached(robot, posture, rows, *, wrench, gravity, options):
    """The loaded tool poses (p (n, 3), R (n, 3, 3)) and stability (n,) at the reachable postures
    ``rows`` (indices into ``posture``; a per-row ``wrench`` has one row per posture of
    ``posture``), and the rows whose loaded solve failed. A failing batch is solved
    posture by posture, so one failure flags only its own row."""
    n = len(rows)
    p, R = np.full((n, 3), np.nan), np.full((n, 3, 3), np.nan)
    stable, failed = np.zeros(n, dtype=bool), np.zeros(n, dtype=bool)

    def solve(idx):
        sub = posture.select(rows[idx])
        w = None if wrench is None else (wrench if wrench.ndim == 1 else wrench[rows[idx]])
        res = solve_loaded(robot, sub, wrench=w, gravity=gravity, on_unstable="mark", **options)
        d = res.displacement.reshape(-1, 6)
        p[idx] = sub.position + d[:, :3]
        R[idx] = matrix_from_rotvec(d[:, 3:]) @ matrix_from_rotvec(sub.rotation)
        stable[idx] = np.ravel(res.stable)

    try:
        solve(np.arange(n))
    except (ConvergenceError, InstabilityError, NumericalError):
        for j in range(n):
            try:
                solve(np.array([j]))
            except (ConvergenceError, InstabilityError, NumericalError):
                failed[j] = True
    return p, R, stable, failed


def compensate(robot, position, rotation=None, *, wrench=None, gravity=None, tol=1e-3,
               max_iter=20, loaded_options=None, progress=None) -> CompensationResult:
    """The actuator inputs whose loaded equilibrium puts the tool at each target pose.

    Parameters
    ----------
    robot : Robot
    position : (N, 3) or (3,) target tool points (world frame, length unit), e.g. a path.
    rotation : (N, 3) or (3,) target orientations as rotation vectors (rad), default none.
    wrench : (6,) or (N, 6), optional: the process wrench at the tool (force, moment; world).
    gravity : (3,), optional: the gravity acceleration (force unit per mass unit) on the robot's
        masses and payload (:func:`pkmstiff.loaded.solve_loaded`). At least one of the two.
    tol : the residual pose error allowed, relative to each target's uncompensated deflection
        (default 1e-3; in (0, 1)).
    max_iter : compensation steps at most (1 to 1000, default 20).
    loaded_options : dict, optional: further options of the loaded solves (steps, method,
        tol, link_tol).
    progress : callable(done, total), optional: called after each chunk of :data:`CHUNK`
        targets (e.g. :class:`pkmstiff._util.progress.ProgressBar`).

    Returns
    -------
    CompensationResult (flat batch axis N); see its ``status`` for the targets that could not be
    compensated (their inputs are the last iterate's, or the nominal ones).
    """
    if wrench is None and gravity is None:
        raise InputError("compensation needs a load: give wrench and/or gravity",
                         argument="wrench")
    tol = positive_float(tol, "tol")
    if not tol < 1.0:
        raise InputError(f"tol is relative to the deflection and must be below 1, got {tol:g}",
                         argument="tol")
    max_iter = positive_int(max_iter, "max_iter", maximum=1000)
    options = dict(loaded_options or {})
    for key in ("wrench", "gravity", "displacement", "on_unstable"):
        if key in options:
            raise InputError(f"loaded_options cannot set {key!r}: it is an argument of "
                             "compensate itself", argument="loaded_options")
    pt = finite_array(position, "position", last=(3,)).reshape(-1, 3)
    N = len(pt)
    rt = (np.zeros((N, 3)) if rotation is None
          else np.array(np.broadcast_to(finite_array(rotation, "rotation", last=(3,))
                                        .reshape(-1, 3), (N, 3))))
    if wrench is not None:
        wrench = finite_array(wrench, "wrench", last=(6,))
        wrench = wrench.reshape(6) if wrench.size == 6 else wrench.reshape(-1, 6)
        if wrench.ndim == 2 and len(wrench) != N:
            raise InputError(f"wrench needs one row per target ({N}), got {len(wrench)}",
                             argument="wrench")
    Rt = matrix_from_rotvec(rt)
    L = robot.length_scale

    nominal = solve_posture(robot, pt, rt, on_unreachable="mark")
    state = _State(pt, Rt, nominal, motion_projector(robot, nominal), L)
    chunk = N if progress is None else CHUNK
    for first in range(0, N, chunk):
        rows = np.arange(first, min(N, first + chunk))
        _compensate_rows(robot, state, rows[nominal.reachable[rows]], wrench, gravity, tol,
                         max_iter, options)
        if progress is not None:
            progress(int(rows[-1]) + 1, N)
    return CompensationResult(pt, rt, state.posture, _all_actuated(robot, state.posture),
                              _all_actuated(robot, nominal), state.deflection, state.residual,
                              state.iterations, state.status, state.stable, tol, L,
                              state.projector)


#: targets compensated together when progress is reported (each target's iteration is its own:
#: the results do not depend on the chunks)
CHUNK = 32


class _State:
    """The per-target arrays of a compensation (flat N), filled chunk by chunk."""

    def __init__(self, pt, Rt, nominal, projector, L):
        N = len(pt)
        self.pt, self.Rt, self.L, self.projector = pt, Rt, L, projector
        self.status = np.where(nominal.reachable, 0, 1)
        self.commanded_p, self.commanded_R = pt.copy(), Rt.copy()
        self.deflection, self.residual = np.zeros((N, 6)), np.zeros((N, 6))
        self.stable = np.zeros(N, dtype=bool)
        self.iterations = np.zeros(N, dtype=int)
        self.nominal = self.posture = nominal


def _compensate_rows(robot, st, active, wrench, gravity, tol, max_iter, options):
    """The fixed-point iteration (module docstring) for the reachable targets ``active``."""
    L, start = st.L, None
    for k in range(max_iter + 1):
        if k > 0:
            posture_k = solve_posture(robot, st.commanded_p[active], st.commanded_R[active],
                                      rotation_form="matrix", on_unreachable="mark",
                                      initial=start)
        else:
            posture_k = st.nominal.select(active)
        ok = np.asarray(posture_k.reachable)
        st.status[active[~ok]] = 1
        rows = np.nonzero(ok)[0]
        w = wrench if wrench is None or wrench.ndim == 1 else wrench[active]  # posture_k's rows
        p, R, stable, failed = _reached(robot, posture_k, rows, wrench=w, gravity=gravity,
                                        options=options)
        idx = active[rows]
        st.status[idx[failed]] = 3
        good = ~failed
        idx, rows, p, R, stable = idx[good], rows[good], p[good], R[good], stable[good]
        error = _pose_error(st.pt[idx], st.Rt[idx], p, R)
        if k == 0:
            st.deflection[idx] = -error
        st.residual[idx] = -error
        st.stable[idx] = stable
        st.iterations[idx] = k
        if k > 0:
            st.posture = _merge(st.posture, posture_k, idx, rows)
        error = _project(st.projector[idx], error, L)   # what the actuators can correct
        done = _size(error, L) <= tol * _size(_project(st.projector[idx], st.deflection[idx], L),
                                              L)
        st.status[idx[done & ~stable]] = 2
        keep = ~done
        if k == max_iter:
            st.status[idx[keep]] = 3
            return
        active = idx[keep]
        if not active.size:
            return
        e = error[keep]
        st.commanded_p[active] += e[:, :3]             # projected: a fixed rotation stays
        st.commanded_R[active] = matrix_from_rotvec(e[:, 3:]) @ st.commanded_R[active]
        sub = posture_k.select(rows[keep])
        start = {c.name: sub.variables[i] for i, c in enumerate(robot.chains)}


def _merge(posture, part, idx, rows):
    """``posture`` (flat N) with its postures ``idx`` replaced by ``part``'s ``rows``."""
    from dataclasses import replace

    variables = tuple(v.copy() for v in posture.variables)
    for v, w in zip(variables, part.variables):
        v[idx] = w[rows]
    position, rotation = posture.position.copy(), posture.rotation.copy()
    position[idx], rotation[idx] = part.position[rows], part.rotation[rows]
    residual = posture.residual.copy()
    residual[idx] = part.residual[rows]
    reachable = posture.reachable.copy()
    reachable[idx] = part.reachable[rows]
    return replace(posture, position=position, rotation=rotation, variables=variables,
                   residual=residual, iterations=np.maximum(posture.iterations, part.iterations),
                   reachable=reachable, limit_violation=None, batch_shape=(len(position),))
