"""Statistics of a least-squares fit: Student t quantiles, the linearised statistics at the
optimum (identifiability, covariance, correlation) and the fitted parameters' estimates with
their standard errors, intervals and warnings."""

from __future__ import annotations

import math

import numpy as np

from ..errors import InputError
from .results import ParameterEstimate

__all__ = ["t_quantile", "fit_statistics", "estimates", "fit_warnings"]


def t_quantile(confidence: float, dof: int) -> float:
    """The two-sided Student t quantile of level ``confidence`` with ``dof`` degrees of freedom
    (nan without degrees of freedom)."""
    # the Student t quantile (scipy.stats would take seconds to import)
    from scipy.special import stdtrit

    if not 0.0 < confidence < 1.0:
        raise InputError(f"confidence must lie in (0, 1), got {confidence!r}",
                         argument="confidence")
    return float(stdtrit(dof, 0.5 + 0.5 * confidence)) if dof > 0 else math.nan


def fit_statistics(J, r, identifiability_tol, confidence) -> dict:
    """Linearised statistics of a least-squares fit in coordinates z from the Jacobian J (m, n)
    and the residuals r (m,) at the optimum: s^2, the column-scaled singular values, the null
    directions, identifiability, cov(z) = s^2 (J^T J)^-1 on the determined directions, the
    standard errors, the correlation and the Student t quantile."""
    m, n = J.shape
    warnings = []
    dof = m - n
    s2 = float(r @ r) / dof if dof > 0 else math.nan
    if dof <= 0:
        warnings.append(f"{m} residuals for {n} parameters leave no degrees of freedom: no error "
                        "estimate (standard errors and intervals are nan)")
    t = t_quantile(confidence, dof) if dof > 0 else math.nan
    colnorm = np.linalg.norm(J, axis=0)
    big = colnorm.max() if colnorm.size else 0.0
    no_effect = colnorm <= 1e-12 * max(big, 1e-300)
    Js = J / np.where(no_effect, 1.0, colnorm)
    Js[:, no_effect] = 0.0
    _, sv, Vt = np.linalg.svd(Js, full_matrices=False)
    smax = sv[0] if sv.size and sv[0] > 0 else 1.0
    null = sv <= identifiability_tol * smax
    V = Vt.T
    null_dirs = [V[:, k] for k in np.nonzero(null)[0]]
    loading = np.sum(V[:, null] ** 2, axis=1) if null.any() else np.zeros(n)
    ident = ~no_effect & (loading < 1e-2)
    cond = float(sv[0] / sv[-1]) if sv[-1] > 0 else math.inf
    # covariance in z: s^2 (J^T J)^-1 = s^2 D^-1 (Js^T Js)^+ D^-1 on the determined directions
    keep = ~null
    inv = (V[:, keep] / sv[keep] ** 2) @ V[:, keep].T
    d = np.where(no_effect, 1.0, colnorm)
    cov_z = s2 * inv / np.outer(d, d)
    bad = ~ident
    cov_z[bad, :] = np.nan
    cov_z[:, bad] = np.nan
    cov_z[bad, bad] = math.inf
    se_z = np.sqrt(np.diag(cov_z))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov_z / np.sqrt(np.outer(np.diag(cov_z), np.diag(cov_z)))
    corr[bad, :] = np.nan
    corr[:, bad] = np.nan
    return {"dof": dof, "s2": s2, "t": t, "sv": sv, "cond": cond, "null_directions": null_dirs,
            "no_effect": no_effect, "ident": ident, "cov_z": cov_z, "se_z": se_z, "corr": corr,
            "warnings": warnings}


def estimates(setup, coords, z, stats, robots):
    """The fitted parameters in their own units: (tuple of :class:`ParameterEstimate`,
    {name: value}, the covariance (n, n) in parameter units, warnings).

    ``setup`` is the fit's :class:`~pkmstiff.identify.parameters.Setup`, ``coords`` its
    :class:`~pkmstiff.identify.parameters.Coordinates`, ``z`` the optimum in those coordinates,
    ``stats`` the :func:`fit_statistics` there, ``robots`` the fit's robots (``name`` attributes).
    In log mode the standard error is p se(log p) (delta method) and the interval
    exp(log p +- t se(log p)); a parameter the data do not determine gets the widest interval."""
    params, places = setup.params, setup.places
    ident, se_z, t = stats["ident"], stats["se_z"], stats["t"]
    zlo, zhi, logs, lin_scale = coords.zlo, coords.zhi, coords.logs, coords.lin_scale
    warnings = list(stats["warnings"])
    p = coords.to_p(z)
    g = coords.dp_dz(z)
    cov_p = stats["cov_z"] * np.outer(g, g)
    out, values = [], {}
    for k, par in enumerate(params):
        at_bound = bool(z[k] - zlo[k] < 1e-6 or zhi[k] - z[k] < 1e-6)
        if logs[k]:
            se = p[k] * se_z[k]
            with np.errstate(over="ignore"):
                lo_, hi_ = p[k] * np.exp(-t * se_z[k]), p[k] * np.exp(t * se_z[k])
            if not ident[k]:
                lo_, hi_ = 0.0, math.inf
        else:
            se = lin_scale[k] * se_z[k]
            lo_, hi_ = (p[k] - t * se, p[k] + t * se) if ident[k] else (-math.inf, math.inf)
        if at_bound:
            warnings.append(f"{par.label} = {p[k]:.6g} sits on a bound: its interval assumes an "
                            "interior optimum and is not meaningful")
        out.append(ParameterEstimate(
            name=par.label, paths=setup.paths_of[k], initial=float(coords.p0[k]), value=float(p[k]),
            std_error=float(se), interval=(float(lo_), float(hi_)),
            relative_std_error=float(se / abs(p[k])) if p[k] != 0 else math.inf,
            identifiable=bool(ident[k]), at_bound=at_bound, log=bool(logs[k]),
            robots=tuple(rb.name for rb, here in zip(robots, places[k]) if here),
            factors=setup.factors_of[k]))
        values[par.label] = float(p[k])
    return tuple(out), values, cov_p, warnings


def fit_warnings(params, found, stats, robots, units) -> list:
    """Warnings about the fitted parameters (after those of :func:`estimates`): no effect on the
    measured quantities, poorly determined, applied to robots of different units (``units``: per
    robot its units dict), not identifiable."""
    ident, no_effect = stats["ident"], stats["no_effect"]
    warnings = [f"{params[k].label} has no effect on the measured quantities"
                for k in np.nonzero(no_effect)[0]]
    for est in found:
        if est.identifiable and est.relative_std_error > 0.5:
            warnings.append(f"{est.name} is poorly determined (relative standard error "
                            f"{est.relative_std_error:.0%}): its effect is small against the "
                            "residuals; fix it or add measurements where it matters")
    for est in found:
        mine = {tuple(sorted(units[k].items())) for k, rb in enumerate(robots)
                if rb.name in est.robots}
        if len(mine) > 1:
            warnings.append(f"{est.name} applies to robots with different units ("
                            + "; ".join(f"{rb.name}: {', '.join(units[k].values())}"
                                        for k, rb in enumerate(robots) if rb.name in est.robots)
                            + "): the same number goes into each file unless a factor converts it")
    if stats["null_directions"]:
        names = ", ".join(params[k].label for k in np.nonzero(~ident & ~no_effect)[0])
        if names:
            warnings.append(f"not identifiable from these measurements: {names} (their effects "
                            "cancel along a combination; fix all but one, or add measurements)")
    return warnings
