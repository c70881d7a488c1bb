"""Straight links for the ``link`` element: collinear beam pieces along local +x, clamped at the
root, that a chain can place as one spring at the tip or as ``n`` equal segments.

A link of length ``L`` written as the pair ``fixed: {tx: L}`` + ``spring: NAME`` is the lumped model
of the paper (one 6-dof spring at the link's tip). Its segmented form is ``n`` repetitions of a
translation ``L/n`` along x followed by the tip spring of that segment alone (the part of the link
between ``i L/n`` and ``(i+1) L/n``, clamped at its own root). In the unloaded (linear) analysis the
two are the same structure: the compliance of a clamped beam at its tip is the sum of its parts'
compliances, each carried rigidly to the tip (:func:`carry_along_x`), which is what the chain's
kinematics does with the ``n`` springs. Under load the segmented chain bends in ``n`` places, which
is what makes the loaded mode converge to a continuous beam (docs/loaded-mode.md).

Frames: every compliance here is a 6x6 matrix in a frame with the link's axes (x along the link),
for twists (translation of the frame's origin, rotation) per wrench (force at the origin, moment),
order ``tx ty tz rx ry rz``, as a ``beam`` spring's.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._util.checks import short_repr
from ..errors import InputError
from .beams import beam_compliance
from .sections import Section

__all__ = ["BeamPiece", "StraightLink", "carry_along_x"]


@dataclass(frozen=True)
class BeamPiece:
    """A uniform straight beam of ``length`` along local x (the keys of a ``beam`` spring)."""

    length: float
    E: float
    G: float
    section: Section
    model: str = "euler-bernoulli"
    rotation: float = 0.0

    def compliance(self, length: float) -> np.ndarray:
        """Tip compliance (6, 6) of the first ``length`` of this piece (same section)."""
        return beam_compliance(length, self.E, self.G, self.section, model=self.model,
                               rotation=self.rotation)


def carry_along_x(C: np.ndarray, d: float) -> np.ndarray:
    """A tip compliance ``C`` (6, 6) carried rigidly a distance ``d`` further along local x.

    A twist ``(v, w)`` of a rigid body at a point is ``(v - r x w, w)`` at the point ``r`` further
    on, so ``C' = A C A^T`` with ``A = [[I, -[r]x], [0, I]]``, ``r = (d, 0, 0)``.
    """
    A = np.eye(6)
    A[1, 5], A[2, 4] = d, -d  # -[r]x for r = d e_x: rows y, z of the translation
    return A @ C @ A.T


class StraightLink:
    """A straight link: collinear :class:`BeamPiece` s in series from its clamped root, along +x.

    ``scale`` multiplies the stiffness (divides the compliance), as a spring's ``scale`` key.
    This is what :meth:`pkmstiff.model.ChainBuilder.link` needs of a link: its :attr:`length` and
    the :meth:`stiffness` of any part of it.
    """

    def __init__(self, pieces, scale: float = 1.0):
        pieces = tuple(pieces)
        if not pieces or not all(isinstance(p, BeamPiece) for p in pieces):
            raise InputError("a straight link is a non-empty sequence of BeamPiece, got "
                             f"{short_repr(pieces)}", argument="pieces")
        if not all(np.isfinite(p.length) and p.length > 0 for p in pieces):
            raise InputError("every piece of a straight link needs a positive finite length",
                             argument="pieces")
        if not (np.isfinite(scale) and scale > 0):
            raise InputError(f"scale must be a positive number, got {short_repr(scale)}",
                             argument="scale")
        self.pieces = pieces
        self.scale = float(scale)
        self._ends = np.cumsum([p.length for p in pieces])

    @property
    def length(self) -> float:
        """The link's length L (length unit), root to tip."""
        return float(self._ends[-1])

    def compliance(self, start: float = 0.0, end: float | None = None) -> np.ndarray:
        """Tip compliance (6, 6) of the part of the link from ``start`` to ``end`` (distances from
        the root along x; default the whole link), clamped at ``start``, at its tip ``end``."""
        return self._unscaled_compliance(start, end) / self.scale

    def stiffness(self, start: float = 0.0, end: float | None = None) -> np.ndarray:
        """The inverse of :meth:`compliance` (6, 6), symmetric; for a link of one piece and the
        whole length, computed as a ``beam`` spring of the robot file is (the same bits)."""
        K = np.linalg.inv(self._unscaled_compliance(start, end))
        if self.scale != 1.0:
            K = K * self.scale
        return 0.5 * (K + K.T)

    def _unscaled_compliance(self, start, end):
        end = self.length if end is None else float(end)
        if not 0.0 <= start < end:
            raise InputError(f"a part of a link needs 0 <= start < end, got start {start!r}, end "
                             f"{end!r}", argument="start")
        C, parts, begin = None, 0, 0.0
        for piece, stop in zip(self.pieces, self._ends):
            lo, hi = max(begin, start), min(stop, end)
            if hi > lo:
                Ci = piece.compliance(hi - lo)
                Ci = Ci if hi == end else carry_along_x(Ci, end - hi)
                C, parts = (Ci if C is None else C + Ci), parts + 1
            begin = stop
        return C if parts == 1 else 0.5 * (C + C.T)

    def segments(self, n: int) -> list:
        """The ``n`` equal segments: a list of ``(length, compliance)``, root to tip, each
        compliance that of the segment alone at its own tip."""
        L = self.length
        cuts = [L * i / n for i in range(n)] + [L]
        return [(b - a, self.compliance(a, b)) for a, b in zip(cuts[:-1], cuts[1:])]
