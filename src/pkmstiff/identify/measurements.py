"""Measurements for :func:`pkmstiff.identify.identify`: a measured Cartesian compliance (all of it
or some 3x3 blocks) or a measured displacement under a known wrench, at one platform pose.

:func:`compliance_measurement` and :func:`load_measurement` check their numbers and build the
:class:`ComplianceMeasurement` / :class:`LoadMeasurement` objects with the scales that make each
residual relative (see ``docs/identification.md``). Reading them from a file is
:mod:`pkmstiff.identify.readers`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .._util.numbers import scalar
from ..errors import MeasurementError

__all__ = ["BLOCKS", "COMPONENTS", "ComplianceMeasurement", "LoadMeasurement",
           "compliance_measurement", "load_measurement"]

#: the 3x3 blocks of a 6x6 compliance (rows, columns): translations per force (length/force),
#: rotations per moment (rad/(force length)) and the coupling C[0:3, 3:6] (translation per moment,
#: 1/force; its transpose C[3:6, 0:3] is the same numbers for a symmetric matrix)
BLOCKS = {
    "translational": (slice(0, 3), slice(0, 3)),
    "rotational": (slice(3, 6), slice(3, 6)),
    "coupling": (slice(0, 3), slice(3, 6)),
}
#: the components of a twist or displacement (dp, phi), in order
COMPONENTS = ("tx", "ty", "tz", "rx", "ry", "rz")


def _array(value, shape, what, *, file=None, key=None, allow_nan=False) -> np.ndarray:
    """A float array of the given shape from nested lists (numbers may be numeric strings)."""
    def conv(v):
        if v is None and allow_nan:
            return np.nan
        s = scalar(v)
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
    if compliance is not None:
        if any(b is not None for b in (translational, rotational, coupling)):
            raise MeasurementError(f"{what}: give either a 6x6 compliance or its blocks, not both",
                                   file=_file, key=_key)
        C, used = _from_matrix(compliance, blocks, what, _file, _key)
    else:
        if blocks is not None:
            raise MeasurementError(f"{what}: blocks selects blocks of a 6x6 compliance; give the "
                                   "compliance", file=_file, key=_key)
        C, used = _from_blocks(translational, rotational, coupling, what, _file, _key)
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
    w = scalar(weight)
    if w is None or not w > 0 or not math.isfinite(w):
        raise MeasurementError(f"{what}: weight must be a positive number, got {weight!r}",
                               file=_file, key=_key)
    return ComplianceMeasurement(p, r, Csym, used, scale, w, name or "")


def _from_matrix(compliance, blocks, what, file, key):
    """(C (6, 6), used (6, 6) bool) of a full compliance with the chosen blocks used."""
    used = np.zeros((6, 6), dtype=bool)
    C = _array(compliance, (6, 6), f"{what}: compliance", file=file, key=key, allow_nan=True)
    chosen = list(BLOCKS) if blocks is None else list(blocks)
    for b in chosen:
        if b not in BLOCKS:
            raise MeasurementError(f"{what}: unknown block {b!r}; blocks are "
                                   f"{', '.join(BLOCKS)}", file=file, key=key)
        rs, cs = BLOCKS[b]
        used[rs, cs] = True
        used[cs, rs] = True
    return C, used


def _from_blocks(translational, rotational, coupling, what, file, key):
    """(C (6, 6), NaN where not given; used (6, 6) bool) of the given 3x3 blocks."""
    C = np.full((6, 6), np.nan)
    used = np.zeros((6, 6), dtype=bool)
    for b, M in (("translational", translational), ("rotational", rotational),
                 ("coupling", coupling)):
        if M is None:
            continue
        rs, cs = BLOCKS[b]
        A = _array(M, (3, 3), f"{what}: {b}", file=file, key=key, allow_nan=True)
        C[rs, cs] = A
        C[cs, rs] = A.T if b == "coupling" else C[cs, rs]
        used[rs, cs] = True
        used[cs, rs] = True
    if not used.any():
        raise MeasurementError(f"{what}: needs a compliance (6x6) or at least one block "
                               "(translational, rotational, coupling)", file=file, key=key)
    return C, used


def _compliance_scale(C, used, sigma, what, file, key):
    """(6, 6) divisor of each entry's residual: the given ``sigma`` or the blocks' magnitudes."""
    if sigma is not None:
        return _sigma_scale(used, sigma, what, file, key)
    scale = np.full((6, 6), np.nan)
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


def _sigma_scale(used, sigma, what, file, key):
    """(6, 6) residual scale from a given sigma: a number, a (6, 6) array or a dict per block."""
    scale = np.full((6, 6), np.nan)
    if isinstance(sigma, dict):
        for b, v in sigma.items():
            if b not in BLOCKS:
                raise MeasurementError(f"{what}: sigma: unknown block {b!r}", file=file, key=key)
            s = scalar(v)
            if s is None or not s > 0:
                raise MeasurementError(f"{what}: sigma.{b} must be a positive number",
                                       file=file, key=key)
            rs, cs = BLOCKS[b]
            scale[rs, cs] = s
            scale[cs, rs] = s
    elif scalar(sigma) is not None:
        scale[:] = scalar(sigma)
    else:
        scale = _array(sigma, (6, 6), f"{what}: sigma", file=file, key=key, allow_nan=True)
        scale = np.where(np.isnan(scale), scale.T, scale)
    bad = used & ~(scale > 0)
    if bad.any():
        i, j = np.argwhere(bad)[0]
        raise MeasurementError(f"{what}: sigma must be positive for every entry used "
                               f"(entry [{i}][{j}])", file=file, key=key)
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
    mask = _component_mask(components, what, _file, _key)
    mask &= np.isfinite(d)
    if not mask.any():
        raise MeasurementError(f"{what}: no measured displacement components", file=_file, key=_key)
    if not np.any(W):
        raise MeasurementError(f"{what}: the wrench is zero", file=_file, key=_key)
    if sigma is not None:
        s = scalar(sigma)
        sig = np.full(6, s) if s is not None else _array(sigma, (6,), f"{what}: sigma", file=_file,
                                                          key=_key)
        if not np.all(sig[mask] > 0):
            raise MeasurementError(f"{what}: sigma must be positive", file=_file, key=_key)
    else:
        sig = None
    w = scalar(weight)
    if w is None or not w > 0:
        raise MeasurementError(f"{what}: weight must be a positive number", file=_file, key=_key)
    steps = int(steps)
    if steps < 1:
        raise MeasurementError(f"{what}: steps must be a positive integer", file=_file, key=_key)
    return LoadMeasurement(p, r, W, np.where(mask, d, np.nan), bool(loaded), steps, mask, sig, w,
                           name or "")


def _component_mask(components, what, file, key) -> np.ndarray:
    """(6,) bool of the measured components: all (None), names (``"tx"``...) or a mask."""
    if components is None:
        return np.ones(6, dtype=bool)
    if all(isinstance(c, str) for c in components):
        bad = [c for c in components if c not in COMPONENTS]
        if bad:
            raise MeasurementError(f"{what}: unknown components {bad}; use {', '.join(COMPONENTS)}",
                                   file=file, key=key)
        return np.array([c in components for c in COMPONENTS])
    mask = np.asarray(components, dtype=bool)
    if mask.shape != (6,):
        raise MeasurementError(f"{what}: components must be names or a 6-element mask",
                               file=file, key=key)
    return mask
