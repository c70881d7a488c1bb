"""Beam models of link compliance: 6x6 tip compliance of a straight cantilever beam.

The beam runs along local +x from its clamped root to its tip; the compliance is expressed in the
tip frame (axes parallel to the root frame) for twists (translation, rotation) and wrenches
(force, moment) at the tip, order tx ty tz rx ry rz -- the frame and order of a 6-dof virtual spring
placed at the tip.
"""

from __future__ import annotations

import numpy as np

from .._util.checks import short_repr
from ..errors import InputError
from .sections import Section

__all__ = ["euler_bernoulli_compliance", "timoshenko_compliance", "beam_compliance", "shear_modulus",
           "BEAM_MODELS"]

BEAM_MODELS = ("euler-bernoulli", "timoshenko")


def shear_modulus(E: float, nu: float) -> float:
    """G = E / (2 (1 + nu)) for an isotropic material (-1 < nu < 0.5)."""
    if not -1.0 < nu < 0.5:
        raise InputError(f"Poisson's ratio nu must lie in (-1, 0.5), got {short_repr(nu)}")
    return E / (2.0 * (1.0 + nu))


def euler_bernoulli_compliance(length: float, E: float, G: float, section: Section) -> np.ndarray:
    """Euler-Bernoulli tip compliance (6, 6) of a cantilever of given length along local x.

    Non-zero terms (L length, A, Iy, Iz, J of the section)::

        C[tx,tx] = L/(E A)           C[rx,rx] = L/(G J)
        C[ty,ty] = L^3/(3 E Iz)      C[rz,rz] = L/(E Iz)      C[ty,rz] = +L^2/(2 E Iz)
        C[tz,tz] = L^3/(3 E Iy)      C[ry,ry] = L/(E Iy)      C[tz,ry] = -L^2/(2 E Iy)

    The signs follow from the rotation that a tip force produces: a force along +y turns the tip
    about +z, a force along +z turns it about -y.
    """
    for name, v in (("length", length), ("E", E), ("G", G)):
        if not (np.isfinite(v) and v > 0):
            raise InputError(f"beam {name} must be a positive number, got {short_repr(v)}")
    L, E, G = np.float64(length), np.float64(E), np.float64(G)  # out of range: inf/0, no raise
    C = np.zeros((6, 6))
    with np.errstate(all="ignore"):
        C[0, 0] = L / (E * section.A)
        C[1, 1] = L**3 / (3 * E * section.Iz)
        C[2, 2] = L**3 / (3 * E * section.Iy)
        C[3, 3] = L / (G * section.J)
        C[4, 4] = L / (E * section.Iy)
        C[5, 5] = L / (E * section.Iz)
        C[1, 5] = C[5, 1] = L**2 / (2 * E * section.Iz)
        C[2, 4] = C[4, 2] = -(L**2) / (2 * E * section.Iy)
    _check_range(C, L, E, G, section)
    return C


def _check_range(C, L, E, G, section):
    """InputError if a compliance entry overflowed (inf, NaN) or a diagonal one underflowed to 0:
    a beam with extreme but finite data that float64 cannot represent (E: 5e-324 gives inf)."""
    if np.isfinite(C).all() and (np.diag(C) > 0).all():
        return
    what = "is not finite" if not np.isfinite(C).all() else "underflows to 0"
    raise InputError(f"the beam's compliance {what} (L = {L:.6g}, E = {E:.6g}, G = {G:.6g}, "
                     f"A = {section.A:.6g}, Iy = {section.Iy:.6g}, Iz = {section.Iz:.6g}, "
                     f"J = {section.J:.6g} overflow or underflow the float range): check these "
                     "for extreme magnitudes")


def timoshenko_compliance(length: float, E: float, G: float, section: Section) -> np.ndarray:
    """Timoshenko (shear-deformable) tip compliance (6, 6) of a cantilever along local x.

    The Euler-Bernoulli terms plus the shear deflection under a tip force::

        C[ty,ty] += L / (ky G A),     C[tz,tz] += L / (kz G A)

    with the section's shear coefficients for nu = E/(2G) - 1. The tip rotations (and so the
    coupling terms) are those of Euler-Bernoulli: shear does not turn the cross-sections of a
    cantilever loaded at its tip.
    """
    C = euler_bernoulli_compliance(length, E, G, section)
    ky, kz = section.shear_coefficients(E / (2.0 * G) - 1.0)
    with np.errstate(all="ignore"):
        C[1, 1] += np.float64(length) / (ky * G * section.A)
        C[2, 2] += np.float64(length) / (kz * G * section.A)
    _check_range(C, length, E, G, section)
    return C


def beam_compliance(length: float, E: float, G: float, section: Section, *,
                    model: str = "euler-bernoulli", rotation: float = 0.0) -> np.ndarray:
    """Tip compliance (6, 6) of a straight cantilever along local x, in the tip frame.

    Parameters
    ----------
    length, E, G : beam length, Young's and shear moduli (file units).
    section : Section, with its axes y', z' turned by ``rotation`` (rad) about the beam axis from
        the beam's local y, z.
    model : ``"euler-bernoulli"`` or ``"timoshenko"``.
    """
    if model not in BEAM_MODELS:
        raise InputError(f"unknown beam model {short_repr(model)}; expected one of "
                         f"{', '.join(BEAM_MODELS)}")
    C = (euler_bernoulli_compliance if model == "euler-bernoulli" else timoshenko_compliance)(
        length, E, G, section)
    if rotation:
        c, s = np.cos(rotation), np.sin(rotation)
        R = np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
        T = np.zeros((6, 6))
        T[:3, :3] = T[3:, 3:] = R
        C = T @ C @ T.T
    return 0.5 * (C + C.T)
