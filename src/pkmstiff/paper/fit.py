"""The identification of the Orthoglide examples' physical parameters from the paper's unloaded
compliance blocks (Tables 1-2, unloaded rows), jointly for both robots: :func:`identify_paper`, one
:func:`pkmstiff.identify.identify` over both robots (``targets=``) and, optionally, per robot.

:mod:`pkmstiff.identify` is imported where it is used (so that ``pkmstiff.identify.identify`` is
looked up at each call)."""

from __future__ import annotations

import numpy as np

from ..errors import ModelError, PkmstiffError
from ..robotfile import read_robot_dict
from .fitresult import PaperFit
from .parameters import FIT_PARAMETERS, FIT_START
from .tables import PAPER, POINTS, SCALE, _block_values, default_examples

__all__ = ["paper_measurements", "identify_paper"]


def paper_measurements(robot: str, mode: str = "unloaded") -> list:
    """The paper's compliance blocks of ``robot`` ("3-PUU" or "3-PRPaR") in ``mode`` at Q0, Q1, Q2
    as :func:`pkmstiff.identify.compliance_measurement` objects (translational and rotational
    blocks, in mm/N and rad/(N mm); the residuals are relative to each block's largest entry)."""
    from ..identify import compliance_measurement

    out = []
    for q, at in POINTS.items():
        blocks = {}
        for b in SCALE:
            d, o = PAPER[robot][mode][q][b]
            blocks[b] = (np.full((3, 3), o) + np.eye(3) * (d - o)) / SCALE[b]
        out.append(compliance_measurement(at, translational=blocks["k_tran"],
                                          rotational=blocks["k_rot"], name=f"{robot} {q}"))
    return out


def _file_values(data_by_robot, parameters):
    """The parameters' values in the given robot dicts (first robot that has each)."""
    from ..identify import get_value

    out = {}
    for par in parameters:
        for robot, slots in par.paths.items():
            if robot in data_by_robot and slots:
                path, factor = slots[0]
                out[par.name] = get_value(data_by_robot[robot], path) / factor
                break
    return out


def _identify_parameter(par, robots, start):
    """The :class:`pkmstiff.identify.Parameter` of a :class:`FitParameter` for the given robots
    (None if it applies to none of them): per-robot paths with their factors, log p within the
    bounds, started at ``start``."""
    from ..identify import Parameter

    paths = {r: tuple(slots) for r, slots in par.paths.items() if r in robots and slots}
    if not paths:
        return None
    return Parameter(paths, name=par.name, lower=par.bounds[0], upper=par.bounds[1], log=True,
                     initial=float(start))


def identify_paper(files: dict | None = None, *, start="guess", parameters=FIT_PARAMETERS,
                   confidence: float = 0.95, per_robot: bool = False, diff_step: float = 1e-4,
                   identifiability_tol: float = 1e-6, progress=None) -> PaperFit:
    """Identify the Orthoglide examples' parameters jointly from the paper's unloaded rows.

    files: {"3-PUU": path, "3-PRPaR": path}, default the shipped examples (their structure: the
        ``paths`` of ``parameters`` must exist in them).
    start: "guess" (:data:`FIT_START`, the examples' former plausible guesses), "files" (the values
        in the files) or a {name: value} dict.
    parameters: :class:`FitParameter` objects (default :data:`FIT_PARAMETERS`).
    per_robot: also run :func:`pkmstiff.identify.identify` on each robot alone (its own table and
        parameters, started at the joint values), for its identifiability diagnostics.
    progress: None, True (status lines on stderr) or a callable taking one message: the fits'
        stages and evaluations (``progress`` of :func:`pkmstiff.identify.identify`).

    The fit is one :func:`pkmstiff.identify.identify` over both robots (``targets=``, each robot
    with its own table; the shared parameters written into both files, with the factors of
    :class:`FitParameter`): relative residuals per block, ``least_squares`` in log p within the
    bounds, central-difference Jacobian at the optimum, column-scaled singular values,
    ``cov = s^2 (J^T J)^-1``, Student-t intervals in log p.

    Raises
    ------
    ModelError
        A bad start or a path missing in a file; ConvergenceError: the fit fails (see
        :func:`pkmstiff.identify.identify`).
    """
    from ..identify import identify

    files = files or default_examples()
    parameters = tuple(parameters)
    datas = {r: read_robot_dict(p) for r, p in files.items()}
    shipped = _file_values(datas, parameters)
    p0 = _start_values(start, shipped)
    used = [par for par in parameters if any(r in par.paths for r in files)]
    measurements = {r: paper_measurements(r) for r in files}
    res = identify(targets={r: (files[r], measurements[r]) for r in files},
                   parameters=[_identify_parameter(par, files, p0[par.name]) for par in used],
                   confidence=confidence, diff_step=diff_step,
                   identifiability_tol=identifiability_tol, progress=progress,
                   progress_label="paper --identify (" + " + ".join(files) + ")")
    residuals, tables = _fitted_blocks(res)
    warnings = list(res.warnings)
    per = {r: None for r in files}
    if per_robot:
        per = _per_robot_fits(res, files, used, measurements, warnings, confidence=confidence,
                              diff_step=diff_step, progress=progress)
    return PaperFit(parameters=_estimates(used, res), values=dict(res.values),
                    singular_values=res.singular_values, condition_number=res.condition_number,
                    correlation=res.correlation, rms=res.rms,
                    rms_by_robot={t.name: t.rms for t in res.targets},
                    initial_rms=res.initial_rms, s=res.s, dof=res.dof, confidence=res.confidence,
                    residuals=residuals, tables=tables, shipped=shipped, per_robot=per,
                    data={t.name: t.data for t in res.targets}, nfev=res.evaluations,
                    warnings=warnings, identification=res)


def _start_values(start, shipped) -> dict:
    """The start of the fit {name: value}: "guess" (:data:`FIT_START`), "files" (``shipped``, the
    files' values) or a dict over :data:`FIT_START`."""
    if isinstance(start, dict):
        return {**FIT_START, **start}
    if start == "files":
        return shipped
    if start == "guess":
        return dict(FIT_START)
    raise ModelError(f"start must be 'guess', 'files' or a dict, got {start!r}")


def _estimates(used, res) -> list:
    """Per fitted parameter a dict: name, unit, bounds, start, value, statistics, note, robots."""
    return [{"name": e.name, "unit": par.unit, "bounds": list(par.bounds), "start": e.initial,
             "value": e.value, "std_error": e.std_error, "interval": list(e.interval),
             "relative_std_error": e.relative_std_error, "identifiable": e.identifiable,
             "at_bound": e.at_bound, "note": par.note, "robots": list(e.robots)}
            for par, e in zip(used, res.parameters)]


def _fitted_blocks(res):
    """Per robot and block: the rms of the relative residuals, and the fitted blocks (diag, off)
    beside the paper's. Returns (residuals, tables), each [robot][point][block]."""
    blocks = {"k_tran": "translational", "k_rot": "rotational"}
    residuals, tables = {}, {}
    for t in res.targets:
        residuals[t.name] = {q: {b: m.blocks[blocks[b]] for b in SCALE}
                             for q, m in zip(POINTS, t.residuals)}
        tables[t.name] = {q: {b: (_block_values(m.model, b)[:2], PAPER[t.name]["unloaded"][q][b])
                              for b in SCALE} for q, m in zip(POINTS, t.residuals)}
    return residuals, tables


def _per_robot_fits(res, files, used, measurements, warnings, *, confidence, diff_step,
                    progress) -> dict:
    """Each robot's parameters identified from its own table alone, started at the joint values
    ({robot: IdentificationResult or None}); a failure is appended to ``warnings``."""
    from ..identify import identify

    per = {r: None for r in files}
    for r in files:
        alone = [_identify_parameter(par, (r,), res.values[par.name]) for par in used]
        try:
            per[r] = identify(targets={r: (res.target(r).data, measurements[r])},
                              parameters=[a for a in alone if a is not None],
                              confidence=confidence, diff_step=diff_step, progress=progress,
                              progress_label=f"paper --identify ({r} alone)")
        except PkmstiffError as exc:      # pragma: no cover - reported, not fatal
            warnings.append(f"{r} alone: {exc}")
    return per
