"""Cross-section properties of beams: area, second moments, torsion constant, shear coefficients.

Sections lie in the beam's local y-z plane (the beam axis is local x). ``Iy`` is the second moment
about local y (resisting bending in the x-z plane, deflection along z), ``Iz`` about local z
(bending in x-y, deflection along y), ``J`` the torsion constant (Saint-Venant), all in the robot
file's length unit. Shear coefficients ``ky``, ``kz`` (Timoshenko) give the shear areas ``ky A``
(shear force along y) and ``kz A`` (along z); most depend on Poisson's ratio (Cowper, 1966), so a
section carries a function of nu.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from .._util.checks import short_repr
from ..errors import InputError

__all__ = [
    "Section",
    "circle",
    "tube",
    "rectangle",
    "rectangular_tube",
    "i_section",
    "custom",
    "rectangle_torsion_constant",
]


def _nu_free(ky, kz):
    return lambda nu: (ky, kz)


@dataclass(frozen=True)
class Section:
    """Section properties: A (length^2), Iy, Iz, J (length^4) and shear coefficients.

    shear : callable nu -> (ky, kz), the Timoshenko shear coefficients for Poisson's ratio nu.
    name : what the section is, for reports.
    """

    A: float
    Iy: float
    Iz: float
    J: float
    shear: Callable = field(default=_nu_free(5.0 / 6.0, 5.0 / 6.0), compare=False, repr=False)
    name: str = "custom"

    def __post_init__(self):
        for name in ("A", "Iy", "Iz", "J"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise InputError(f"section property {name} must be a positive number, got "
                                 f"{short_repr(value)}")

    def shear_coefficients(self, nu: float) -> tuple:
        """(ky, kz) for Poisson's ratio nu."""
        ky, kz = self.shear(nu)
        if not (0 < ky <= 1.5 and 0 < kz <= 1.5):
            raise InputError(f"shear coefficients must lie in (0, 1.5], got ({ky}, {kz})")
        return float(ky), float(kz)


def _positive(**values):
    for name, v in values.items():
        if not (isinstance(v, (int, float)) and not isinstance(v, bool) and np.isfinite(v) and v > 0):
            raise InputError(f"{name} must be a positive number, got {short_repr(v)}")


def _computed(A, Iy, Iz, J, shear, name) -> Section:
    """The Section of properties computed from a factory's dimensions (numpy floats, so that an
    out-of-range value is inf, NaN or 0 rather than an OverflowError or ZeroDivisionError): a
    property that left the float range is an InputError saying so and naming the section."""
    for prop, v in (("A", A), ("Iy", Iy), ("Iz", Iz), ("J", J)):
        if not (np.isfinite(v) and v > 0):
            side = "underflows to 0 in" if v == 0 else "overflows"
            raise InputError(f"{name}: its {prop} {side} the float range (second moments are 4th "
                             "powers of the dimensions, so these must lie between about 1e-77 "
                             "and 1e77 length units)")
    return Section(float(A), float(Iy), float(Iz), float(J), shear, name)


def circle(diameter: float) -> Section:
    """Solid circle: A = pi d^2/4, Iy = Iz = pi d^4/64, J = pi d^4/32; k = 6(1+nu)/(7+6nu)."""
    _positive(diameter=diameter)
    d = np.float64(diameter)
    with np.errstate(all="ignore"):  # out of range: inf or 0, refused by _computed
        I = np.pi * d**4 / 64
        A = np.pi * d**2 / 4

    def shear(nu):
        k = 6 * (1 + nu) / (7 + 6 * nu)
        return k, k

    return _computed(A, I, I, 2 * I, shear, f"circle d={d:g}")


def tube(outer: float, inner: float) -> Section:
    """Circular tube with outer and inner diameters (0 <= inner < outer); Cowper's shear coefficient
    k = 6(1+nu)(1+m^2)^2 / ((7+6nu)(1+m^2)^2 + (20+12nu) m^2), m = inner/outer."""
    _positive(outer=outer)
    if not (isinstance(inner, (int, float)) and 0 <= inner < outer):
        raise InputError(f"tube inner diameter must satisfy 0 <= inner < outer = {outer}, got "
                         f"{short_repr(inner)}")
    D, d = np.float64(outer), np.float64(inner)
    with np.errstate(all="ignore"):  # out of range: inf, NaN or 0, refused by _computed
        I = np.pi * (D**4 - d**4) / 64
        A = np.pi * (D**2 - d**2) / 4
    m2 = float((d / D) ** 2)

    def shear(nu):
        k = 6 * (1 + nu) * (1 + m2) ** 2 / ((7 + 6 * nu) * (1 + m2) ** 2 + (20 + 12 * nu) * m2)
        return k, k

    return _computed(A, I, I, 2 * I, shear, f"tube {D:g}/{d:g}")


def rectangle_torsion_constant(a: float, b: float) -> float:
    """Saint-Venant torsion constant of a solid rectangle with sides a, b (approximation)::

        J = a b^3 (1/3 - 0.21 (b/a) (1 - b^4 / (12 a^4))),  a >= b.
    """
    a, b = max(a, b), min(a, b)
    r = b / a  # the ratio first: b^4 / a^4 would underflow (0 / 0) or overflow for extreme sides
    with np.errstate(all="ignore"):
        return a * np.float64(b) ** 3 * (1.0 / 3.0 - 0.21 * r * (1.0 - r**4 / 12.0))


def rectangle(width: float, height: float) -> Section:
    """Solid rectangle, ``width`` along local y and ``height`` along local z.

    Iz = height width^3 / 12 (bending in x-y), Iy = width height^3 / 12 (bending in x-z),
    k = 10(1+nu)/(12+11nu) (Cowper).
    """
    _positive(width=width, height=height)
    w, h = np.float64(width), np.float64(height)

    def shear(nu):
        k = 10 * (1 + nu) / (12 + 11 * nu)
        return k, k

    with np.errstate(all="ignore"):  # out of range: inf or 0, refused by _computed
        return _computed(w * h, w * h**3 / 12, h * w**3 / 12, rectangle_torsion_constant(w, h),
                         shear, f"rectangle {w:g}x{h:g}")


def rectangular_tube(width: float, height: float, thickness: float) -> Section:
    """Thin-walled rectangular tube: outer ``width`` (local y) x ``height`` (local z), uniform wall
    ``thickness``. Bredt's torsion constant J = 2 t (w-t)^2 (h-t)^2 / (w + h - 2t); shear areas of
    the walls parallel to each shear force (2 h t for a force along z, 2 w t along y)."""
    _positive(width=width, height=height, thickness=thickness)
    w, h, t = np.float64(width), np.float64(height), np.float64(thickness)
    if 2 * t >= min(w, h):
        raise InputError(f"wall thickness {t:g} must be less than half the smaller side {min(w, h):g}")
    with np.errstate(all="ignore"):  # out of range: inf, NaN or 0, refused by _computed
        wi, hi = w - 2 * t, h - 2 * t
        A = w * h - wi * hi
        Iy = (w * h**3 - wi * hi**3) / 12
        Iz = (h * w**3 - hi * wi**3) / 12
        J = 2 * t * (w - t) ** 2 * (h - t) ** 2 / (w + h - 2 * t)
        ky, kz = min(1.0, 2 * w * t / A), min(1.0, 2 * h * t / A)
    return _computed(A, Iy, Iz, J, _nu_free(float(ky), float(kz)),
                     f"rectangular tube {w:g}x{h:g}x{t:g}")


def i_section(width: float, height: float, flange: float, web: float) -> Section:
    """I-section (H-beam): flanges of ``width`` (along local y) and thickness ``flange``, total
    ``height`` (along local z), web thickness ``web``. Strong axis is local y (Iy > Iz for a usual
    profile). Open thin-walled torsion J = (2 b tf^3 + (h - tf) tw^3) / 3; shear area of the web
    (h - 2 tf) tw for forces along z, 5/6 of the flanges' 2 b tf along y."""
    _positive(width=width, height=height, flange=flange, web=web)
    b, h, tf, tw = np.float64(width), np.float64(height), np.float64(flange), np.float64(web)
    if 2 * tf >= h or tw >= b:
        raise InputError("i_section needs 2 * flange < height and web < width")
    with np.errstate(all="ignore"):  # out of range: inf, NaN or 0, refused by _computed
        hw = h - 2 * tf
        A = 2 * b * tf + hw * tw
        Iy = (b * h**3 - (b - tw) * hw**3) / 12
        Iz = (2 * tf * b**3 + hw * tw**3) / 12
        J = (2 * b * tf**3 + (h - tf) * tw**3) / 3
        ky, kz = min(1.0, 5.0 / 6.0 * 2 * b * tf / A), min(1.0, hw * tw / A)
    return _computed(A, Iy, Iz, J, _nu_free(float(ky), float(kz)), f"I {b:g}x{h:g}x{tf:g}x{tw:g}")


def custom(A: float, Iy: float, Iz: float, J: float, ky: float = 5.0 / 6.0,
           kz: float = 5.0 / 6.0) -> Section:
    """User-given section properties and shear coefficients (default 5/6)."""
    _positive(A=A, Iy=Iy, Iz=Iz, J=J, ky=ky, kz=kz)
    if ky > 1.5 or kz > 1.5:
        raise InputError(f"shear coefficients must lie in (0, 1.5], got ky={short_repr(ky)}, "
                         f"kz={short_repr(kz)}")
    return Section(float(A), float(Iy), float(Iz), float(J), _nu_free(float(ky), float(kz)))
