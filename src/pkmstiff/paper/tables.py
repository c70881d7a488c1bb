"""The paper's published numbers (section 5, Tables 1-3) and how they are read: the points, the
loading, the display scalings, the values as printed and as floats, and their rounding.

The points and the loading are the report's (:data:`pkmstiff.report.ORTHOGLIDE_POINTS`,
:data:`pkmstiff.report.DEFAULT_DISPLACEMENT`), defined once there."""

from __future__ import annotations

import math
from decimal import Decimal
from pathlib import Path

import numpy as np

from ..errors import PkmstiffError
from ..report import DEFAULT_DISPLACEMENT, ORTHOGLIDE_POINTS
from ..report.markup import ROT_SCALE, TRAN_SCALE

__all__ = ["PAPER", "PAPER_TEXT", "POINTS", "DISPLACEMENT", "SCALE", "MODES", "EXAMPLE_FILES",
           "paper_rounding", "default_examples"]

#: the paper's characteristic points (mm)
POINTS = dict(ORTHOGLIDE_POINTS)
#: the paper's loading: a prescribed platform displacement (mm, rad)
DISPLACEMENT = DEFAULT_DISPLACEMENT
#: the direction of the paper's points and of its loading
DIAGONAL = np.ones(3) / math.sqrt(3.0)

# Published values, as printed (so that the rounding of each number is known). Each 3x3 block of
# the paper's tables has equal diagonal entries and equal off-diagonal entries (cyclic symmetry),
# stored as (diagonal, off-diagonal); k_tran in 1e-4 mm/N, k_rot in 1e-7 rad/(N mm). Table 3: the
# force and moment components F (N) and M (N mm), equal for x, y and z.
PAPER_TEXT = {
    "3-PUU": {
        "unloaded": {"Q0": {"k_tran": ("2.78", "0"), "k_rot": ("20.9", "0")},
                     "Q1": {"k_tran": ("10.9", "5.5"), "k_rot": ("24.1", "7.5")},
                     "Q2": {"k_tran": ("71.3", "-35.0"), "k_rot": ("25.8", "-7.4")}},
        "loaded": {"Q0": {"k_tran": ("2.74", "-0.02"), "k_rot": ("16.7", "-0.02")},
                   "Q1": {"k_tran": ("10.5", "5.3"), "k_rot": ("22.0", "6.0")},
                   "Q2": {"k_tran": ("39.1", "-18.9"), "k_rot": ("15.4", "-0.7")}},
        "wrench": {"Q0": ("1823", "-101"), "Q1": ("234", "524"), "Q2": ("4104", "-2525")},
    },
    "3-PRPaR": {
        "unloaded": {"Q0": {"k_tran": ("2.78", "0"), "k_rot": ("1.94", "0")},
                     "Q1": {"k_tran": ("9.86", "5.80"), "k_rot": ("2.06", "-0.32")},
                     "Q2": {"k_tran": ("21.2", "-10.2"), "k_rot": ("2.65", "1.14")}},
        "loaded": {"Q0": {"k_tran": ("2.74", "-0.02"), "k_rot": ("1.88", "0.01")},
                   "Q1": {"k_tran": ("9.55", "5.52"), "k_rot": ("2.05", "-0.31")},
                   "Q2": {"k_tran": ("16.7", "-7.9"), "k_rot": ("2.50", "1.28")}},
        "wrench": {"Q0": ("1823", "63.54"), "Q1": ("248", "-6045"), "Q2": ("9418", "68376")},
    },
}


def _numbers(tree):
    """``tree`` with each tuple of printed numbers turned into floats."""
    if isinstance(tree, dict):
        return {k: _numbers(v) for k, v in tree.items()}
    return tuple(float(s) for s in tree)


#: the same values as floats
PAPER = _numbers(PAPER_TEXT)
#: the paper's display scalings: k_tran x 1e4 (mm/N), k_rot x 1e7 (rad/(N mm))
SCALE = {"k_tran": TRAN_SCALE, "k_rot": ROT_SCALE}
#: the shipped example robot files of the two robots (the repository's ``examples/`` folder)
EXAMPLE_FILES = {"3-PUU": "orthoglide_3puu.yaml", "3-PRPaR": "orthoglide_3prpar.yaml"}
MODES = ("unloaded", "loaded")


def paper_rounding(text: str) -> float:
    """Half a unit of the last printed digit of a published number (its rounding error); 0 for an
    exact zero (the paper's zeros are the cyclic symmetry's, not rounded values)."""
    if float(text) == 0.0:
        return 0.0
    return 0.5 * 10.0 ** Decimal(text).as_tuple().exponent


def default_examples() -> dict:
    """Paths of the shipped example robot files (the repository's ``examples/`` folder)."""
    here = Path(__file__).resolve()  # src/pkmstiff/paper/tables.py
    for base in (here.parents[3] / "examples", Path.cwd() / "examples"):
        if (base / EXAMPLE_FILES["3-PUU"]).exists() and (base / EXAMPLE_FILES["3-PRPaR"]).exists():
            return {k: base / v for k, v in EXAMPLE_FILES.items()}
    raise PkmstiffError("cannot find the example robot files; pass --puu and --prpar")


def _block_values(C, block):
    """(diagonal mean, off-diagonal mean, 3x3 block) of a compliance, scaled like the paper."""
    b = slice(0, 3) if block == "k_tran" else slice(3, 6)
    M = np.asarray(C)[b, b] * SCALE[block]
    off = M[~np.eye(3, dtype=bool)]
    return float(np.mean(np.diag(M))), float(np.mean(off)), M


def _principal(diag, off):
    """Eigenvalues of a symmetric circulant 3x3 block (a on the diagonal, b off it): along the
    diagonal direction (1, 1, 1) a + 2b, across it (twice) a - b."""
    return diag + 2.0 * off, diag - off

