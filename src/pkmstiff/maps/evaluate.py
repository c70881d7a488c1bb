"""Evaluation of one chunk of points: inverse kinematics, unloaded stiffness and compliance, the
indices, the linear deflection under a wrench and, in loaded mode, the loaded equilibrium.

:func:`_evaluate_chunk` computes in float64 and returns NaN where a value is not defined; it is
where a map calls the algorithms (:func:`pkmstiff.stiffness.manipulator_stiffness`,
:func:`pkmstiff.loaded.solve_loaded`; the inverse kinematics, :func:`pkmstiff.posture.solve_posture`,
is called by :mod:`~.continuation`, or here for a chunk given without its posture).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..errors import ConvergenceError, SingularStiffnessError
from .indices import VECTOR_INFO, index_names, _unloaded_indices

__all__: list = []

_COMPONENTS = ("tx", "ty", "tz", "rx", "ry", "rz")


def _loaded_batch(robot, posture, idx, wrench, options):
    """Loaded mode at the sub-posture idx; splits the batch on a convergence failure so that one
    hard point does not fail its neighbours. Returns [(flat index, LoadedResult or None where no
    equilibrium was found, row of the point in that result)]."""
    from ..loaded import solve_loaded

    sub = posture.select(idx)
    try:
        res = solve_loaded(robot, sub, wrench=wrench, on_unstable="mark", **options)
    except (ConvergenceError, np.linalg.LinAlgError):
        if len(idx) == 1:
            return [(int(idx[0]), None, 0)]
        half = len(idx) // 2
        return (_loaded_batch(robot, posture, idx[:half], wrench, options)
                + _loaded_batch(robot, posture, idx[half:], wrench, options))
    return [(int(i), res, j) for j, i in enumerate(idx)]


def _loaded_compliance(res):
    """Compliance of a LoadedResult per posture: (n, 6, 6), NaN where K^F is singular."""
    try:
        return np.asarray(res.compliance).reshape(-1, 6, 6)
    except SingularStiffnessError as exc:
        bad = np.zeros(len(res.stiffness), dtype=bool)
        bad[np.asarray(exc.indices)] = True
        out = np.full((len(bad), 6, 6), np.nan)
        if (~bad).any():
            sub = dataclasses.replace(
                res, stiffness=res.stiffness[~bad], batch_shape=(int((~bad).sum()),),
                serial_compliance=None if res.serial_compliance is None
                else res.serial_compliance[~bad])
            out[~bad] = np.asarray(sub.compliance).reshape(-1, 6, 6)
        return out


def _evaluate_chunk(robot, pts, rot, wrench, loaded, ik_options, loaded_options, keep, extra=(),
                    posture=None):
    """Everything at the n points of one chunk, float64; values NaN where undefined.

    ``pts`` (n, 3) tool points and ``rot`` (n, 3) rotation vectors (world frame, robot units);
    ``posture`` their solved :class:`~pkmstiff.posture.Posture` (n postures, unreachable ones
    marked: :func:`~.continuation.solve_chunk`), else solved here independently.
    Returns ``{"reachable", "out_of_limits", "singular": (n,) bool, "rank": (n,) int8,
    "indices": {name: (n,)},
    "vectors": {name: (n, k)}, "matrices": {name: (n, 6, 6)}}`` and, in loaded mode,
    ``"loaded_converged"`` and ``"stable"`` (n,) bool."""
    from ..posture import solve_posture
    from ..stiffness import manipulator_stiffness

    n = len(pts)
    if posture is None:
        pad = np.repeat(np.arange(n), 2) if n == 1 else np.arange(n)
        posture = solve_posture(robot, pts[pad], rot[pad], rotation_form="rotvec",
                                on_unreachable="mark", **ik_options)
    unstable = None
    if robot.has_preloads:
        posture, unstable = _assembled(robot, posture)
    reachable = np.array(posture.reachable[:n], dtype=bool)
    names, vectors = index_names(wrench, loaded, extra)
    r = _blank_chunk(reachable, keep, names, vectors)
    r["out_of_limits"] = np.array(posture.out_of_limits[:n], dtype=bool)
    ok = np.nonzero(reachable)[0]
    if len(ok) == 0:
        if loaded:
            r["loaded_converged"] = np.zeros(n, dtype=bool)
            r["stable"] = np.zeros(n, dtype=bool)
        return r
    sub = posture.select(ok)
    st = manipulator_stiffness(robot, sub, chunk=len(sub))
    reg = _put_unloaded(r, ok, st, keep, names, wrench,
                        None if unstable is None else unstable[ok])
    if loaded:
        _put_loaded(r, robot, posture, reg, wrench, loaded_options, keep)
    return r


def _assembled(robot, posture):
    """The preloaded states (:func:`pkmstiff.preload.assemble`) at a chunk's reachable postures,
    and where they are unstable ((n,) bool: a buckled preloaded state, which the map counts as
    singular). A posture whose state does not converge (a NumericalError) is marked unreachable;
    preloads that cannot balance anywhere (a PreloadError) stop the map with their message."""
    import dataclasses

    from ..errors import NumericalError
    from ..preload import assemble, check_stability

    try:
        out = assemble(robot, posture, on_unstable="mark")
    except NumericalError:                  # row by row: mark the postures that do not converge
        rows = np.nonzero(posture.reachable)[0]
        variables = [np.array(v, dtype=float) for v in posture.variables]
        internal = [np.zeros((len(posture), 6)) for _ in robot.chains]
        reachable = np.array(posture.reachable, dtype=bool)
        position, rotation = np.array(posture.position), np.array(posture.rotation)
        for k in rows:
            try:
                one = assemble(robot, posture.select([k]), on_unstable="mark")
            except NumericalError:
                reachable[k] = False
                continue
            for i in range(len(robot.chains)):
                variables[i][k], internal[i][k] = one.variables[i][0], one.internal[i][0]
            position[k], rotation[k] = one.position[0], one.rotation[0]
        out = dataclasses.replace(posture, position=position, rotation=rotation,
                                  variables=tuple(variables), internal=tuple(internal),
                                  reachable=reachable)
    unstable = np.zeros(len(out), dtype=bool)
    rows = np.nonzero(out.reachable)[0]
    if len(rows):
        unstable[rows] = ~check_stability(robot, out.select(rows))[0]
    return out, unstable


def _blank_chunk(reachable, keep, names, vectors) -> dict:
    """The result dict of :func:`_evaluate_chunk` for n points before anything is computed: masks
    False, ranks -1, the kept matrices ``keep``, the indices ``names`` and the vectors ``vectors``
    all NaN."""
    n = len(reachable)
    r = {"reachable": reachable, "singular": np.zeros(n, dtype=bool),
         "rank": np.full(n, -1, dtype=np.int8), "indices": {}, "vectors": {}, "matrices": {}}
    for name in keep:
        r["matrices"][name] = np.full((n, 6, 6), np.nan)
    for k in names:
        r["indices"][k] = np.full(n, np.nan)
    for k in vectors:
        r["vectors"][k] = np.full((n, len(VECTOR_INFO[k][1])), np.nan)
    return r


def _put_unloaded(r, ok, st, keep, names, wrench, unstable=None):
    """Fill ``r`` at the reachable points ``ok`` from their StiffnessResult ``st``: singular mask,
    rank, the kept unloaded matrices, the unloaded indices and, with a wrench, the deflection.
    ``unstable`` (len(ok),) bool: unstable preloaded states, counted singular.
    Returns the regular (reachable and not singular) points, flat chunk indices."""
    m = len(ok)
    K = st.stiffness[:m]
    C = st.compliance_masked().filled(np.nan)[:m]
    singular = np.asarray(st.singular[:m], dtype=bool)
    if unstable is not None:
        singular = singular | unstable
    r["singular"][ok] = singular
    r["rank"][ok] = st.rank[:m]
    if "stiffness" in keep:
        r["matrices"]["stiffness"][ok] = K
    reg = ok[~singular]
    if len(reg):
        Cr, Kr = C[~singular], K[~singular]
        if "compliance" in keep:
            r["matrices"]["compliance"][reg] = Cr
        vals, direction = _unloaded_indices(Cr, Kr, names)
        for k, v in vals.items():
            r["indices"][k][reg] = v
        r["vectors"]["c_tran_max_dir"][reg] = direction
        if wrench is not None:
            _put_deflection(r, reg, Cr @ wrench)
    return reg


def _put_deflection(r, reg, d) -> None:
    """The linear deflection ``d = C w`` (k, 6) at the regular points ``reg``: the vector
    ``deflection``, its kept components ``defl_tx`` ... and the norms ``defl_t``, ``defl_r``."""
    r["vectors"]["deflection"][reg] = d
    for j, c in enumerate(VECTOR_INFO["deflection"][1]):
        if f"defl_{c}" in r["indices"]:
            r["indices"][f"defl_{c}"][reg] = d[:, j]
    r["indices"]["defl_t"][reg] = np.linalg.norm(d[:, :3], axis=1)
    r["indices"]["defl_r"][reg] = np.linalg.norm(d[:, 3:], axis=1)


def _put_loaded(r, robot, posture, reg, wrench, options, keep) -> None:
    """Loaded mode at the regular points ``reg`` of the chunk's ``posture``: the masks
    ``loaded_converged`` and ``stable``, the loaded displacement, the ``loaded_*`` indices and the
    kept loaded matrices (NaN where no equilibrium was found)."""
    n = len(r["reachable"])
    conv = np.zeros(n, dtype=bool)
    stable = np.zeros(n, dtype=bool)
    if len(reg):
        parts = _loaded_batch(robot, posture, reg, wrench, options)
        groups = {}
        for i, res, j in parts:
            groups.setdefault(id(res), (res, []))[1].append((i, j))
        for res, members in groups.values():
            pi = np.array([i for i, _ in members])
            if res is None:
                continue
            rows = np.array([j for _, j in members])
            conv[pi] = True
            stable[pi] = np.asarray(res.stable)[rows]
            _put_loaded_values(r, pi, res, rows, keep)
    r["loaded_converged"] = conv
    r["stable"] = stable


def _put_loaded_values(r, pi, res, rows, keep) -> None:
    """The values of the LoadedResult ``res`` (its postures ``rows``) at the chunk points ``pi``."""
    disp = np.asarray(res.displacement)[rows]
    KL = np.asarray(res.stiffness)[rows]
    CL = _loaded_compliance(res)[rows]
    r["vectors"]["loaded_displacement"][pi] = disp
    r["indices"]["loaded_defl_t"][pi] = np.linalg.norm(disp[:, :3], axis=1)
    r["indices"]["loaded_defl_r"][pi] = np.linalg.norm(disp[:, 3:], axis=1)
    for q, name in enumerate(_COMPONENTS):
        r["indices"][f"loaded_c_{name}"][pi] = CL[:, q, q]
    r["indices"]["loaded_min_eig"][pi] = np.asarray(res.min_eigenvalue)[rows]
    if "loaded_stiffness" in keep:
        r["matrices"]["loaded_stiffness"][pi] = KL
    if "loaded_compliance" in keep:
        r["matrices"]["loaded_compliance"][pi] = CL
