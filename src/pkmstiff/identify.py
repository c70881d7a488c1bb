"""Stiffness parameters from measurements (paper section 4.1, and beyond it).

Two tools, documented in ``docs/identification.md``:

1. **Actuator stiffness from static load experiments** (paper 4.1): :func:`fit_actuator_stiffness`
   fits ``deflection = c * load (+ offset)`` by linear regression and returns the stiffness
   ``k = 1 / c`` with standard errors, confidence intervals, residuals and R^2;
   :func:`fit_compliance_matrix` fits a 6x6 compliance ``t = C w`` from N >= 6 (wrench, twist)
   pairs. :func:`plot_residuals` draws a residual plot (needs matplotlib: ``pkmstiff[plot]``).

2. **Identification of selected parameters of a robot file**: :func:`identify` changes numbers of the
   robot file's parsed YAML (addressed by paths like ``springs.leg.scale`` or
   ``chains[0].elements[0].stiffness``), rebuilds the robot with
   :func:`pkmstiff.robotfile.robot_from_dict` and fits them by nonlinear least squares
   (``scipy.optimize.least_squares``, in log-parameters by default so they stay positive) to measured
   Cartesian compliance matrices (or some of their 3x3 blocks) or (wrench, displacement) pairs at
   several postures. The result reports the fitted values with standard errors and confidence
   intervals from the Jacobian at the optimum, the correlation matrix, an identifiability
   diagnostic, the residual at each posture and the fitted robot (writable back to YAML).
   ``identify(targets=[(robot, measurements), ...], parameters=...)`` fits several robots at once
   (each with its own file and measurements), with parameters shared by all of them, private to
   some (``Parameter.robots``, ``"NAME:path"``) or with per-robot paths and factors.

Nothing here imports matplotlib unless a plot is asked for.
"""

from __future__ import annotations

import copy
import csv
import dataclasses
import difflib
import io
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from .errors import (ConvergenceError, MeasurementError, MissingDependencyError, ModelError,
                     PkmstiffError)
from .robotdict import format_path, parse_path

__all__ = [
    "MeasurementError",
    "MissingDependencyError",
    "ActuatorFit",
    "fit_actuator_stiffness",
    "read_load_csv",
    "ComplianceFit",
    "fit_compliance_matrix",
    "plot_residuals",
    "parse_path",
    "get_value",
    "set_value",
    "Parameter",
    "ComplianceMeasurement",
    "LoadMeasurement",
    "compliance_measurement",
    "load_measurement",
    "measurements_from_list",
    "load_measurements",
    "ParameterEstimate",
    "MeasurementResidual",
    "IdentificationResult",
    "Target",
    "TargetFit",
    "identify",
    "BLOCKS",
]

#: the 3x3 blocks of a 6x6 compliance (rows, columns): translations per force (length/force),
#: rotations per moment (rad/(force length)) and the coupling C[0:3, 3:6] (translation per moment,
#: 1/force; its transpose C[3:6, 0:3] is the same numbers for a symmetric matrix)
BLOCKS = {
    "translational": (slice(0, 3), slice(0, 3)),
    "rotational": (slice(3, 6), slice(3, 6)),
    "coupling": (slice(0, 3), slice(3, 6)),
}
COMPONENTS = ("tx", "ty", "tz", "rx", "ry", "rz")


# =================================================================================================
# numbers
# =================================================================================================
_NUMBER = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
_FLOAT = re.compile(rf"^\s*{_NUMBER}\s*$")
_ANGLE = re.compile(rf"^\s*({_NUMBER})\s*(deg|rad)\s*$")


def _scalar(value):
    """A number from a YAML value: int/float, a numeric string (YAML 1.1 reads ``1e-4`` as a
    string) or an angle string ``'90deg'`` / ``'1.2rad'`` (returned in rad). None if not a number."""
    if isinstance(value, bool):
        return None
    if isinstance(value, (int, float, np.integer, np.floating)):
        return float(value)
    if isinstance(value, str):
        if _FLOAT.match(value):
            return float(value)
        m = _ANGLE.match(value)
        if m:
            v = float(m.group(1))
            return math.radians(v) if m.group(2) == "deg" else v
    return None


def _array(value, shape, what, *, file=None, key=None, allow_nan=False) -> np.ndarray:
    """A float array of the given shape from nested lists (numbers may be numeric strings)."""
    def conv(v):
        if v is None and allow_nan:
            return np.nan
        s = _scalar(v)
        if s is None:
            raise MeasurementError(f"{what}: expected numbers, got {v!r}", file=file, key=key)
        return s

    try:
        arr = np.asarray(value, dtype=object) if isinstance(value, (list, tuple, np.ndarray)) \
            else None
    except ValueError:  # ragged nested lists
        arr = None
    if arr is None or arr.shape != tuple(shape):
        ragged = arr is None or (arr.dtype == object and arr.ndim < len(shape)
                                 and any(isinstance(v, (list, tuple)) for v in arr.ravel()))
        got = ("rows of different lengths" if ragged and isinstance(value, (list, tuple))
               else f"shape {'x'.join(map(str, arr.shape))}" if arr is not None else repr(value))
        raise MeasurementError(f"{what}: expected shape {'x'.join(map(str, shape))}, got {got}",
                               file=file, key=key)
    out = np.vectorize(conv, otypes=[float])(arr) if arr.size else arr.astype(float)
    if not allow_nan and not np.all(np.isfinite(out)):
        raise MeasurementError(f"{what}: numbers must be finite", file=file, key=key)
    return out


# =================================================================================================
# 1. actuator stiffness from static load experiments
# =================================================================================================
def _t_quantile(confidence: float, dof: int) -> float:
    from scipy.special import stdtrit  # Student t quantile (scipy.stats takes seconds to import)

    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must lie in (0, 1), got {confidence!r}")
    return float(stdtrit(dof, 0.5 + 0.5 * confidence)) if dof > 0 else math.nan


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
        return _jsonable({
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
    X = np.column_stack([x, np.ones_like(x)]) if intercept else x[:, None]
    spread = np.ptp(x) if intercept else np.max(np.abs(x))
    if spread == 0:
        raise MeasurementError("the loads must not all be equal" if intercept
                               else "the loads must not all be zero")
    beta, *_ = np.linalg.lstsq(X, y, rcond=None)
    fitted = X @ beta
    r = y - fitted
    dof = len(x) - p
    ssr = float(r @ r)
    s2 = ssr / dof
    cov = s2 * np.linalg.inv(X.T @ X)
    c = float(beta[0])
    se_c = float(math.sqrt(cov[0, 0]))
    t = _t_quantile(confidence, dof)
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


def read_load_csv(path, *, load_column: str = "load", deflection_column: str = "deflection"):
    """Read (load, deflection) pairs from a CSV file: two arrays (n,).

    The file has a header row naming the columns (``load``, ``deflection``, case-insensitive; other
    columns are ignored) or no header and exactly the two columns load, deflection. Delimiter
    comma, semicolon or tab; lines starting with ``#`` and blank lines are skipped.
    """
    from ._util.checks import available_memory, format_bytes

    path = Path(path)
    if path.exists() and not path.is_dir() and not path.is_file():
        raise MeasurementError("cannot read CSV file: not a regular file (a device or pipe)",
                               file=str(path))
    try:
        size = path.stat().st_size if path.is_file() else 0
        free = available_memory()
        if free is not None and 20 * size > free:  # the text, its lines and the parsed rows
            raise MeasurementError(f"cannot read CSV file: {format_bytes(size)} would need about "
                                   f"{format_bytes(20 * size)} of memory to parse "
                                   f"({format_bytes(free)} available)", file=str(path))
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise MeasurementError(f"cannot read CSV file: {exc.strerror or exc}", file=str(path)) from None
    except UnicodeDecodeError:
        raise MeasurementError("cannot read CSV file: not UTF-8 text", file=str(path)) from None
    lines = [ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    if not lines:
        raise MeasurementError("the CSV file has no data", file=str(path))
    delim = next((d for d in (";", "\t", ",") if d in lines[0]), ",")
    rows = [[c.strip() for c in row] for row in csv.reader(io.StringIO("\n".join(lines)),
                                                          delimiter=delim)]
    header = [c.lower() for c in rows[0]]
    if all(_scalar(c) is not None for c in rows[0]):
        if len(rows[0]) != 2:
            raise MeasurementError(f"a CSV file without a header must have exactly two columns "
                                   f"(load, deflection); the first row has {len(rows[0])}",
                                   file=str(path))
        i_load, i_defl, body, first = 0, 1, rows, 1
    else:
        missing = [c for c in (load_column, deflection_column) if c.lower() not in header]
        if missing:
            raise MeasurementError(f"CSV header {rows[0]} lacks the column(s) "
                                   f"{', '.join(map(repr, missing))}", file=str(path))
        i_load, i_defl = header.index(load_column.lower()), header.index(deflection_column.lower())
        body, first = rows[1:], 2
    loads, defl = [], []
    for n, row in enumerate(body):
        vals = []
        for i in (i_load, i_defl):
            v = _scalar(row[i]) if i < len(row) else None
            if v is None or not math.isfinite(v):
                raise MeasurementError(f"data row {n + first}: column {i + 1} is "
                                       f"{row[i] if i < len(row) else 'missing'!r}, not a number",
                                       file=str(path))
            vals.append(v)
        loads.append(vals[0])
        defl.append(vals[1])
    return np.array(loads), np.array(defl)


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
        return _jsonable({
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
        resid_std = math.sqrt(s2) * wscale
    t = _t_quantile(confidence, dof)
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
    K = K_se = None
    if pd:
        K = np.linalg.inv(Cs)
        K = 0.5 * (K + K.T)
        # vec(dK) = -(K kron K) vec(dCs) (row-major vec, K symmetric); vec(dCs) = S vec(dC)
        S = 0.5 * (np.eye(36) + _commutation(6))
        Jk = -np.kron(K, K) @ S
        K_se = np.sqrt(np.abs(np.diag(Jk @ cov_vec @ Jk.T))).reshape(6, 6)
    return ComplianceFit(C, se, bool(symmetric), asym, asym_z, ev, pd, K, K_se, W, T, R,
                         np.asarray(resid_std, dtype=float), int(dof), float(confidence), interval)


def _commutation(n: int) -> np.ndarray:
    """P with P vec(A) = vec(A^T) for row-major vec of (n, n) matrices."""
    P = np.zeros((n * n, n * n))
    for i in range(n):
        for j in range(n):
            P[i * n + j, j * n + i] = 1.0
    return P


# =================================================================================================
# plots
# =================================================================================================
def _figure(nrows=1, ncols=1, size=(7.0, 5.0)):
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError:
        raise MissingDependencyError(
            "plotting needs matplotlib, which is not installed; install it with "
            "pip install 'pkmstiff[plot]' (or pip install matplotlib)") from None
    fig = Figure(figsize=size)
    FigureCanvasAgg(fig)
    return fig, fig.subplots(nrows, ncols, squeeze=False)


def plot_residuals(fit, path, *, title: str | None = None) -> Path:
    """Residual plot of a fit, written to ``path`` (format from the extension: .png, .pdf, .svg).

    ``fit`` is an :class:`ActuatorFit` (data with the fitted line above, residuals against the load
    below with +-2 s bands), a :class:`ComplianceFit` (residuals of each twist component against the
    experiment index) or an :class:`IdentificationResult` (relative residual entries of each
    measurement). Uses matplotlib's object API (no pyplot, no global backend change).

    Raises
    ------
    MissingDependencyError
        matplotlib is not installed (``pip install 'pkmstiff[plot]'``).
    """
    path = Path(path)
    if isinstance(fit, ActuatorFit):
        fig, ax = _figure(2, 1, (7.0, 6.0))
        top, bottom = ax[0, 0], ax[1, 0]
        order = np.argsort(fit.loads)
        top.plot(fit.loads, fit.deflections, "o", label="measured")
        top.plot(fit.loads[order], fit.fitted[order], "-",
                 label=f"fit: k = {fit.stiffness:.4g} ± {fit.stiffness_std_error:.2g}")
        top.set_ylabel("deflection")
        top.legend(loc="best")
        top.grid(True, alpha=0.3)
        bottom.axhline(0.0, color="k", lw=0.8)
        for sgn in (-2, 2):
            bottom.axhline(sgn * fit.residual_std, color="0.5", ls="--", lw=0.8)
        bottom.plot(fit.loads, fit.residuals, "o")
        bottom.set_xlabel("load")
        bottom.set_ylabel("residual (±2 s dashed)")
        bottom.grid(True, alpha=0.3)
        fig.suptitle(title or "actuator stiffness: static load experiment")
    elif isinstance(fit, ComplianceFit):
        fig, ax = _figure(3, 2, (9.0, 7.0))
        n = np.arange(1, len(fit.residuals) + 1)
        for j in range(6):
            a = ax[j % 3, j // 3]
            a.axhline(0.0, color="k", lw=0.8)
            a.plot(n, fit.residuals[:, j], "o")
            a.set_ylabel(f"{COMPONENTS[j]} residual")
            a.grid(True, alpha=0.3)
        for a in ax[-1]:
            a.set_xlabel("experiment")
        fig.suptitle(title or "6x6 compliance fit: residuals")
    elif isinstance(fit, IdentificationResult):
        fig, ax = _figure(1, 1, (8.0, 4.5))
        a = ax[0, 0]
        a.axhline(0.0, color="k", lw=0.8)
        for i, m in enumerate(fit.residuals):
            a.plot(np.full(len(m.entries), i), m.entries, "o", alpha=0.7)
        a.set_xticks(range(len(fit.residuals)))
        several = len(fit.targets) > 1
        a.set_xticklabels([f"{m.target}: {m.name}" if several else m.name for m in fit.residuals],
                          rotation=30, ha="right")
        a.set_ylabel("relative residual (weighted)")
        a.grid(True, alpha=0.3)
        fig.suptitle(title or f"identification: rms relative residual {fit.rms:.3g}")
    else:
        raise TypeError(f"plot_residuals expects an ActuatorFit, ComplianceFit or "
                        f"IdentificationResult, got {type(fit).__name__}")
    fig.tight_layout()
    try:
        fig.savefig(path)
    except (OSError, ValueError) as exc:
        raise MeasurementError(f"cannot write the plot: {exc}", file=str(path)) from None
    return path


# =================================================================================================
# 2. parameter paths into a robot file's parsed dict
# =================================================================================================
def _format_tokens(tokens) -> str:
    return format_path(tokens) or "(the top level)"


def _describe(node) -> str:
    if isinstance(node, dict):
        return f"a mapping (keys: {', '.join(map(str, node)) or 'none'})"
    if isinstance(node, list):
        return f"a list of {len(node)} items"
    return f"{node!r}"


def _locate(data, path: str, *, file=None, create_scale=True):
    """(container, key) of the number a path addresses, with clear errors."""
    tokens = parse_path(path)
    node = data
    for k, tok in enumerate(tokens):
        here = _format_tokens(tokens[:k])
        last = k == len(tokens) - 1
        if isinstance(node, dict):
            key = tok
            if key not in node and isinstance(tok, str) and re.fullmatch(r"-?\d+", tok) \
                    and int(tok) in node:
                key = int(tok)
            if key not in node and isinstance(tok, int) and str(tok) in node:
                key = str(tok)
            if key not in node:
                if (last and create_scale and tok == "scale" and len(tokens) == 3
                        and tokens[0] == "springs"):
                    return node, "scale"  # a spring's scale may be fitted where the file has none
                if isinstance(tok, int):
                    raise ModelError(f"{here} is {_describe(node)}, not a list: no index [{tok}]",
                                     file=file, key=path)
                names = [str(n) for n in node]
                close = difflib.get_close_matches(str(tok), names, n=1)
                hint = f"; did you mean {close[0]!r}?" if close else ""
                raise ModelError(f"no key {tok!r} in {here} (keys there: "
                                 f"{', '.join(names) or 'none'}){hint}", file=file, key=path)
            if last:
                return node, key
            node = node[key]
        elif isinstance(node, list):
            if not isinstance(tok, int):
                raise ModelError(f"{here} is a list of {len(node)} items: address an item with "
                                 f"[i] (e.g. {here}[0]), not .{tok}", file=file, key=path)
            if not 0 <= tok < len(node):
                raise ModelError(f"index [{tok}] out of range: {here} has {len(node)} items "
                                 f"(indices 0..{len(node) - 1})", file=file, key=path)
            if last:
                return node, tok
            node = node[tok]
        else:
            raise ModelError(f"{here} is the value {node!r}, which has no "
                             f"{'index' if isinstance(tok, int) else 'key'} "
                             f"{_format_tokens([tok])!r}", file=file, key=path)
    raise ModelError("a parameter path must name a value", file=file, key=path)  # pragma: no cover


def _mirror(tokens, root, file=None):
    """The symmetric partner (row list, column index) of an off-diagonal entry [i][j] of a spring's
    ``stiffness:`` or ``compliance:`` matrix (so that the matrix stays symmetric), or None."""
    if not (len(tokens) >= 3 and tokens[-3] in ("stiffness", "compliance")
            and isinstance(tokens[-2], int) and isinstance(tokens[-1], int)
            and tokens[-2] != tokens[-1]):
        return None
    owner, mkey = _locate(root, _format_tokens(tokens[:-2]), file=file)
    M = owner[mkey]
    i, j = tokens[-2], tokens[-1]
    if (isinstance(M, list) and all(isinstance(r, list) and len(r) == len(M) for r in M)
            and j < len(M)):
        return M[j], i
    return None


def get_value(data, path: str) -> float:
    """The number at ``path`` in a robot file's parsed dict (angles like ``'90deg'`` in rad; a
    spring's absent ``scale`` is 1)."""
    container, key = _locate(data, path)
    if isinstance(container, dict) and key not in container:
        return 1.0
    value = _scalar(container[key])
    if value is None:
        raise ModelError(f"the value there is not a number but {_describe(container[key])}",
                         key=path)
    return value


def set_value(data, path: str, value: float) -> None:
    """Set the number at ``path`` in place (and its symmetric partner for an off-diagonal entry of
    a spring's ``stiffness``/``compliance`` matrix). Objects shared by YAML aliases change
    everywhere they are used."""
    tokens = parse_path(path)
    container, key = _locate(data, path)
    old = container.get(key, 1.0) if isinstance(container, dict) else container[key]
    if _scalar(old) is None:
        raise ModelError(f"the value there is not a number but {_describe(old)}", key=path)
    container[key] = float(value)
    m = _mirror(tokens, data)
    if m is not None:
        m[0][m[1]] = float(value)


# =================================================================================================
# parameters and measurements
# =================================================================================================
@dataclass(frozen=True)
class Parameter:
    """A parameter to identify.

    paths : the places in the robot dict that take its value: a tuple of path strings (several
        paths tie values that are not already shared by a YAML alias; see the docs), or, in a fit of
        several robots, a dict ``{robot name: paths}`` giving each robot its own paths. A path may
        be a pair ``(path, factor)``: the number there is ``factor * value`` (e.g. a bar diameter
        that is a fixed fraction of another robot's limb diameter); default factor 1. In a fit of
        several robots a path string ``"NAME:path"`` is that robot's path.
    name : str, for reports (default: the paths joined by commas).
    lower, upper : bounds in the parameter's own units (default: (0, inf) in log mode, unbounded
        in linear mode).
    log : fit log(p) (p stays positive) or p itself; None takes :func:`identify`'s ``log``.
    initial : starting value (default: the value in the file, at the first path of the first robot
        it applies to, divided by its factor).
    scale : typical magnitude of a linear parameter (the optimizer's unit step); default |initial|,
        or for an initial 0 sqrt(|M_ii M_jj|) of an off-diagonal matrix entry M_ij, else 1.
    robots : in a fit of several robots (:func:`identify` ``targets=``), the names of the robots
        whose files hold the (plain) paths; None: every robot. Not with a ``paths`` dict or
        ``"NAME:path"`` strings, which name their robots themselves.
    """

    paths: tuple
    name: str | None = None
    lower: float | None = None
    upper: float | None = None
    log: bool | None = None
    initial: float | None = None
    scale: float | None = None
    robots: tuple | None = None

    @property
    def label(self) -> str:
        if self.name:
            return self.name
        if isinstance(self.paths, dict):
            return ",".join(f"{robot}:{_entry_text(e)}" for robot, entries in self.paths.items()
                            for e in entries)
        return ",".join(_entry_text(e) for e in self.paths)


def _entry_text(entry) -> str:
    """A path entry as text: the path, or ``factor*path``."""
    if isinstance(entry, str):
        return entry
    path, factor = _entry(entry)
    return path if factor == 1.0 else f"{factor:g}*{path}"


def _entry(entry) -> tuple:
    """(path, factor) of a path entry: a path string, a (path, factor) pair or {path, factor}."""
    if isinstance(entry, str):
        return entry, 1.0
    if isinstance(entry, dict) and set(entry) <= {"path", "factor"} and "path" in entry:
        path, factor = entry["path"], entry.get("factor", 1.0)
    elif isinstance(entry, (list, tuple)) and len(entry) == 2 and isinstance(entry[0], str):
        path, factor = entry
    else:
        raise ModelError(f"a parameter path is a string, a (path, factor) pair or "
                         f"{{path, factor}}, got {entry!r}")
    f = _scalar(factor)
    if f is None or f == 0 or not math.isfinite(f):
        raise ModelError(f"the factor of {path!r} must be a finite non-zero number, got {factor!r}",
                         key=path)
    return path, f


def _entries(paths) -> tuple:
    """Path entries as given (a string, or a list of strings / pairs) as a tuple."""
    if isinstance(paths, str) or (isinstance(paths, (list, tuple)) and len(paths) == 2
                                  and isinstance(paths[0], str)
                                  and not isinstance(paths[1], str)):
        return (paths if isinstance(paths, str) else tuple(paths),)
    if isinstance(paths, dict) and "path" in paths:
        return (paths,)
    try:
        return tuple(tuple(e) if isinstance(e, list) else e for e in paths)
    except TypeError:
        raise ModelError(f"a parameter's paths are a path string or a list of paths, got "
                         f"{paths!r}") from None


def _normal_paths(paths):
    """A Parameter's ``paths`` normalised: a tuple of entries, or a dict robot -> tuple."""
    if isinstance(paths, dict) and "path" not in paths:
        if not paths:
            raise ModelError("a parameter's paths dict {robot: paths} is empty")
        return {str(robot): _entries(p) for robot, p in paths.items()}
    return _entries(paths)


def _as_parameter(spec) -> Parameter:
    if isinstance(spec, Parameter):
        robots = None if spec.robots is None else (
            (spec.robots,) if isinstance(spec.robots, str) else tuple(spec.robots))
        return Parameter(_normal_paths(spec.paths), spec.name, spec.lower, spec.upper, spec.log,
                         spec.initial, spec.scale, robots)
    if isinstance(spec, str):
        parts = tuple(p.strip() for p in spec.split(",")) if "," in spec else (spec,)
        return Parameter(parts, name=spec if "," in spec else None)
    if isinstance(spec, dict):
        unknown = set(spec) - {"path", "paths", "name", "lower", "upper", "log", "initial", "bounds",
                               "scale", "robots"}
        if unknown:
            raise ModelError(f"unknown parameter keys {sorted(unknown)}; allowed: path or paths, "
                             "name, lower, upper (or bounds: [lo, hi]), log, initial, scale, robots")
        paths = spec.get("paths", spec.get("path"))
        if paths is None:
            raise ModelError(f"parameter {spec!r} needs a path")
        lo, hi = spec.get("bounds", (spec.get("lower"), spec.get("upper")))
        robots = spec.get("robots")
        return Parameter(_normal_paths(paths), spec.get("name"), lo, hi, spec.get("log"),
                         spec.get("initial"), spec.get("scale"),
                         None if robots is None else
                         ((robots,) if isinstance(robots, str) else tuple(robots)))
    if isinstance(spec, (list, tuple)) and spec and all(isinstance(p, str) for p in spec):
        return Parameter(tuple(spec))
    raise ModelError(f"a parameter is a path string, a list of paths (tied), a dict or a "
                     f"Parameter, got {spec!r}")


def _sym_mask(mask):
    mask = np.asarray(mask, dtype=bool)
    return mask | mask.T


@dataclass(frozen=True, eq=False)
class ComplianceMeasurement:
    """A measured Cartesian compliance (all of it or some blocks/entries) at one platform pose.

    position : (3,) tool point, world frame (length unit of the robot file).
    rotation : (3,) platform orientation, rotation vector (rad).
    compliance : (6, 6) measured C (NaN where not measured), world frame at the tool point; blocks
        length/force (translational), rad/(force length) (rotational), 1/force (coupling).
    mask : (6, 6) bool, symmetric: the entries used; only the upper triangle enters the residuals
        (a compliance is symmetric, its two off-diagonal halves are one measurement).
    scale : (6, 6) the divisor of each entry's residual: by default the measured block's magnitude
        (largest |entry| used of the translational and rotational blocks, the geometric mean of
        those two for the coupling block) or the given ``sigma``.
    weight : float, multiplies the residuals of this measurement.
    name : str.
    """

    position: np.ndarray
    rotation: np.ndarray
    compliance: np.ndarray
    mask: np.ndarray
    scale: np.ndarray
    weight: float = 1.0
    name: str = ""
    kind: str = field(default="compliance", init=False)

    @property
    def entries(self):
        """(rows, cols) index arrays of the upper-triangle entries used."""
        iu = np.triu_indices(6)
        keep = self.mask[iu]
        return iu[0][keep], iu[1][keep]


@dataclass(frozen=True, eq=False)
class LoadMeasurement:
    """A measured platform displacement under a known wrench at one pose.

    position, rotation : the unloaded pose (as for :class:`ComplianceMeasurement`).
    wrench : (6,) applied wrench (force at the tool point, moment), world frame.
    displacement : (6,) measured displacement (dp, phi), length units and rad.
    loaded : False: the model displacement is C w (unloaded compliance, small loads);
        True: the loaded equilibrium ``robot.loaded(posture, wrench=w, steps=steps).displacement``.
    steps : load steps of the loaded solve.
    mask : (6,) bool, the measured components.
    sigma : (6,) or None, absolute residual scale per component (length units, rad). None: the
        residual of component i is divided by |(dp, L phi)| / D_i, the norm of the measured
        displacement with rotations weighed by the robot length scale L, D = (1, 1, 1, L, L, L)
        (so one scale for the whole vector, unit-consistent, and tiny rotations are not blown up).
    weight, name : as for :class:`ComplianceMeasurement`.
    """

    position: np.ndarray
    rotation: np.ndarray
    wrench: np.ndarray
    displacement: np.ndarray
    loaded: bool
    steps: int
    mask: np.ndarray
    sigma: np.ndarray | None
    weight: float = 1.0
    name: str = ""
    kind: str = field(default="load", init=False)


def _pose(at, rotation, what, file=None, key=None):
    p = _array(at, (3,), f"{what}: at (position)", file=file, key=key)
    r = np.zeros(3) if rotation is None else _array(rotation, (3,), f"{what}: rotation", file=file,
                                                    key=key)
    return p, r


def compliance_measurement(at, compliance=None, *, rotation=None, translational=None,
                           rotational=None, coupling=None, blocks=None, mask=None, sigma=None,
                           weight: float = 1.0, name: str | None = None, _file=None, _key=None):
    """A :class:`ComplianceMeasurement` from a full 6x6 compliance or some of its 3x3 blocks.

    Parameters
    ----------
    at : (3,) tool point; rotation : (3,) rotation vector, default 0.
    compliance : (6, 6), optional; with ``blocks`` (a subset of "translational", "rotational",
        "coupling") only those blocks are used (default all three).
    translational, rotational, coupling : (3, 3), optional, instead of ``compliance``: the paper's
        k_tran = C[0:3, 0:3], k_rot = C[3:6, 3:6], and C[0:3, 3:6].
    mask : (6, 6) bool, optional, further restricts the entries used.
    sigma : optional absolute residual scale: a number, a (6, 6) array, or a dict per block; it
        replaces the default relative scaling (use it when a block is measured as all zeros).
    weight : multiplies the residuals.
    """
    what = f"measurement {name!r}" if name else "compliance measurement"
    p, r = _pose(at, rotation, what, _file, _key)
    C = np.full((6, 6), np.nan)
    used = np.zeros((6, 6), dtype=bool)
    if compliance is not None:
        if any(b is not None for b in (translational, rotational, coupling)):
            raise MeasurementError(f"{what}: give either a 6x6 compliance or its blocks, not both",
                                   file=_file, key=_key)
        C = _array(compliance, (6, 6), f"{what}: compliance", file=_file, key=_key, allow_nan=True)
        chosen = list(BLOCKS) if blocks is None else list(blocks)
        for b in chosen:
            if b not in BLOCKS:
                raise MeasurementError(f"{what}: unknown block {b!r}; blocks are "
                                       f"{', '.join(BLOCKS)}", file=_file, key=_key)
            rs, cs = BLOCKS[b]
            used[rs, cs] = True
            used[cs, rs] = True
    else:
        if blocks is not None:
            raise MeasurementError(f"{what}: blocks selects blocks of a 6x6 compliance; give the "
                                   "compliance", file=_file, key=_key)
        for b, M in (("translational", translational), ("rotational", rotational),
                     ("coupling", coupling)):
            if M is None:
                continue
            rs, cs = BLOCKS[b]
            A = _array(M, (3, 3), f"{what}: {b}", file=_file, key=_key, allow_nan=True)
            C[rs, cs] = A
            C[cs, rs] = A.T if b == "coupling" else C[cs, rs]
            used[rs, cs] = True
            used[cs, rs] = True
        if not used.any():
            raise MeasurementError(f"{what}: needs a compliance (6x6) or at least one block "
                                   "(translational, rotational, coupling)", file=_file, key=_key)
    if mask is not None:
        m = np.asarray(mask)
        if m.shape != (6, 6):
            raise MeasurementError(f"{what}: mask must be 6x6, got shape {m.shape}", file=_file,
                                   key=_key)
        used &= _sym_mask(m.astype(bool))
    C = np.where(np.isnan(C), C.T, C)  # an entry given on one side of the diagonal only
    used &= np.isfinite(C) & np.isfinite(C.T)
    used = used & used.T
    if not used.any():
        raise MeasurementError(f"{what}: no measured entries are left to use", file=_file, key=_key)
    Csym = np.where(used, 0.5 * (np.nan_to_num(C) + np.nan_to_num(C.T)), np.nan)
    scale = _compliance_scale(Csym, used, sigma, what, _file, _key)
    w = _scalar(weight)
    if w is None or not w > 0 or not math.isfinite(w):
        raise MeasurementError(f"{what}: weight must be a positive number, got {weight!r}",
                               file=_file, key=_key)
    return ComplianceMeasurement(p, r, Csym, used, scale, w, name or "")


def _compliance_scale(C, used, sigma, what, file, key):
    scale = np.full((6, 6), np.nan)
    if sigma is not None:
        if isinstance(sigma, dict):
            for b, v in sigma.items():
                if b not in BLOCKS:
                    raise MeasurementError(f"{what}: sigma: unknown block {b!r}", file=file, key=key)
                s = _scalar(v)
                if s is None or not s > 0:
                    raise MeasurementError(f"{what}: sigma.{b} must be a positive number",
                                           file=file, key=key)
                rs, cs = BLOCKS[b]
                scale[rs, cs] = s
                scale[cs, rs] = s
        elif _scalar(sigma) is not None:
            scale[:] = _scalar(sigma)
        else:
            scale = _array(sigma, (6, 6), f"{what}: sigma", file=file, key=key, allow_nan=True)
            scale = np.where(np.isnan(scale), scale.T, scale)
        bad = used & ~(scale > 0)
        if bad.any():
            i, j = np.argwhere(bad)[0]
            raise MeasurementError(f"{what}: sigma must be positive for every entry used "
                                   f"(entry [{i}][{j}])", file=file, key=key)
        return scale
    mags = {}
    for b in ("translational", "rotational"):
        rs, cs = BLOCKS[b]
        u = used[rs, cs]
        if u.any():
            mags[b] = float(np.max(np.abs(C[rs, cs][u])))
            if mags[b] == 0:
                raise MeasurementError(f"{what}: the measured {b} block is all zeros, so it "
                                       "cannot scale relative residuals; give sigma", file=file,
                                       key=key)
            scale[rs, cs] = mags[b]
    rs, cs = BLOCKS["coupling"]
    u = used[rs, cs]
    if u.any():
        if len(mags) == 2:
            s = math.sqrt(mags["translational"] * mags["rotational"])
        else:
            s = float(np.max(np.abs(C[rs, cs][u])))
            if s == 0:
                raise MeasurementError(f"{what}: the coupling block alone is measured and all zeros; "
                                       "measure the translational and rotational blocks too, or give "
                                       "sigma", file=file, key=key)
        scale[rs, cs] = s
        scale[cs, rs] = s
    return scale


def load_measurement(at, wrench, displacement, *, rotation=None, loaded: bool = False,
                     steps: int = 1, components=None, sigma=None, weight: float = 1.0,
                     name: str | None = None, _file=None, _key=None) -> LoadMeasurement:
    """A :class:`LoadMeasurement`: displacement (6,) measured under wrench (6,) at pose ``at``.

    components : measured components, e.g. ``["tx", "ty", "tz"]`` or a (6,) bool mask (default all).
    sigma : optional absolute residual scale, a number or (6,) (length units and rad), replacing
        the default relative scaling.
    loaded : use the loaded equilibrium (nonlinear in the load) instead of C w.
    """
    what = f"measurement {name!r}" if name else "load measurement"
    p, r = _pose(at, rotation, what, _file, _key)
    W = _array(wrench, (6,), f"{what}: wrench", file=_file, key=_key)
    d = _array(displacement, (6,), f"{what}: displacement", file=_file, key=_key, allow_nan=True)
    if components is None:
        mask = np.ones(6, dtype=bool)
    elif all(isinstance(c, str) for c in components):
        bad = [c for c in components if c not in COMPONENTS]
        if bad:
            raise MeasurementError(f"{what}: unknown components {bad}; use {', '.join(COMPONENTS)}",
                                   file=_file, key=_key)
        mask = np.array([c in components for c in COMPONENTS])
    else:
        mask = np.asarray(components, dtype=bool)
        if mask.shape != (6,):
            raise MeasurementError(f"{what}: components must be names or a 6-element mask",
                                   file=_file, key=_key)
    mask &= np.isfinite(d)
    if not mask.any():
        raise MeasurementError(f"{what}: no measured displacement components", file=_file, key=_key)
    if not np.any(W):
        raise MeasurementError(f"{what}: the wrench is zero", file=_file, key=_key)
    if sigma is not None:
        s = _scalar(sigma)
        sig = np.full(6, s) if s is not None else _array(sigma, (6,), f"{what}: sigma", file=_file,
                                                          key=_key)
        if not np.all(sig[mask] > 0):
            raise MeasurementError(f"{what}: sigma must be positive", file=_file, key=_key)
    else:
        sig = None
    w = _scalar(weight)
    if w is None or not w > 0:
        raise MeasurementError(f"{what}: weight must be a positive number", file=_file, key=_key)
    steps = int(steps)
    if steps < 1:
        raise MeasurementError(f"{what}: steps must be a positive integer", file=_file, key=_key)
    return LoadMeasurement(p, r, W, np.where(mask, d, np.nan), bool(loaded), steps, mask, sig, w,
                           name or "")


_COMPLIANCE_KEYS = {"name", "at", "rotation", "compliance", "blocks", "mask", "sigma", "weight"}
_LOAD_KEYS = {"name", "at", "rotation", "wrench", "displacement", "loaded", "steps", "components",
              "sigma", "weight"}
MEASUREMENTS_FORMAT = "pkmstiff-measurements/1"
XTOL, FTOL, GTOL = 1e-10, 1e-10, 1e-10
X_SCALE = 1.0


def measurements_from_list(items, *, file=None) -> list:
    """Measurements from parsed YAML: a list of mappings (see docs/identification.md), or a mapping
    ``{format: pkmstiff-measurements/1, measurements: [...]}``."""
    if isinstance(items, dict):
        extra = set(items) - {"format", "measurements", "description", "units"}
        if extra:
            raise MeasurementError(f"unknown top-level keys {sorted(extra)}; a measurements file has "
                                   "format, description, units and measurements", file=file)
        fmt = items.get("format", MEASUREMENTS_FORMAT)
        if fmt != MEASUREMENTS_FORMAT:
            raise MeasurementError(f"expected format: {MEASUREMENTS_FORMAT}, got {fmt!r}", file=file,
                                   key="format")
        items = items.get("measurements")
    if not isinstance(items, list) or not items:
        raise MeasurementError("expected a non-empty list of measurements", file=file,
                               key="measurements")
    out = []
    for i, m in enumerate(items):
        key = f"measurements[{i}]"
        if isinstance(m, (ComplianceMeasurement, LoadMeasurement)):
            out.append(m)
            continue
        if not isinstance(m, dict):
            raise MeasurementError(f"a measurement is a mapping, got {m!r}", file=file, key=key)
        name = m.get("name", f"#{i}")
        if "at" not in m:
            raise MeasurementError("a measurement needs the pose 'at: [x, y, z]'", file=file, key=key)
        if "compliance" in m:
            allowed, kind = _COMPLIANCE_KEYS, "compliance"
        elif "wrench" in m or "displacement" in m:
            allowed, kind = _LOAD_KEYS, "load"
        else:
            raise MeasurementError("a measurement needs 'compliance' (6x6 or blocks) or 'wrench' "
                                   "and 'displacement'", file=file, key=key)
        unknown = [k for k in m if k not in allowed]
        if unknown:
            close = difflib.get_close_matches(str(unknown[0]), sorted(allowed), n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise MeasurementError(f"unknown key {unknown[0]!r}{hint} in a {kind} measurement; "
                                   f"allowed: {', '.join(sorted(allowed))}", file=file,
                                   key=f"{key}.{unknown[0]}")
        if kind == "compliance":
            c = m["compliance"]
            if isinstance(c, dict):
                extra = set(c) - set(BLOCKS)
                if extra:
                    raise MeasurementError(f"unknown compliance blocks {sorted(extra)}; blocks are "
                                           f"{', '.join(BLOCKS)}", file=file, key=f"{key}.compliance")
                out.append(compliance_measurement(
                    m["at"], rotation=m.get("rotation"), translational=c.get("translational"),
                    rotational=c.get("rotational"), coupling=c.get("coupling"),
                    blocks=m.get("blocks"), mask=m.get("mask"), sigma=m.get("sigma"),
                    weight=m.get("weight", 1.0), name=name, _file=file, _key=key))
            else:
                out.append(compliance_measurement(
                    m["at"], c, rotation=m.get("rotation"), blocks=m.get("blocks"),
                    mask=m.get("mask"), sigma=m.get("sigma"), weight=m.get("weight", 1.0),
                    name=name, _file=file, _key=key))
        else:
            for k in ("wrench", "displacement"):
                if k not in m:
                    raise MeasurementError(f"a load measurement needs {k!r}", file=file, key=key)
            loaded = m.get("loaded", False)
            if not isinstance(loaded, bool):
                raise MeasurementError("loaded must be true or false", file=file,
                                       key=f"{key}.loaded")
            out.append(load_measurement(
                m["at"], m["wrench"], m["displacement"], rotation=m.get("rotation"), loaded=loaded,
                steps=m.get("steps", 1), components=m.get("components"), sigma=m.get("sigma"),
                weight=m.get("weight", 1.0), name=name, _file=file, _key=key))
    return out


def load_measurements(path) -> list:
    """Read a measurements file (YAML, format ``pkmstiff-measurements/1``; docs/identification.md)."""
    from .robotfile import read_yaml  # bounded size, nesting and alias expansion; safe loader

    path = Path(path)
    data = read_yaml(path, "measurements file", MeasurementError)
    return measurements_from_list(data, file=str(path))


# =================================================================================================
# identification
# =================================================================================================
@dataclass(frozen=True)
class ParameterEstimate:
    """One fitted parameter.

    name, paths : as given; initial, value : start and fitted value (parameter units).
    std_error : standard error (delta method p * se(log p) in log mode); inf if not identifiable.
    interval : (lo, hi) confidence interval; in log mode exp(log p +- t se(log p)), so positive and
        asymmetric.
    relative_std_error : std_error / |value|.
    identifiable : False if the data do not determine it (see IdentificationResult).
    at_bound : the fitted value sits on a bound (the interval is then not meaningful).
    log : fitted in log space.
    robots : names of the robots it applies to (in a fit of several robots ``paths`` are then
        ``"robot:path"``); factors : per path, the number there is ``factor * value``.
    """

    name: str
    paths: tuple
    initial: float
    value: float
    std_error: float
    interval: tuple
    relative_std_error: float
    identifiable: bool
    at_bound: bool
    log: bool
    robots: tuple = ()
    factors: tuple = ()


@dataclass(frozen=True, eq=False)
class MeasurementResidual:
    """The fit at one measurement.

    index, name, kind ("compliance" or "load"), position, rotation.
    model, measured : (6, 6) compliances or (6,) displacements (NaN where not measured).
    entries : (k,) weighted relative residuals (model - measured) / scale * weight, in the order
        of the measurement's entries (upper triangle, row-major) or components.
    rms, max : rms and largest |.| of the unweighted relative residuals.
    blocks : dict block name -> rms relative residual (compliance), or {"translation", "rotation"}.
    target : the name of the robot it belongs to (index counts that robot's measurements).
    """

    index: int
    name: str
    kind: str
    position: np.ndarray
    rotation: np.ndarray
    model: np.ndarray
    measured: np.ndarray
    entries: np.ndarray
    rms: float
    max: float
    blocks: dict
    target: str = ""


@dataclass(frozen=True, eq=False)
class TargetFit:
    """One robot of a fit (see :func:`identify`, ``targets=``).

    name, source : the robot's name in the fit and its file (None for a dict).
    robot, data : the fitted Robot and robot dict (aliases preserved).
    parameters : the ParameterEstimate of each parameter that applies to this robot.
    residuals : tuple of MeasurementResidual, one per measurement of this robot.
    rows : slice of IdentificationResult.residual_vector (and of its Jacobian's rows) holding this
        robot's residuals; rms, initial_rms : their rms at the optimum and at the start.
    confidence : level of the intervals.
    """

    name: str
    source: str | None
    robot: object
    data: dict
    parameters: tuple
    residuals: tuple
    rows: slice
    rms: float
    initial_rms: float
    confidence: float

    def write(self, path) -> Path:
        """Write this robot's fitted file (YAML, format pkmstiff/1), as
        :meth:`IdentificationResult.write` does for a fit of one robot."""
        return _write_fitted(path, self.data, self.source, self.parameters, self.confidence)


@dataclass(frozen=True, eq=False)
class IdentificationResult:
    """Result of :func:`identify`.

    Attributes
    ----------
    parameters : tuple of ParameterEstimate.
    values : dict name -> fitted value.
    covariance : (n, n) in parameter units, s^2 (J^T J)^-1 mapped by the delta method (rows and
        columns of non-identifiable parameters are inf/nan).
    correlation : (n, n).
    singular_values : (n,) of the column-normalised Jacobian of the residuals in the fitted
        (log) coordinates; condition_number = largest / smallest.
    null_directions : list of (n,) unit vectors (in those coordinates) along which the residuals do
        not change (to the tolerance): the parameter combinations the data cannot determine.
    jacobian : (m, n) d residual / d coordinate at the optimum (central differences).
    residual_vector : (m,) the weighted relative residuals at the optimum.
    residuals : tuple of MeasurementResidual, one per measurement.
    rms, initial_rms : rms of residual_vector at the optimum and at the start.
    s : residual standard deviation sqrt(|r|^2 / dof) (estimates the relative noise).
    dof : m - n; confidence; t_value : Student t quantile used.
    nfev, status, message : from scipy's least_squares.
    robot : the fitted Robot; data : the fitted robot dict (aliases preserved); source : its file;
        for a fit of several robots all three are None: see ``targets``.
    warnings : list of str.
    targets : tuple of TargetFit, one per robot (one for a fit of one robot); :meth:`target`
        finds one by name.
    evaluations : model evaluations in all (the optimizer's, its finite-difference Jacobians, the
        start, the optimum and the final Jacobian); ``nfev`` counts the optimizer's own only.
    """

    parameters: tuple
    values: dict
    covariance: np.ndarray
    correlation: np.ndarray
    singular_values: np.ndarray
    condition_number: float
    null_directions: list
    jacobian: np.ndarray
    residual_vector: np.ndarray
    residuals: tuple
    rms: float
    initial_rms: float
    s: float
    dof: int
    confidence: float
    t_value: float
    nfev: int
    status: int
    message: str
    robot: object
    data: dict
    source: str | None
    warnings: list
    targets: tuple = ()
    evaluations: int = 0

    @property
    def identifiable(self) -> np.ndarray:
        return np.array([p.identifiable for p in self.parameters])

    def target(self, name: str) -> TargetFit:
        """The :class:`TargetFit` of the robot called ``name``."""
        for t in self.targets:
            if t.name == name:
                return t
        raise ModelError(f"no robot {name!r} in this fit (robots: "
                         f"{', '.join(t.name for t in self.targets)})", key=name)

    def write(self, path) -> Path:
        """Write the fitted robot file (YAML, format pkmstiff/1). Comments and anchor names of the
        original are not kept; shared (aliased) objects are written once with an anchor, so ties
        survive. Relative ``file:`` spring paths are relative to the new file's folder. A fit of
        several robots writes each with ``result.target(name).write(path)``."""
        if len(self.targets) > 1:
            raise ModelError(f"this fit spans {len(self.targets)} robots "
                             f"({', '.join(t.name for t in self.targets)}): write each with "
                             "result.target(name).write(path)", file=str(path))
        return _write_fitted(path, self.data, self.source, self.parameters, self.confidence)

    def to_dict(self) -> dict:
        """JSON-ready summary (no robot objects; inf and nan as null). A fit of several robots adds
        ``robots`` and ``factors`` to each parameter, ``target`` to each residual and a
        ``targets`` list (name, source, parameters, rms, initial_rms, measurements)."""
        several = len(self.targets) > 1

        def extra(p):
            out = {"robots": list(p.robots)} if several else {}
            if several or any(f != 1.0 for f in p.factors):
                out["factors"] = list(p.factors)
            return out

        doc = _jsonable({
            "parameters": [
                {"name": p.name, "paths": list(p.paths), "initial": p.initial, "value": p.value,
                 "std_error": p.std_error, "interval": list(p.interval),
                 "relative_std_error": p.relative_std_error, "identifiable": p.identifiable,
                 "at_bound": p.at_bound, "log": p.log, **extra(p)}
                for p in self.parameters],
            "confidence": self.confidence,
            "covariance": self.covariance,
            "correlation": self.correlation,
            "singular_values": self.singular_values,
            "condition_number": self.condition_number,
            "null_directions": [
                {p.name: float(v) for p, v in zip(self.parameters, d)} for d in self.null_directions],
            "rms": self.rms, "initial_rms": self.initial_rms, "s": self.s, "dof": self.dof,
            "residuals": [
                {"index": m.index, "name": m.name, "kind": m.kind, "position": m.position,
                 "rotation": m.rotation, "rms": m.rms, "max": m.max, "blocks": m.blocks,
                 "model": m.model, "measured": m.measured,
                 **({"target": m.target} if several else {})}
                for m in self.residuals],
            "nfev": self.nfev, "status": self.status, "message": self.message,
            "warnings": list(self.warnings),
        })
        if several:
            doc["targets"] = _jsonable([
                {"name": t.name, "source": t.source, "parameters": [p.name for p in t.parameters],
                 "rms": t.rms, "initial_rms": t.initial_rms, "measurements": len(t.residuals)}
                for t in self.targets])
        return doc

    def summary(self) -> str:
        """A text report (what ``pkmstiff identify`` prints)."""
        n, m = len(self.parameters), len(self.residual_vector)
        pct = f"{100 * self.confidence:g}%"
        several = len(self.targets) > 1
        what = (f"{len(self.targets)} robots ({', '.join(t.name for t in self.targets)})"
                if several else getattr(self.robot, 'name', 'robot'))
        out = [f"{what}: {n} parameter{'s' * (n != 1)} from "
               f"{len(self.residuals)} measurement{'s' * (len(self.residuals) != 1)} "
               f"({m} residuals, {self.dof} degrees of freedom)",
               f"{self.nfev} model evaluations: rms relative residual {self.rms:.4g} "
               f"(initial {self.initial_rms:.4g}); residual std s = {self.s:.3g}", ""]
        width = max([9] + [len(p.name) for p in self.parameters])
        out.append(f"{'parameter':{width}s}  {'initial':>12s}  {'fitted':>12s}  {'std error':>10s}  "
                   f"{'rel':>7s}  {pct + ' interval':>27s}")
        for p in self.parameters:
            lo, hi = p.interval
            flag = "" if p.identifiable else "  NOT IDENTIFIABLE"
            flag += "  (at bound)" if p.at_bound else ""
            out.append(f"{p.name:{width}s}  {p.initial:12.6g}  {p.value:12.6g}  {p.std_error:10.3g}  "
                       f"{p.relative_std_error:7.2%}  [{lo:11.5g}, {hi:11.5g}]{flag}")
        if several:
            every = [t.name for t in self.targets]
            for p in self.parameters:
                if list(p.robots) != every:
                    out.append(f"  {p.name} applies to {', '.join(p.robots)} only")
        out.append("")
        out.append("identifiability: singular values of the column-scaled Jacobian "
                   + ", ".join(f"{v:.3g}" for v in self.singular_values)
                   + f"; condition number {self.condition_number:.3g}")
        if self.null_directions:
            for d in self.null_directions:
                terms = " ".join(f"{v:+.3g}*{'log ' if p.log else ''}{p.name}"
                                 for p, v in zip(self.parameters, d) if abs(v) > 0.05)
                out.append(f"  the data do not determine the combination {terms}")
        else:
            out.append("  all parameters identifiable")
        if n > 1:
            out.append("correlation:")
            for p, row in zip(self.parameters, self.correlation):
                out.append(f"  {p.name:{width}s} " + " ".join(
                    "    nan" if not np.isfinite(v) else f"{v:+7.3f}" for v in row))
        out.append("")
        out.append("residuals per measurement (relative, unweighted):")
        for t in self.targets if several else [None]:
            if t is not None:
                out.append(f"  {t.name}: rms {t.rms:.4g} (initial {t.initial_rms:.4g})")
            for r in self.residuals if t is None else t.residuals:
                pos = ", ".join(f"{v:g}" for v in r.position)
                blocks = "  ".join(f"{k} {v:.3g}" for k, v in r.blocks.items())
                out.append(f"  {r.index:3d} {r.name:12s} at ({pos})  rms {r.rms:.3g}  "
                           f"max {r.max:.3g}   {blocks}")
        for w in self.warnings:
            out.append(f"warning: {w}")
        return "\n".join(out)


def _write_fitted(path, data, source, parameters, confidence) -> Path:
    """Write a fitted robot dict to YAML with a comment listing the fitted values."""
    path = Path(path)
    header = ["# fitted by pkmstiff identify" + (f" from {source}" if source else "")]
    for p in parameters:
        lo, hi = p.interval
        header.append(f"#   {p.name} = {p.value:.8g}  (std error {p.std_error:.3g}, "
                      f"{100 * confidence:g}% interval [{lo:.6g}, {hi:.6g}])")
    text = "\n".join(header) + "\n" + yaml.safe_dump(data, sort_keys=False,
                                                     default_flow_style=None, width=100)
    try:
        path.write_text(text, encoding="utf-8")
    except OSError as exc:
        raise ModelError(f"cannot write the fitted robot file: {exc.strerror or exc}",
                         file=str(path)) from None
    return path


def _jsonable(obj):
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return float(obj) if math.isfinite(obj) else None
    return obj


def _read_robot_dict(path):
    """The parsed YAML of a robot file (see :func:`pkmstiff.robotfile.read_robot_dict`)."""
    from .robotfile import read_robot_dict

    return read_robot_dict(path)


def _geometry_key(robot):
    return tuple((c.constants.tobytes(), c.op_axes.tobytes(), c.incidence.tobytes(),
                  c.initial.tobytes()) for c in robot.chains)


class _Problem:
    """One robot of a fit: parameter values -> robot -> predictions -> residual vector.

    ``entries[i]`` lists the (path, factor) places of parameter i in this robot's dict (empty where
    the parameter does not apply to it); the number at a place is factor * value. ``label`` names
    the robot in messages (None for a fit of one robot)."""

    def __init__(self, data, source, params, entries, values0, measurements, label=None):
        self.data = copy.deepcopy(data)  # a working copy; deepcopy keeps aliases shared
        self.source = source
        self.label = label
        self.params = params
        self.slots = []
        seen = {}
        for i, (par, here) in enumerate(zip(params, entries)):
            slots = []
            for path, factor in here:
                container, key = _locate(self.data, path, file=source)
                tokens = parse_path(path)
                places = [(container, key)]
                mirror = _mirror(tokens, self.data, source)
                if mirror is not None:
                    places.append(mirror)
                for c, k in places:
                    address = (id(c), k)
                    if address in seen and seen[address][0] != i:
                        other = seen[address][1]
                        raise ModelError(
                            f"parameters {params[seen[address][0]].label!r} ({other}) and "
                            f"{par.label!r} ({path}) address the same value (a YAML alias shares "
                            "it, or a symmetric matrix entry mirrors it): list it once",
                            file=source, key=path)
                    seen[address] = (i, path)
                slots.extend((c, k, factor) for c, k in places)
            self.slots.append(slots)
        self.measurements = measurements
        self.positions = np.array([m.position for m in measurements])
        self.rotations = np.array([m.rotation for m in measurements])
        self.need_C = [i for i, m in enumerate(measurements)
                       if m.kind == "compliance" or not m.loaded]
        self.loaded_groups = {}
        for i, m in enumerate(measurements):
            if m.kind == "load" and m.loaded:
                self.loaded_groups.setdefault(m.steps, []).append(i)
        self._posture_cache = None
        self.L = None
        self.set(values0)

    def set(self, values):
        for slots, v in zip(self.slots, values):
            for c, k, factor in slots:
                c[k] = factor * float(v)

    def robot(self, values):
        from .robotfile import robot_from_dict

        self.set(values)
        return robot_from_dict(self.data, source=self.source)

    def predict(self, values):
        """(robot, per-measurement model output: (6, 6) compliance or (6,) displacement)."""
        from .posture import Posture

        robot = self.robot(values)
        if self.L is None:
            self.L = robot.length_scale
        key = _geometry_key(robot)
        cache = self._posture_cache
        if cache is not None and cache[0] == key:
            old = cache[1]
            posture = Posture(robot, old.position, old.rotation, old.variables, old.residual,
                              old.iterations, old.reachable, old.batch_shape)
        else:
            posture = robot.posture(self.positions, self.rotations, rotation_form="rotvec",
                                    tol=1e-12 * robot.length_scale)
            self._posture_cache = (key, posture)
        out = [None] * len(self.measurements)
        if self.need_C:
            result = robot.stiffness(posture)
            for i in self.need_C:
                if result.singular[i]:
                    from .errors import SingularStiffnessError

                    m = self.measurements[i]
                    robot_name = f"robot {self.label!r}, " if self.label else ""
                    raise SingularStiffnessError(
                        f"{robot_name}measurement {m.name!r} at {m.position.tolist()}: the robot's "
                        f"stiffness is singular there (rank {int(result.rank[i])})", indices=[i])
            C = result.compliance_masked().data
            for i in self.need_C:
                m = self.measurements[i]
                out[i] = C[i] if m.kind == "compliance" else C[i] @ m.wrench
        for steps, idx in self.loaded_groups.items():
            idx = np.array(idx)
            sub = Posture(robot, posture.position[idx], posture.rotation[idx],
                          tuple(v[idx] for v in posture.variables), posture.residual[idx],
                          posture.iterations, posture.reachable[idx], (len(idx),))
            W = np.array([self.measurements[i].wrench for i in idx])
            loaded = robot.loaded(sub, wrench=W, steps=steps)
            for i, d in zip(idx, loaded.displacement.reshape(-1, 6)):
                out[i] = d
        return robot, out

    def _load_scale(self, m):
        if m.sigma is not None:
            return m.sigma
        D = np.array([1.0, 1.0, 1.0, self.L, self.L, self.L])
        norm = float(np.linalg.norm((D * np.nan_to_num(m.displacement))[m.mask]))
        if norm == 0:
            robot_name = f"robot {self.label!r}, " if self.label else ""
            raise MeasurementError(f"{robot_name}measurement {m.name!r}: the measured displacement "
                                   "is zero, so it cannot scale relative residuals; give sigma")
        return norm / D

    def pieces(self, outputs):
        """Per measurement: (weighted relative residual entries, unweighted, block labels)."""
        res = []
        for m, model in zip(self.measurements, outputs):
            if m.kind == "compliance":
                i, j = m.entries
                rel = (model[i, j] - m.compliance[i, j]) / m.scale[i, j]
                labels = np.where((i < 3) & (j < 3), "translational",
                                  np.where((i >= 3) & (j >= 3), "rotational", "coupling"))
            else:
                scale = self._load_scale(m)
                rel = ((model - m.displacement) / scale)[m.mask]
                labels = np.array(["translation"] * 3 + ["rotation"] * 3)[m.mask]
            res.append((m.weight * rel, rel, labels))
        return res

    def residuals(self, values):
        _, outputs = self.predict(values)
        return np.concatenate([p[0] for p in self.pieces(outputs)])


def _bounds(par, p0, default_log):
    log = default_log if par.log is None else bool(par.log)
    lo = -math.inf if par.lower is None else float(par.lower)
    hi = math.inf if par.upper is None else float(par.upper)
    if lo >= hi:
        raise ModelError(f"parameter {par.label!r}: lower bound {lo} is not below upper bound {hi}")
    return log, lo, hi


def _typical(par, v0, path, factor, data, source) -> float:
    """The unit step of a linear parameter (see Parameter.scale); ``path`` (with ``factor``) is
    its first place, in ``data``."""
    if par.scale is not None:
        if not float(par.scale) > 0:
            raise ModelError(f"parameter {par.label!r}: scale must be positive, got {par.scale!r}")
        return float(par.scale)
    if v0 != 0:
        return abs(v0)
    tokens = parse_path(path)
    if len(tokens) >= 3 and all(isinstance(t, int) for t in tokens[-2:]):
        owner, key = _locate(data, _format_tokens(tokens[:-2]), file=source)
        M = owner[key]
        i, j = tokens[-2:]
        try:
            g = math.sqrt(abs(_scalar(M[i][i]) * _scalar(M[j][j])))
        except (TypeError, IndexError):
            g = 0.0
        if g > 0:
            return g / abs(factor)
    return 1.0


@dataclass(frozen=True)
class Target:
    """One robot of a fit of several robots (:func:`identify` ``targets=``).

    robot : a robot file's path, its parsed dict or a Robot read from a file (as for identify).
    measurements : its measurements (objects, a measurements file's path or its parsed contents).
    name : how parameters refer to it (``Parameter.robots``, ``"NAME:path"``); default the file's
        stem, else the dict's ``name``, else ``robot i``.
    """

    robot: object
    measurements: object
    name: str | None = None


@dataclass
class _Robot:
    name: str
    data: dict
    source: str | None
    measurements: list


def _read_robot(robot):
    """(parsed dict, source file or None) of a robot file's path, its dict or a Robot from a file."""
    from .robot import Robot

    if isinstance(robot, Robot):
        if not robot.source:
            raise ModelError("identify needs the robot file (or its parsed dict) to change its "
                             "numbers; this Robot was not read from a file")
        robot = robot.source
    if isinstance(robot, (str, Path)):
        return _read_robot_dict(robot), str(robot)
    if isinstance(robot, dict):
        return robot, None
    raise ModelError(f"identify expects a robot file path, its parsed dict or a Robot read from "
                     f"a file, got {type(robot).__name__}")


def _read_measurements(measurements) -> list:
    if isinstance(measurements, (str, Path)):
        return load_measurements(measurements)
    if isinstance(measurements, dict):
        return measurements_from_list(measurements)
    if not isinstance(measurements, (list, tuple)):
        raise MeasurementError(f"expected a list of measurements, a measurements file or its parsed "
                               f"contents, got {type(measurements).__name__}")
    return measurements_from_list(list(measurements))


def _for_robot(exc, name):
    """The same error (ModelError or MeasurementError) with its message naming the robot."""
    if type(exc) not in (ModelError, MeasurementError):
        return exc
    return type(exc)(f"robot {name!r}: {exc.reason}", file=exc.file, chain=exc.chain,
                     element=exc.element, key=exc.key)


def _default_name(robot, i) -> str:
    """A robot's name in a fit when none is given: its file's stem, its dict's name or robot i."""
    source = getattr(robot, "source", None) if not isinstance(robot, (str, Path, dict)) else robot
    if isinstance(source, (str, Path)):
        return Path(source).stem
    if isinstance(robot, dict) and isinstance(robot.get("name"), str) and robot["name"]:
        return robot["name"]
    return f"robot {i}"


def _robots(targets) -> list:
    """The robots of ``identify(targets=...)``, read, named and checked."""
    if isinstance(targets, dict):
        items = [(name, v) for name, v in targets.items()]
    elif isinstance(targets, (list, tuple)):
        items = [(None, v) for v in targets]
    else:
        raise ModelError(f"targets is a list of (robot, measurements) pairs or a dict {{name: "
                         f"(robot, measurements)}}, got {type(targets).__name__}")
    if not items:
        raise ModelError("targets is empty: give at least one (robot, measurements) pair")
    given = []
    for i, (name, t) in enumerate(items):
        where = f"targets[{name!r}]" if name is not None else f"targets[{i}]"
        if isinstance(t, Target):
            robot, meas, name = t.robot, t.measurements, t.name if name is None else name
        elif isinstance(t, dict) and "robot" in t and "measurements" in t:
            extra = set(t) - {"robot", "measurements", "name"}
            if extra:
                raise ModelError(f"{where}: unknown keys {sorted(extra)}; a target has robot, "
                                 "measurements and name", key=where)
            robot, meas, name = t["robot"], t["measurements"], t.get("name", name)
        elif isinstance(t, (list, tuple)) and len(t) == 2:
            robot, meas = t
        else:
            got = (f"a {type(t).__name__} of {len(t)} items" if isinstance(t, (list, tuple))
                   else type(t).__name__)
            raise ModelError(f"{where}: a target is a (robot, measurements) pair, a Target or "
                             f"{{robot, measurements, name}}, got {got}", key=where)
        given.append((name, robot, meas))
    names, defaults = [], []
    for i, (name, robot, _) in enumerate(given):
        if name is not None:
            if not isinstance(name, str) or not name.strip():
                raise ModelError(f"targets[{i}]: a robot's name is a non-empty string, got "
                                 f"{name!r}")
            names.append(name)
            defaults.append(False)
            continue
        names.append(_default_name(robot, i))
        defaults.append(True)
    given_names = [n for n, d in zip(names, defaults) if not d]
    for name in given_names:
        if given_names.count(name) > 1:
            raise ModelError(f"two robots are both named {name!r}: give each its own name",
                             key=name)
    repeated = {name for name in names if names.count(name) > 1}
    names = [f"{name} #{i}" if d and name in repeated else name  # default names made unique
             for i, (name, d) in enumerate(zip(names, defaults))]
    out = []
    for name, (_, robot, meas) in zip(names, given):
        try:
            data, source = _read_robot(robot)
            ms = _read_measurements(meas)
        except (ModelError, MeasurementError) as exc:
            raise _for_robot(exc, name) from None
        out.append(_Robot(name, data, source, ms))
    return out


def _places(par, robots, prefixed) -> list:
    """Per robot, the (path, factor) places of a parameter (an empty list where it does not
    apply). ``prefixed``: paths ``"NAME:path"`` name their robot (a fit given ``targets``)."""
    names = [r.name for r in robots]
    out = [[] for _ in robots]

    def index(name):
        if name in names:
            return names.index(name)
        lower = {n.lower(): n for n in names}
        close = difflib.get_close_matches(str(name).lower(), list(lower), n=1)
        hint = f"; did you mean {lower[close[0]]!r}?" if close else ""
        raise ModelError(f"parameter {par.label!r}: {name!r} is not a robot of this fit "
                         f"(robots: {', '.join(names)}){hint}", key=str(name))

    if isinstance(par.paths, dict):
        if par.robots is not None:
            raise ModelError(f"parameter {par.label!r}: its paths {{robot: paths}} name the robots; "
                             "give no robots as well", key=par.label)
        for name, entries in par.paths.items():
            out[index(name)].extend(_entry(e) for e in entries)
        return out
    entries = [_entry(e) for e in par.paths]
    if prefixed:
        split = []
        for path, factor in entries:
            robot = next((n for n in sorted(names, key=len, reverse=True)
                          if path.startswith(n + ":")), None)
            if robot is None and ":" in re.split(r"[.\[]", path, maxsplit=1)[0]:
                index(path.split(":", 1)[0])
            split.append((robot, path[len(robot) + 1:].strip() if robot else path, factor))
        if any(r is not None for r, _, _ in split):
            if not all(r is not None for r, _, _ in split):
                raise ModelError(f"parameter {par.label!r}: either every path names its robot "
                                 "('NAME:path') or none does", key=par.label)
            if par.robots is not None:
                raise ModelError(f"parameter {par.label!r}: its 'NAME:path' paths name the robots; "
                                 "give no robots as well", key=par.label)
            for robot, path, factor in split:
                out[names.index(robot)].append((path, factor))
            return out
    if par.robots is None:
        which = range(len(robots))
    else:
        if not par.robots:
            raise ModelError(f"parameter {par.label!r} applies to no robot (robots is empty)",
                             key=par.label)
        which = [index(r) for r in par.robots]
    for k in which:
        out[k].extend(entries)
    return out


class _Reporter:
    """Progress of a fit for :func:`identify`'s ``progress``.

    With a callable: every stage line at once, and during the fit a line at most every
    ``interval`` seconds (the optimizer may evaluate the model thousands of times). With ``True``
    (status lines on stderr) the same on a terminal; when stderr is not a terminal (a log file,
    a pipe) only a long fit reports: nothing in its first ``quiet`` seconds, then a line every
    ``quiet`` seconds and the remaining stages, so that a fit of a second leaves no noise.
    """

    def __init__(self, progress, label: str = "identify", interval: float = 2.0,
                 quiet: float = 10.0):
        import sys
        import time

        self.delayed = False
        if progress is True:
            from ._util.progress import status as progress

            isatty = getattr(sys.stderr, "isatty", None)
            if not (isatty and isatty()):
                self.delayed, interval = True, quiet
        elif progress is not None and not callable(progress):
            from .errors import InputError

            raise InputError(f"progress must be None, True or a callable taking one message, got "
                             f"{type(progress).__name__}", argument="progress")
        self.progress, self.label, self.interval = progress, label, interval
        self.clock = time.perf_counter
        self.start = self.last = self.clock()
        self.pending = None      # a delayed stage line, shown once the fit turns out to be long
        self.shown = False

    def _emit(self, message: str) -> None:
        self.progress(f"{self.label}: {message}")
        self.last, self.shown = self.clock(), True

    def stage(self, message: str) -> None:
        if self.progress is None:
            return
        if self.delayed and not self.shown:
            self.pending = message
            return
        self._emit(message)

    def tick(self, evaluations: int, rms: float) -> None:
        if self.progress is None:
            return
        now = self.clock()
        if now - self.last >= self.interval:
            if self.pending is not None:
                self._emit(self.pending)
                self.pending = None
            self._emit(f"{evaluations} model evaluations, rms relative residual {rms:.4g}, "
                       f"{now - self.start:.0f} s")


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
    from scipy.optimize import least_squares

    from ._util.checks import positive_int

    if max_nfev is not None:
        max_nfev = positive_int(max_nfev, "max_nfev")
    report = _Reporter(progress, progress_label)
    if targets is not None:
        if robot is not None or measurements is not None:
            raise ModelError("give either robot and measurements or targets, not both")
        robots = _robots(targets)
    else:
        if robot is None or measurements is None:
            raise ModelError("identify needs a robot and its measurements (or targets)")
        data, source = _read_robot(robot)
        robots = [_Robot(_default_name(robot, 0), data, source, _read_measurements(measurements))]
    several = len(robots) > 1
    if not parameters:
        raise ModelError("give at least one parameter to identify")
    params = [_as_parameter(p) for p in parameters]
    labels = [p.label for p in params]
    if len(set(labels)) != len(labels):
        dup = sorted({x for x in labels if labels.count(x) > 1})
        raise ModelError(f"parameter listed twice: {', '.join(dup)}", key=dup[0])
    # places[i][k]: the (path, factor) places of parameter i in robot k
    places = [_places(par, robots, targets is not None) for par in params]
    for par, where in zip(params, places):
        if not any(where):
            raise ModelError(f"parameter {par.label!r} has no paths", key=par.label)
    if several:
        paths_of = [tuple(f"{r.name}:{path}" for r, here in zip(robots, where) for path, _ in here)
                    for where in places]
    else:
        paths_of = [tuple(path for path, _ in where[0]) for where in places]
    factors_of = [tuple(f for here in where for _, f in here) for where in places]

    def per_param(arg, what):
        if arg is None:
            return [None] * len(params)
        if isinstance(arg, dict):
            lookup = {}
            for k, v in arg.items():
                hits = [i for i, p in enumerate(params)
                        if k == p.label or k in paths_of[i]
                        or (not isinstance(p.paths, dict)
                            and k in [_entry(e)[0] for e in p.paths])]
                if not hits:
                    raise ModelError(f"{what} given for {k!r}, which is not a parameter "
                                     f"(parameters: {', '.join(labels)})", key=k)
                lookup[hits[0]] = v
            return [lookup.get(i) for i in range(len(params))]
        arg = list(arg)
        if len(arg) != len(params):
            raise ModelError(f"{what}: expected {len(params)} entries (one per parameter), got "
                             f"{len(arg)}")
        return arg

    for i, b in enumerate(per_param(bounds, "bounds")):
        if b is not None:
            lo, hi = b
            params[i] = dataclasses.replace(params[i], lower=lo, upper=hi)
    starts = per_param(initial, "initial")

    # -- values in the files, checks -------------------------------------------------------------
    p0, first = [], []
    for i, par in enumerate(params):
        vals = []
        for rb, here in zip(robots, places[i]):
            for path, factor in here:
                try:
                    container, key = _locate(rb.data, path, file=rb.source)
                except ModelError as exc:
                    raise (_for_robot(exc, rb.name) if several else exc) from None
                if isinstance(container, dict) and key not in container:
                    vals.append(1.0 / factor)  # a spring without scale
                    continue
                v = _scalar(container[key])
                if v is None:
                    raise ModelError(f"{f'robot {rb.name!r}: ' if several else ''}parameter "
                                     f"{par.label!r}: the value at {path!r} is not a number but "
                                     f"{_describe(container[key])}", file=rb.source, key=path)
                vals.append(v / factor)
        k = next(k for k, here in enumerate(places[i]) if here)
        first.append((robots[k], *places[i][k][0]))
        start = starts[i] if starts[i] is not None else par.initial
        p0.append(float(start) if start is not None else vals[0])
    p0 = np.array(p0, dtype=float)
    logs, lows, highs = [], [], []
    for par, v0, (rb, path, _) in zip(params, p0, first):
        lg, lo, hi = _bounds(par, v0, log)
        if lg and v0 <= 0:
            raise ModelError(f"parameter {par.label!r} starts at {v0:g}, but a log-parameter must "
                             "be positive; fit it with log=False (CLI --linear PATH)",
                             file=rb.source, key=path)
        if not lo <= v0 <= hi:
            raise ModelError(f"parameter {par.label!r} starts at {v0:g}, outside its bounds "
                             f"[{lo:g}, {hi:g}]", file=rb.source, key=path)
        logs.append(lg)
        lows.append(lo)
        highs.append(hi)
    logs = np.array(logs)
    lin_scale = np.array([_typical(par, v0, path, factor, rb.data, rb.source)
                          for par, v0, (rb, path, factor) in zip(params, p0, first)])

    def to_p(z):
        return np.where(logs, p0 * np.exp(np.where(logs, z, 0.0)), p0 + lin_scale * z)

    def dp_dz(z):
        return np.where(logs, to_p(z), lin_scale)

    with np.errstate(divide="ignore", invalid="ignore"):
        zlo = np.where(logs, np.log(np.maximum(lows, 0.0) / p0), (np.array(lows) - p0) / lin_scale)
        zhi = np.where(logs, np.log(np.array(highs) / p0), (np.array(highs) - p0) / lin_scale)
    zlo = np.where(np.isnan(zlo), -np.inf, zlo)

    # -- the model at the start (errors here are the user's) -------------------------------------
    problems = []
    for k, rb in enumerate(robots):
        try:
            problems.append(_Problem(rb.data, rb.source, params, [where[k] for where in places],
                                     p0, rb.measurements, rb.name if several else None))
        except ModelError as exc:
            raise (_for_robot(exc, rb.name) if several else exc) from None
    evaluations = 0

    def residuals(p):
        nonlocal evaluations
        evaluations += 1
        out = []
        for problem in problems:
            try:
                out.append(problem.residuals(p))
            except PkmstiffError as exc:
                if several and exc.args and isinstance(exc.args[0], str):
                    exc.args = (f"robot {problem.label!r}: {exc.args[0]}",) + exc.args[1:]
                raise
        return np.concatenate(out)

    r0 = residuals(p0)  # errors here (a bad pose, a bad robot) are reported as they are
    initial_rms = float(np.sqrt(np.mean(r0 ** 2)))
    m, n = len(r0), len(params)
    limit = max_nfev or 100 * (n + 1)
    report.stage(f"fitting {n} parameter{'s' * (n != 1)} to {m} residuals of "
                 f"{sum(len(rb.measurements) for rb in robots)} measurements (rms relative "
                 f"residual at the start {initial_rms:.4g}; at most {limit} optimizer evaluations)")

    failures = []

    def fun(z):
        p = to_p(z)
        try:
            out = residuals(p)
            report.tick(evaluations, float(np.sqrt(np.mean(out ** 2))))
            return out
        except PkmstiffError as exc:
            failures.append((p, exc))
            raise ConvergenceError(
                "the fit tried parameter values where the model fails ("
                + ", ".join(f"{par.label} = {v:.6g}" for par, v in zip(params, p))
                + f"): {exc}. Bound the parameters (bounds=..., CLI --bound) or start closer."
            ) from None

    z0 = np.zeros(n)
    span = np.isfinite(zlo) & np.isfinite(zhi)
    nudge = 1e-10 * np.where(span, zhi - zlo, 1.0)
    z0 = np.clip(z0, zlo + nudge, zhi - nudge)
    sol = least_squares(fun, z0, bounds=(zlo, zhi), method="trf", x_scale=X_SCALE,
                        xtol=XTOL, ftol=FTOL, gtol=GTOL, max_nfev=limit)
    if sol.status == 0:
        raise ConvergenceError(
            f"the fit did not converge within {sol.nfev} model evaluations (rms relative residual "
            f"{math.sqrt(np.mean(sol.fun ** 2)):.3g}, last values "
            + ", ".join(f"{par.label} = {v:.6g}" for par, v in zip(params, to_p(sol.x)))
            + "); raise max_nfev or start closer", iterations=int(sol.nfev))
    if sol.status < 0 or not np.all(np.isfinite(sol.fun)):
        raise ConvergenceError(f"the fit failed: {sol.message}", iterations=int(sol.nfev))
    z = sol.x
    p = to_p(z)
    evaluations += 1
    fitted = [problem.predict(p) for problem in problems]
    pieces = [problem.pieces(outputs) for problem, (_, outputs) in zip(problems, fitted)]
    r = np.concatenate([pc[0] for per in pieces for pc in per])

    # -- Jacobian at the optimum, central differences (one-sided next to a bound) ---------------
    report.stage(f"optimum after {evaluations} model evaluations (rms relative residual "
                 f"{math.sqrt(np.mean(sol.fun ** 2)):.4g}); Jacobian at the optimum "
                 f"({2 * n} evaluations)")
    J = np.empty((m, n))
    for k in range(n):
        h = diff_step
        up, down = z.copy(), z.copy()
        up[k] += h
        down[k] -= h
        try:
            if up[k] > zhi[k]:
                raise ConvergenceError("at bound")
            rp = residuals(to_p(up))
        except PkmstiffError:
            rp = None
        try:
            if down[k] < zlo[k]:
                raise ConvergenceError("at bound")
            rm = residuals(to_p(down))
        except PkmstiffError:
            rm = None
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
    for problem in problems:
        problem.set(p)  # leave the working dicts at the optimum

    # -- statistics ------------------------------------------------------------------------------
    stats = _statistics(J, r, identifiability_tol, confidence)
    ident, no_effect, cov_z, se_z, t = (stats[k] for k in ("ident", "no_effect", "cov_z", "se_z",
                                                           "t"))
    warnings = list(stats["warnings"])
    g = dp_dz(z)
    cov_p = cov_z * np.outer(g, g)
    estimates, values = [], {}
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
        estimates.append(ParameterEstimate(
            name=par.label, paths=paths_of[k], initial=float(p0[k]), value=float(p[k]),
            std_error=float(se), interval=(float(lo_), float(hi_)),
            relative_std_error=float(se / abs(p[k])) if p[k] != 0 else math.inf,
            identifiable=bool(ident[k]), at_bound=at_bound, log=bool(logs[k]),
            robots=tuple(rb.name for rb, here in zip(robots, places[k]) if here),
            factors=factors_of[k]))
        values[par.label] = float(p[k])
    for k in np.nonzero(no_effect)[0]:
        warnings.append(f"{params[k].label} has no effect on the measured quantities")
    for est in estimates:
        if est.identifiable and est.relative_std_error > 0.5:
            warnings.append(f"{est.name} is poorly determined (relative standard error "
                            f"{est.relative_std_error:.0%}): its effect is small against the "
                            "residuals; fix it or add measurements where it matters")
    units = [dict(getattr(robot_fit, "units", {})) for robot_fit, _ in fitted]
    for est in estimates:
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

    # -- per robot and measurement ---------------------------------------------------------------
    reports, fits, row = [], [], 0
    for k, (rb, problem, (robot_fit, outputs), per) in enumerate(zip(robots, problems, fitted,
                                                                     pieces)):
        mine = []
        for i, (meas, model, (wrel, rel, labels)) in enumerate(zip(rb.measurements, outputs, per)):
            blocks = {}
            for b in dict.fromkeys(labels.tolist()):
                sel = labels == b
                blocks[b] = float(np.sqrt(np.mean(rel[sel] ** 2)))
            measured = meas.compliance if meas.kind == "compliance" else meas.displacement
            mine.append(MeasurementResidual(
                index=i, name=meas.name or f"#{i}", kind=meas.kind, position=meas.position,
                rotation=meas.rotation, model=np.array(model), measured=np.array(measured),
                entries=wrel, rms=float(np.sqrt(np.mean(rel ** 2))),
                max=float(np.max(np.abs(rel))), blocks=blocks, target=rb.name))
        rows = slice(row, row + sum(len(pc[0]) for pc in per))
        row = rows.stop
        fits.append(TargetFit(
            name=rb.name, source=rb.source, robot=robot_fit, data=copy.deepcopy(problem.data),
            parameters=tuple(e for e, where in zip(estimates, places) if where[k]),
            residuals=tuple(mine), rows=rows, rms=float(np.sqrt(np.mean(r[rows] ** 2))),
            initial_rms=float(np.sqrt(np.mean(r0[rows] ** 2))), confidence=float(confidence)))
        reports.extend(mine)
    one = fits[0] if not several else None
    dof = stats["dof"]
    report.stage(f"done: {evaluations} model evaluations in {report.clock() - report.start:.1f} s")
    return IdentificationResult(
        parameters=tuple(estimates), values=values, covariance=cov_p, correlation=stats["corr"],
        singular_values=stats["sv"], condition_number=stats["cond"],
        null_directions=stats["null_directions"], jacobian=J, residual_vector=r,
        residuals=tuple(reports), rms=float(np.sqrt(np.mean(r ** 2))), initial_rms=initial_rms,
        s=math.sqrt(stats["s2"]) if dof > 0 else math.nan, dof=dof, confidence=float(confidence),
        t_value=t, nfev=int(sol.nfev), status=int(sol.status), message=str(sol.message),
        robot=one.robot if one else None, data=one.data if one else None,
        source=one.source if one else None, warnings=warnings, targets=tuple(fits),
        evaluations=evaluations)


def _statistics(J, r, identifiability_tol, confidence) -> dict:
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
    t = _t_quantile(confidence, dof) if dof > 0 else math.nan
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
