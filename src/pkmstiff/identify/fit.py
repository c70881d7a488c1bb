"""The identification: :func:`identify` fits selected numbers of robot files to measurements by
nonlinear least squares (``scipy.optimize.least_squares``, trust-region reflective with bounds, in
the coordinates of :class:`~pkmstiff.identify.parameters.Coordinates`), in named steps: read the
robots, set up the parameters, build each robot's :class:`~pkmstiff.identify.problem.Problem`,
optimize, differentiate at the optimum (central differences), and assemble the statistics and
results."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .. import _backends
from .._util.checks import positive_int
from ..errors import ConvergenceError, ModelError, PkmstiffError
from .parameters import Coordinates, start_values
from .parameters import setup as parameter_setup
from .problem import Problem
from .reporter import Reporter
from .results import IdentificationResult, target_fits
from .statistics import estimates, fit_statistics, fit_warnings
from .targets import for_robot, robots_to_fit

__all__ = ["identify", "XTOL", "FTOL", "GTOL", "X_SCALE"]

#: least_squares' stopping tolerances on the step, the cost and the gradient, and its x_scale
XTOL, FTOL, GTOL = 1e-10, 1e-10, 1e-10
X_SCALE = 1.0


def identify(robot=None, parameters=None, measurements=None, *, targets=None, bounds=None,
             log=True, initial=None, confidence: float = 0.95, max_nfev: int | None = None,
             identifiability_tol: float = 1e-6, diff_step: float = 1e-5,
             progress=None, progress_label: str = "identify") -> IdentificationResult:
    """Fit selected numbers of a robot file (or of several robots at once) to measured compliances
    or displacements.

    Parameters
    ----------
    robot : path of a robot file, its parsed dict (e.g. ``yaml.safe_load``; not modified), or a
        :class:`Robot` read from a file (its ``source`` is re-read).
    parameters : list of parameter specs: a path string (``"springs.leg.scale"``,
        ``"chains[0].elements[0].stiffness"``, ``"springs.leg.beam.section.circle.diameter"``,
        ``"springs.foot.stiffness[3][3]"``), a comma-separated string or list of paths tied to
        one value, a dict ``{path, name, lower, upper, log, initial, robots}``, or a
        :class:`Parameter`. A value shared by a YAML alias (``elements: *chain``) is one parameter
        for every chain that uses it. A spring's ``scale`` may be fitted where the file has none
        (it starts at 1).
    measurements : list of :class:`ComplianceMeasurement` / :class:`LoadMeasurement`, or a path of
        a measurements file, or its parsed list (see :func:`measurements_from_list`).
    targets : instead of ``robot`` and ``measurements``, several robots fitted together: a list of
        ``(robot, measurements)`` pairs (or :class:`Target`), or a dict ``{name: (robot,
        measurements)}``. Every robot has its own file and measurements; a parameter applies to
        every robot (its paths must exist in each), to those named by ``Parameter.robots``, or has
        per-robot paths (``Parameter(paths={name: paths})`` or ``"NAME:path"`` strings). The
        residuals of all robots form one least-squares problem.
    bounds : optional, ``{name or path: (lo, hi)}`` or a list of (lo, hi) per parameter, in
        parameter units (None for no bound); overrides the Parameter's own.
    log : fit log-parameters (default; every value must be positive and stays positive), or the
        parameters themselves (``False``; needed for values that may be zero or negative). Per
        parameter through ``Parameter.log``.
    initial : optional ``{name or path: value}`` or list, starting values replacing the file's.
    confidence : level of the intervals (Student t with m - n degrees of freedom).
    max_nfev : model evaluation limit of least_squares (default 100 * (n + 1)).
    identifiability_tol : a singular value of the column-normalised Jacobian below this times the
        largest marks its direction as not determined by the data.
    diff_step : central-difference step (in log p, or in p/|p0|) of the Jacobian at the optimum.
    progress : None (default), True (status lines on stderr), or a callable taking one message
        (a line of text): called at each stage (the fit starting, the Jacobian at the optimum,
        done) and during the fit at most every 2 s with the model evaluations so far and the rms
        relative residual. ``progress_label`` starts each message (default ``"identify"``).

    Returns
    -------
    IdentificationResult
        With ``targets`` of several robots its ``robot``, ``data`` and ``source`` are None; each
        robot's fit is ``result.target(name)``.

    Raises
    ------
    ModelError
        A bad path (named; with several robots, the robot too), a value that is not a number, a
        non-positive value in log mode, an initial value outside its bounds, measurements that do
        not fit the robot, a bad target or robot name.
    ConvergenceError
        The fit fails: the evaluation limit, or the model fails (unreachable pose, singular
        stiffness, an invalid robot) at parameter values the optimizer tries.
    """
    if max_nfev is not None:
        max_nfev = positive_int(max_nfev, "max_nfev")
    report = Reporter(progress, progress_label)
    robots = robots_to_fit(robot, measurements, targets)
    setup = parameter_setup(parameters, robots, bounds, initial, prefixed=targets is not None)
    coords = Coordinates.build(setup.params, *start_values(setup, robots, len(robots) > 1), log)
    model = _Residuals(_problems(robots, setup, coords.p0))
    # one backend for the whole fit (a fit switching backend between evaluations would see
    # their round-off differences as changes of the model): decided for its expected work
    with _backends.workload(_expected_work(robots, setup), FIT_FUNCTIONS):
        optimum = _fit(model, coords, setup.params, report, max_nfev, diff_step)
    return _result(optimum, model, setup, coords, robots, report, identifiability_tol,
                   confidence)


#: the backend functions a fit's model evaluations call
FIT_FUNCTIONS = ("inverse_kinematics", "stiffness_chunk", "robot_inverse_kinematics",
                 "robot_stiffness", "newton_equilibrium", "loaded_stiffness")
#: model evaluations a fit is expected to take per parameter (the optimizer's steps and its
#: finite-difference Jacobians: a few iterations of n + 1 evaluations each, docs/identification.md)
_EVALUATIONS_PER_PARAMETER = 10


def _expected_work(robots, setup) -> int:
    """Postures x chains a fit is expected to evaluate, for the backend choice."""
    per_evaluation = sum(len(rb.measurements) * max(1, len(rb.data.get("chains", ())))
                         for rb in robots)
    return per_evaluation * _EVALUATIONS_PER_PARAMETER * (len(setup.params) + 1)


class _Residuals:
    """All robots' weighted relative residuals (m,) at parameter values p (n,), counting the
    model evaluations; with several robots an error's message names the robot."""

    def __init__(self, problems):
        self.problems = problems
        self.several = len(problems) > 1
        self.evaluations = 0

    def __call__(self, p):
        self.evaluations += 1
        out = []
        for problem in self.problems:
            try:
                out.append(problem.residuals(p))
            except PkmstiffError as exc:
                if self.several and exc.args and isinstance(exc.args[0], str):
                    exc.args = (f"robot {problem.label!r}: {exc.args[0]}",) + exc.args[1:]
                raise
        return np.concatenate(out)


def _problems(robots, setup, p0) -> list:
    """The :class:`Problem` of each robot at the start values ``p0`` (errors here are the
    user's: a path, an alias shared by two parameters)."""
    several = len(robots) > 1
    problems = []
    for k, rb in enumerate(robots):
        try:
            problems.append(Problem(rb.data, rb.source, setup.params,
                                    [where[k] for where in setup.places], p0, rb.measurements,
                                    rb.name if several else None))
        except ModelError as exc:
            raise (for_robot(exc, rb.name) if several else exc) from None
    return problems


@dataclass
class _Optimum:
    """The fit's optimum: the optimizer's solution ``sol``, z and p there, the residual vectors
    at the start (``r0``, its rms ``initial_rms``) and at the optimum (``r``), per robot the
    (fitted Robot, model outputs) and residual pieces there, and the Jacobian J (m, n) in z."""

    sol: object
    z: np.ndarray
    p: np.ndarray
    r0: np.ndarray
    initial_rms: float
    r: np.ndarray
    fitted: list
    pieces: list
    J: np.ndarray


def _fit(model, coords, params, report, max_nfev, diff_step) -> _Optimum:
    """Evaluate the start, optimize, evaluate the optimum and differentiate there."""
    r0 = model(coords.p0)  # errors here (a bad pose, a bad robot) are reported as they are
    initial_rms = float(np.sqrt(np.mean(r0 ** 2)))
    m, n = len(r0), len(params)
    limit = max_nfev or 100 * (n + 1)
    count = sum(len(problem.measurements) for problem in model.problems)
    report.stage(f"fitting {n} parameter{'s' * (n != 1)} to {m} residuals of "
                 f"{count} measurements (rms relative "
                 f"residual at the start {initial_rms:.4g}; at most {limit} optimizer evaluations)")
    sol = _optimize(model, coords, params, report, limit)
    z = sol.x
    p = coords.to_p(z)
    model.evaluations += 1
    fitted = [problem.predict(p) for problem in model.problems]
    pieces = [problem.pieces(outputs) for problem, (_, outputs) in zip(model.problems, fitted)]
    r = np.concatenate([pc[0] for per in pieces for pc in per])
    report.stage(f"optimum after {model.evaluations} model evaluations (rms relative residual "
                 f"{math.sqrt(np.mean(sol.fun ** 2)):.4g}); Jacobian at the optimum "
                 f"({2 * n} evaluations)")
    J = _jacobian(model, coords, z, r, diff_step, params)
    for problem in model.problems:
        problem.set(p)  # leave the working dicts at the optimum
    return _Optimum(sol, z, p, r0, initial_rms, r, fitted, pieces, J)


def _optimize(model, coords, params, report, limit):
    """scipy's least_squares solution in z (bounded, trust-region reflective), checked: a model
    failure at a trial point, the evaluation limit or a failed fit is a ConvergenceError."""
    from scipy.optimize import least_squares

    failures = []

    def fun(z):
        p = coords.to_p(z)
        try:
            out = model(p)
            report.tick(model.evaluations, float(np.sqrt(np.mean(out ** 2))))
            return out
        except PkmstiffError as exc:
            failures.append((p, exc))
            raise ConvergenceError(
                "the fit tried parameter values where the model fails ("
                + ", ".join(f"{par.label} = {v:.6g}" for par, v in zip(params, p))
                + f"): {exc}. Bound the parameters (bounds=..., CLI --bound) or start closer."
            ) from None

    sol = least_squares(fun, coords.start(), bounds=(coords.zlo, coords.zhi), method="trf",
                        x_scale=X_SCALE, xtol=XTOL, ftol=FTOL, gtol=GTOL, max_nfev=limit)
    if sol.status == 0:
        raise ConvergenceError(
            f"the fit did not converge within {sol.nfev} model evaluations (rms relative residual "
            f"{math.sqrt(np.mean(sol.fun ** 2)):.3g}, last values "
            + ", ".join(f"{par.label} = {v:.6g}" for par, v in zip(params, coords.to_p(sol.x)))
            + "); raise max_nfev or start closer", iterations=int(sol.nfev))
    if sol.status < 0 or not np.all(np.isfinite(sol.fun)):
        raise ConvergenceError(f"the fit failed: {sol.message}", iterations=int(sol.nfev))
    return sol


def _jacobian(model, coords, z, r, diff_step, params) -> np.ndarray:
    """d residual / dz (m, n) at the optimum z (residuals ``r`` there): central differences of
    step ``diff_step``, one-sided next to a bound or where the model fails on one side."""
    m, n = len(r), len(z)
    J = np.empty((m, n))
    for k in range(n):
        h = diff_step
        up, down = z.copy(), z.copy()
        up[k] += h
        down[k] -= h
        rp = _residuals_or_none(model, coords, up, up[k] > coords.zhi[k])
        rm = _residuals_or_none(model, coords, down, down[k] < coords.zlo[k])
        if rp is not None and rm is not None:
            J[:, k] = (rp - rm) / (2 * h)
        elif rp is not None:
            J[:, k] = (rp - r) / h
        elif rm is not None:
            J[:, k] = (r - rm) / h
        else:
            raise ConvergenceError(f"cannot differentiate the residuals with respect to "
                                   f"{params[k].label!r} at the optimum: the model fails on both "
                                   "sides")
    return J


def _residuals_or_none(model, coords, z, beyond_bound: bool):
    """The residuals at z, or None beyond a bound or where the model fails."""
    if beyond_bound:
        return None
    try:
        return model(coords.to_p(z))
    except PkmstiffError:
        return None


def _result(opt, model, setup, coords, robots, report, identifiability_tol,
            confidence) -> IdentificationResult:
    """The :class:`IdentificationResult` of the optimum: statistics, estimates, warnings and the
    fit per robot and measurement."""
    stats = fit_statistics(opt.J, opt.r, identifiability_tol, confidence)
    found, values, cov_p, warnings = estimates(setup, coords, opt.z, stats, robots)
    units = [dict(getattr(robot_fit, "units", {})) for robot_fit, _ in opt.fitted]
    warnings += fit_warnings(setup.params, found, stats, robots, units)
    fits, reports = target_fits(robots, model.problems, opt.fitted, opt.pieces, found,
                                setup.places, opt.r, opt.r0, confidence)
    one = fits[0] if len(robots) == 1 else None
    dof, sol = stats["dof"], opt.sol
    report.stage(f"done: {model.evaluations} model evaluations in "
                 f"{report.clock() - report.start:.1f} s")
    return IdentificationResult(
        parameters=found, values=values, covariance=cov_p, correlation=stats["corr"],
        singular_values=stats["sv"], condition_number=stats["cond"],
        null_directions=stats["null_directions"], jacobian=opt.J, residual_vector=opt.r,
        residuals=reports, rms=float(np.sqrt(np.mean(opt.r ** 2))),
        initial_rms=opt.initial_rms, s=math.sqrt(stats["s2"]) if dof > 0 else math.nan, dof=dof,
        confidence=float(confidence), t_value=stats["t"], nfev=int(sol.nfev),
        status=int(sol.status), message=str(sol.message),
        robot=one.robot if one else None, data=one.data if one else None,
        source=one.source if one else None, warnings=warnings, targets=fits,
        evaluations=model.evaluations)
