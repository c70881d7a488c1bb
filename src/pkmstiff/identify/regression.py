"""Stiffness from static load experiments by linear regression (paper section 4.1).

:func:`fit_actuator_stiffness` fits ``deflection = c * load (+ offset)`` and returns the stiffness
``k = 1 / c`` with standard errors, confidence intervals, residuals and R^2;
:func:`fit_compliance_matrix` fits a 6x6 compliance ``t = C w`` from N >= 6 (wrench, twist) pairs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .._util.jsonconv import jsonable
from ..errors import MeasurementError
from .statistics import t_quantile

__all__ = ["ActuatorFit", "fit_actuator_stiffness", "ComplianceFit", "fit_compliance_matrix"]


# -- one actuator: a line -------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class ActuatorFit:
    """Result of :func:`fit_actuator_stiffness`: ``deflection = compliance * load + offset``.

    Units follow the data: loads in force (or moment) units, deflections in length (or rad) units,
    so ``compliance`` is length/force and ``stiffness`` force/length (or N mm/rad for a rotary drive).

    Attributes
    ----------
    loads, deflections : (n,) the data.
    intercept : bool, whether an offset was fitted (else the line passes through the origin).
    compliance : float, the slope c.
    stiffness : float, k = 1 / c.
    offset : float, the fitted deflection at zero load (0 without intercept).
    compliance_std_error : float, standard error of c (OLS: s sqrt((X^T X)^-1)).
    stiffness_std_error : float, standard error of k by the delta method, se(c) / c^2.
    offset_std_error : float (nan without intercept).
    compliance_interval : (lo, hi), confidence interval of c (Student t, ``dof`` degrees).
    stiffness_interval : (lo, hi), the interval of c mapped through k = 1/c: (1/hi, 1/lo); the upper
        end is inf when c's interval reaches zero (the data do not bound the stiffness).
    confidence : float, e.g. 0.95.
    dof : int, residual degrees of freedom, n - 2 (n - 1 without intercept).
    residual_std : float, s = sqrt(sum r^2 / dof), deflection units.
    fitted, residuals : (n,) c * load + offset and deflection - fitted.
    r_squared : float, 1 - SSR/SST with SST centred (with intercept) or sum of deflection^2
        (without intercept, the uncentred R^2 of a line through the origin).
    """

    loads: np.ndarray
    deflections: np.ndarray
    intercept: bool
    compliance: float
    stiffness: float
    offset: float
    compliance_std_error: float
    stiffness_std_error: float
    offset_std_error: float
    compliance_interval: tuple
    stiffness_interval: tuple
    confidence: float
    dof: int
    residual_std: float
    fitted: np.ndarray
    residuals: np.ndarray
    r_squared: float

    def to_dict(self) -> dict:
        """JSON-ready dict (numbers, lists; inf/nan as None)."""
        return jsonable({
            "stiffness": self.stiffness, "stiffness_std_error": self.stiffness_std_error,
            "stiffness_interval": list(self.stiffness_interval),
            "compliance": self.compliance, "compliance_std_error": self.compliance_std_error,
            "compliance_interval": list(self.compliance_interval),
            "offset": self.offset, "offset_std_error": self.offset_std_error,
            "intercept": self.intercept, "confidence": self.confidence, "dof": self.dof,
            "n": int(len(self.loads)), "residual_std": self.residual_std,
            "r_squared": self.r_squared, "loads": self.loads, "deflections": self.deflections,
            "fitted": self.fitted, "residuals": self.residuals,
        })

    def summary(self) -> str:
        pct = f"{100 * self.confidence:g}%"
        lo, hi = self.stiffness_interval
        lines = [
            f"actuator stiffness from {len(self.loads)} static load points "
            f"({'with' if self.intercept else 'without'} offset, {self.dof} degrees of freedom)",
            f"  stiffness   k = {self.stiffness:.6g} +- {self.stiffness_std_error:.3g}   "
            f"{pct} interval [{lo:.6g}, {hi:.6g}]",
            f"  compliance  c = {self.compliance:.6g} +- {self.compliance_std_error:.3g}   "
            f"{pct} interval [{self.compliance_interval[0]:.6g}, {self.compliance_interval[1]:.6g}]",
        ]
        if self.intercept:
            lines.append(f"  offset        {self.offset:.6g} +- {self.offset_std_error:.3g}")
        lines.append(f"  residual std  {self.residual_std:.3g}   R^2 = {self.r_squared:.6f}")
        return "\n".join(lines)


def fit_actuator_stiffness(loads, deflections, *, intercept: bool = True,
                           confidence: float = 0.95) -> ActuatorFit:
    """Actuator (or any 1-dof) stiffness from static load experiments, by linear regression.

    Fits ``deflection = c * load + offset`` (``intercept=False``: ``deflection = c * load``) by
    ordinary least squares and returns k = 1/c (the paper's K_ctr, section 4.1).

    Parameters
    ----------
    loads : (n,) applied forces (or torques), force units.
    deflections : (n,) measured deflections (length, or rad for a rotary drive).
    intercept : fit an offset (a zero error of the gauge); n >= 3 then, else n >= 2.
    confidence : level of the intervals (default 0.95, Student t with ``dof`` degrees).

    Returns
    -------
    ActuatorFit

    Raises
    ------
    MeasurementError
        Shapes differ, non-finite numbers, too few points or all loads equal.
    """
    x, y = _load_points(loads, deflections, intercept)
    p = 2 if intercept else 1
    X = np.column_stack([x, np.ones_like(x)]) if intercept else x[:, None]
    beta, *_ = np.linalg.lstsq(X, y, rcond=None)
    fitted = X @ beta
    r = y - fitted
    dof = len(x) - p
    ssr = float(r @ r)
    s2 = ssr / dof
    cov = s2 * np.linalg.inv(X.T @ X)
    c = float(beta[0])
    se_c = float(math.sqrt(cov[0, 0]))
    t = t_quantile(confidence, dof)
    c_lo, c_hi = c - t * se_c, c + t * se_c
    if c_lo > 0 or c_hi < 0:
        k_int = (1.0 / c_hi, 1.0 / c_lo)  # (both negative: a negative stiffness, bad data)
    else:
        # the interval of c contains 0: k = 1/c is unbounded; report the positive stiffnesses
        # consistent with the data, [1/c_hi, inf) (empty-looking (nan, inf) if c_hi <= 0)
        k_int = (1.0 / c_hi if c_hi > 0 else math.nan, math.inf)
    sst = float(((y - y.mean()) ** 2).sum()) if intercept else float(y @ y)
    r2 = 1.0 - ssr / sst if sst > 0 else math.nan
    return ActuatorFit(
        loads=x, deflections=y, intercept=bool(intercept), compliance=c,
        stiffness=1.0 / c if c != 0 else math.inf, offset=float(beta[1]) if intercept else 0.0,
        compliance_std_error=se_c, stiffness_std_error=se_c / c ** 2 if c != 0 else math.inf,
        offset_std_error=float(math.sqrt(cov[1, 1])) if intercept else math.nan,
        compliance_interval=(c_lo, c_hi), stiffness_interval=k_int, confidence=float(confidence),
        dof=dof, residual_std=math.sqrt(s2), fitted=fitted, residuals=r, r_squared=r2)


def _load_points(loads, deflections, intercept: bool):
    """(loads (n,), deflections (n,)) as floats, checked: same length, finite, enough points for
    the fit with an error estimate, loads that are not all equal (not all zero)."""
    x = np.asarray(loads, dtype=float).ravel()
    y = np.asarray(deflections, dtype=float).ravel()
    if x.shape != y.shape:
        raise MeasurementError(f"loads and deflections must have the same length, got {len(x)} "
                               f"and {len(y)}")
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
        raise MeasurementError("loads and deflections must be finite numbers")
    p = 2 if intercept else 1
    if len(x) < p + 1:
        raise MeasurementError(f"need at least {p + 1} (load, deflection) points to fit "
                               f"{'a slope and an offset' if intercept else 'a slope'} with an error "
                               f"estimate, got {len(x)}")
    spread = np.ptp(x) if intercept else np.max(np.abs(x))
    if spread == 0:
        raise MeasurementError("the loads must not all be equal" if intercept
                               else "the loads must not all be zero")
    return x, y


# -- a 6x6 compliance -----------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class ComplianceFit:
    """Result of :func:`fit_compliance_matrix`: ``twist = compliance @ wrench``.

    Attributes
    ----------
    compliance : (6, 6) fitted C (rows twist components tx..rz, columns wrench components Fx..Mz).
    std_error : (6, 6) standard error of each entry.
    symmetric : bool, whether C was constrained symmetric.
    asymmetry : float, max |C_ij - C_ji| / sqrt(C_ii C_jj) of the fit (0 when constrained).
    asymmetry_z : float, max |C_ij - C_ji| / sqrt(se_ij^2 + se_ji^2): above ~3 the data are not
        consistent with a symmetric compliance (0 when constrained; nan without dof).
    eigenvalues : (6,) eigenvalues of the symmetric part scaled by its diagonal, D^-1/2 C D^-1/2.
    positive_definite : bool.
    stiffness : (6, 6) or None, inverse of the symmetric part if it is positive definite.
    stiffness_std_error : (6, 6) or None, by the delta method dK = -K dC K.
    residuals : (N, 6) twist - C wrench.
    residual_std : (6,) per twist component (unconstrained fit) or the weighted pooled estimate
        times each component's weight scale (symmetric fit).
    dof : int, N - 6 per component (unconstrained), 6 N - 21 (symmetric).
    confidence : float; interval : (2, 6, 6) lower and upper ends of the per-entry intervals.
    """

    compliance: np.ndarray
    std_error: np.ndarray
    symmetric: bool
    asymmetry: float
    asymmetry_z: float
    eigenvalues: np.ndarray
    positive_definite: bool
    stiffness: np.ndarray | None
    stiffness_std_error: np.ndarray | None
    wrenches: np.ndarray
    twists: np.ndarray
    residuals: np.ndarray
    residual_std: np.ndarray
    dof: int
    confidence: float
    interval: np.ndarray

    def to_dict(self) -> dict:
        return jsonable({
            "compliance": self.compliance, "std_error": self.std_error, "symmetric": self.symmetric,
            "asymmetry": self.asymmetry, "asymmetry_z": self.asymmetry_z,
            "eigenvalues": self.eigenvalues, "positive_definite": self.positive_definite,
            "stiffness": self.stiffness, "stiffness_std_error": self.stiffness_std_error,
            "residual_std": self.residual_std, "dof": self.dof, "confidence": self.confidence,
            "interval": self.interval, "residuals": self.residuals,
        })


def fit_compliance_matrix(wrenches, twists, *, symmetric: bool = False,
                          confidence: float = 0.95) -> ComplianceFit:
    """A 6x6 compliance (e.g. of an actuator with its transmission, ``K_act`` of the paper) from
    static load experiments: ``twist_n = C wrench_n`` for N >= 6 pairs, by least squares.

    Parameters
    ----------
    wrenches : (N, 6) applied wrenches (Fx, Fy, Fz, Mx, My, Mz), force and force*length units.
    twists : (N, 6) measured small displacements (tx, ty, tz, rx, ry, rz), length and rad.
    symmetric : False (default): each row of C by its own ordinary least squares (36 numbers, the
        asymmetry of the result is reported as a check of the data); True: C constrained symmetric
        (21 numbers), weighted least squares with each twist component weighted by 1/its residual
        std from the unconstrained fit (or 1/its rms when N = 6).
    confidence : level of the per-entry intervals (Student t).

    Returns
    -------
    ComplianceFit

    Raises
    ------
    MeasurementError
        Shapes, non-finite numbers, N < 6, or wrenches that do not span all six directions.
    """
    W, T = _load_pairs(wrenches, twists)
    N = len(W)
    G = np.linalg.inv(W.T @ W)
    Ct, *_ = np.linalg.lstsq(W, T, rcond=None)
    C_free = Ct.T  # (6, 6): row j from regressing twist component j on the wrenches
    R_free = T - W @ C_free.T
    dof_free = N - 6
    s_free = np.sqrt((R_free ** 2).sum(axis=0) / dof_free) if dof_free > 0 else np.full(6, np.nan)
    if not symmetric:
        C, R, dof = C_free, R_free, dof_free
        se = np.sqrt(np.outer(s_free ** 2, np.diag(G)))  # se[j, k] = s_j sqrt(G_kk)
        cov_vec = np.zeros((36, 36))
        for j in range(6):
            cov_vec[6 * j:6 * j + 6, 6 * j:6 * j + 6] = s_free[j] ** 2 * G
        resid_std = s_free
    else:
        C, R, dof, se, cov_vec, resid_std = _symmetric_fit(W, T, s_free, dof_free)
    t = t_quantile(confidence, dof)
    interval = np.stack([C - t * se, C + t * se])
    d = np.sqrt(np.abs(np.diag(C)))
    d[d == 0] = 1.0
    asym = float(np.max(np.abs(C - C.T) / np.outer(d, d)))
    if symmetric:
        asym_z = 0.0
    elif dof_free > 0:
        den = np.sqrt(se ** 2 + se.T ** 2)
        off = ~np.eye(6, dtype=bool)
        asym_z = float(np.max(np.abs(C - C.T)[off] / np.where(den[off] > 0, den[off], np.inf)))
    else:
        asym_z = math.nan
    Cs = 0.5 * (C + C.T)
    ev = np.linalg.eigvalsh(Cs / np.outer(d, d))
    pd = bool(np.all(np.diag(Cs) > 0) and ev[0] > 1e-12 * ev[-1])
    K, K_se = _stiffness(Cs, cov_vec) if pd else (None, None)
    return ComplianceFit(C, se, bool(symmetric), asym, asym_z, ev, pd, K, K_se, W, T, R,
                         np.asarray(resid_std, dtype=float), int(dof), float(confidence), interval)


def _load_pairs(wrenches, twists):
    """(W (N, 6), T (N, 6)) as floats, checked: shapes, finite, N >= 6, wrenches spanning all six
    directions (column-scaled singular values)."""
    W = np.asarray(wrenches, dtype=float)
    T = np.asarray(twists, dtype=float)
    if W.ndim != 2 or W.shape[1:] != (6,) or T.shape != W.shape:
        raise MeasurementError(f"wrenches and twists must both have shape (N, 6), got {W.shape} "
                               f"and {T.shape}")
    if not (np.all(np.isfinite(W)) and np.all(np.isfinite(T))):
        raise MeasurementError("wrenches and twists must be finite numbers")
    N = len(W)
    if N < 6:
        raise MeasurementError(f"a 6x6 compliance needs at least 6 (wrench, twist) pairs, got {N}")
    colscale = np.abs(W).max(axis=0)
    colscale[colscale == 0] = 1.0
    sv = np.linalg.svd(W / colscale, compute_uv=False)
    if sv[-1] <= 1e-10 * sv[0]:
        raise MeasurementError("the wrenches do not span all six directions (force and moment "
                               "components): the compliance is not determined")
    return W, T


def _symmetric_fit(W, T, s_free, dof_free):
    """The compliance constrained symmetric (21 numbers), by least squares with each twist
    component weighted by 1/its unconstrained residual std (or 1/its rms without dof):
    (C, residuals, dof, std errors (6, 6), covariance of the row-major vec(C) (36, 36),
    residual std per component (6,))."""
    N = len(W)
    if dof_free > 0 and np.all(s_free > 0):
        wscale = s_free
    else:
        wscale = np.sqrt((T ** 2).mean(axis=0))
        wscale[wscale == 0] = 1.0
    iu = np.triu_indices(6)
    index = np.zeros((6, 6), dtype=int)
    index[iu] = np.arange(21)
    index[(iu[1], iu[0])] = np.arange(21)
    A = np.zeros((N, 6, 21))
    for j in range(6):
        for k in range(6):
            A[:, j, index[j, k]] += W[:, k]
    Aw = (A / wscale[None, :, None]).reshape(6 * N, 21)
    bw = (T / wscale).reshape(6 * N)
    x, *_ = np.linalg.lstsq(Aw, bw, rcond=None)
    C = x[index]
    R = T - W @ C.T
    dof = 6 * N - 21
    rw = (R / wscale).ravel()
    s2 = float(rw @ rw) / dof
    cov_x = s2 * np.linalg.inv(Aw.T @ Aw)
    flat = index.ravel()
    cov_vec = cov_x[np.ix_(flat, flat)]
    se = np.sqrt(np.diag(cov_vec)).reshape(6, 6)
    return C, R, dof, se, cov_vec, math.sqrt(s2) * wscale


def _stiffness(Cs, cov_vec):
    """(K, std errors of K) of a positive definite symmetric compliance ``Cs`` whose entries have
    the covariance ``cov_vec`` (row-major vec), by the delta method dK = -K dC K."""
    K = np.linalg.inv(Cs)
    K = 0.5 * (K + K.T)
    # vec(dK) = -(K kron K) vec(dCs) (row-major vec, K symmetric); vec(dCs) = S vec(dC)
    S = 0.5 * (np.eye(36) + _commutation(6))
    Jk = -np.kron(K, K) @ S
    K_se = np.sqrt(np.abs(np.diag(Jk @ cov_vec @ Jk.T))).reshape(6, 6)
    return K, K_se


def _commutation(n: int) -> np.ndarray:
    """P with P vec(A) = vec(A^T) for row-major vec of (n, n) matrices."""
    P = np.zeros((n * n, n * n))
    for i in range(n):
        for j in range(n):
            P[i * n + j, j * n + i] = 1.0
    return P
