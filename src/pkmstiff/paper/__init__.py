"""The paper's application examples (section 5, Tables 1-3), recomputed with the library.

Two parts:

* :func:`reproduce` evaluates the shipped 3-PUU and 3-PRPaR Orthoglide examples at the paper's points
  Q0, Q1, Q2, unloaded and loaded with delta_t = (0.5, 0.5, 0.5, 0, 0, 0), and sets the results beside
  the published values (:func:`format_report`, :func:`comparison_json`). Every computed number comes
  from the library (``Robot.stiffness``, ``Robot.loaded``); the published numbers are data for
  comparison only. It also checks the paper's two conclusions numerically (the parallelograms raise
  the rotational stiffness roughly tenfold; loading changes some compliance elements by tens of
  percent, more for the 3-PUU) and runs two diagnostics that explain the deviations (the wrench at
  Q2 with the displacement scaled to the paper's force; the principal compliances along and across
  the loading direction).
* :func:`identify_paper` re-identifies the examples' unknown physical parameters from the paper's
  **unloaded** compliance blocks only (Table 1 and Table 2, unloaded rows), jointly for both robots
  (the actuators, feet, leg length and platform are shared; the 3-PRPaR's bars have half the 3-PUU
  limb's cross-section area) by one :func:`pkmstiff.identify.identify` over both robots
  (``targets=``) and, per robot, the same ``identify`` on that robot alone
  (:attr:`PaperFit.per_robot`).

Run ``pkmstiff paper`` (``--identify`` for the fit).

The package, one job a module: :mod:`.tables` (the published numbers, the points and the loading,
defined once in :mod:`pkmstiff.report`), :mod:`.mirror` (the other hand), :mod:`.reproduce` (Tables
1-3 recomputed), :mod:`.render` (text and JSON of the comparison), :mod:`.parameters` (what the
identification fits, and what it holds fixed), :mod:`.fit` (the identification) and
:mod:`.fitresult` (its result).
"""

from __future__ import annotations

from .fit import identify_paper, paper_measurements
from .fitresult import PaperFit
from .mirror import mirror_robot_dict
from .parameters import (FIT_PARAMETERS, FIT_START, FIXED_PARAMETERS, FOOT_OFFSET,
                         OPTIONAL_PARAMETERS, FitParameter)
from .render import comparison_json, format_report
from .reproduce import PaperComparison, reproduce
from .tables import (DISPLACEMENT, PAPER, PAPER_TEXT, POINTS, SCALE, default_examples,
                     paper_rounding)

# module attributes of the former paper.py, kept importable from here
from .tables import DIAGONAL, EXAMPLE_FILES, MODES  # noqa: F401, E402

__all__ = ["PAPER", "PAPER_TEXT", "POINTS", "DISPLACEMENT", "SCALE", "reproduce", "format_report",
           "comparison_json", "PaperComparison", "default_examples", "paper_measurements",
           "FitParameter", "FIT_PARAMETERS", "OPTIONAL_PARAMETERS", "FOOT_OFFSET", "FIT_START",
           "FIXED_PARAMETERS", "identify_paper", "PaperFit", "paper_rounding", "mirror_robot_dict"]
