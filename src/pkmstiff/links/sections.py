"""Cross-section properties of beams: area, second moments and torsion constant.

Sections lie in the beam's local y-z plane (the beam axis is local x). ``Iy`` is the second moment
about local y (resisting bending in the x-z plane), ``Iz`` about local z (bending in x-y), ``J`` the
torsion constant (Saint-Venant), all in the robot file's length unit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Section", "circle", "tube", "rectangle", "custom", "rectangle_torsion_constant"]


@dataclass(frozen=True)
class Section:
    """Section properties: A (length^2), Iy, Iz, J (length^4)."""

    A: float
    Iy: float
    Iz: float
    J: float

    def __post_init__(self):
        for name in ("A", "Iy", "Iz", "J"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"section property {name} must be a positive number, got {value!r}")


def _positive(**values):
    for name, v in values.items():
        if not (isinstance(v, (int, float)) and not isinstance(v, bool) and np.isfinite(v) and v > 0):
            raise ValueError(f"{name} must be a positive number, got {v!r}")


def circle(diameter: float) -> Section:
    """Solid circle of the given diameter: A = pi d^2/4, Iy = Iz = pi d^4/64, J = pi d^4/32."""
    _positive(diameter=diameter)
    d = float(diameter)
    I = np.pi * d**4 / 64
    return Section(np.pi * d**2 / 4, I, I, 2 * I)


def tube(outer: float, inner: float) -> Section:
    """Circular tube with outer and inner diameters (inner < outer)."""
    _positive(outer=outer)
    if not (isinstance(inner, (int, float)) and 0 <= inner < outer):
        raise ValueError(f"tube inner diameter must satisfy 0 <= inner < outer = {outer}, got {inner!r}")
    D, d = float(outer), float(inner)
    I = np.pi * (D**4 - d**4) / 64
    return Section(np.pi * (D**2 - d**2) / 4, I, I, 2 * I)


def rectangle_torsion_constant(a: float, b: float) -> float:
    """Saint-Venant torsion constant of a solid rectangle with sides a, b (approximation)::

        J = a b^3 (1/3 - 0.21 (b/a) (1 - b^4 / (12 a^4))),  a >= b.
    """
    a, b = max(a, b), min(a, b)
    return a * b**3 * (1.0 / 3.0 - 0.21 * (b / a) * (1.0 - b**4 / (12.0 * a**4)))


def rectangle(width: float, height: float) -> Section:
    """Solid rectangle, ``width`` along local y and ``height`` along local z.

    Iz = height width^3 / 12 (bending in x-y), Iy = width height^3 / 12 (bending in x-z).
    """
    _positive(width=width, height=height)
    w, h = float(width), float(height)
    return Section(w * h, w * h**3 / 12, h * w**3 / 12, rectangle_torsion_constant(w, h))


def custom(A: float, Iy: float, Iz: float, J: float) -> Section:
    """User-given section properties."""
    _positive(A=A, Iy=Iy, Iz=Iz, J=J)
    return Section(float(A), float(Iy), float(Iz), float(J))
