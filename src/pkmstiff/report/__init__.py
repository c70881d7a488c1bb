"""A self-contained HTML stiffness report of one robot, or a side-by-side comparison of two.

:func:`build_report` (and :func:`write_report`, used by ``pkmstiff report``) produces one HTML page
that needs no network to be viewed: CSS inline, figures embedded as base64 PNG images, no scripts,
no external fonts. It contains

1. the model summary of each robot: chains, elements, virtual springs (stiffness in the file's units),
   units and source file;
2. the compliance tables at characteristic points in the layout of the paper's Tables 1-2:
   ``k_tran x 1e4`` (length/force) and ``k_rot x 1e7`` (rad/(force length)), the translational and
   rotational 3x3 blocks of the compliance C = K^-1, unloaded and loaded (prescribed platform
   displacement, default (0.5, 0.5, 0.5, 0, 0, 0)), with the loaded-vs-unloaded change;
3. the wrenches of the loaded mode (the paper's Table 3): F and M at every point;
4. for two robots, their ratios at every point (the paper's "parallelograms raise the rotational
   stiffness about tenfold");
5. figures: the compliance diagonals at the points, workspace colour maps on a plane through the
   first point and compliance ellipsoids (from :mod:`pkmstiff.maps` and :mod:`pkmstiff.plots`),
   and, for two robots, comparison figures.

Characteristic points (:func:`characteristic_points`): by default the Orthoglide's Q0 = (0, 0, 0),
Q1 = (-73.65, -73.65, -73.65) and Q2 = (126.35, 126.35, 126.35) (length unit of the file) when every
robot reaches them at a non-singular posture; otherwise points found in the workspace: Q0 at the
origin or the robot's home point (forward kinematics of the elements' ``initial`` values), Q1 and
Q2 half-way to the workspace border along the diagonal -(1, 1, 1) and +(1, 1, 1) from Q0.

Every number comes from the library (:meth:`Robot.stiffness`, :meth:`Robot.loaded`); the HTML cells
carry the unrounded value in a ``data-value`` attribute (and a tooltip).

The package, one job a module:

* :mod:`.points` - the characteristic points (:data:`ORTHOGLIDE_POINTS`, :func:`characteristic_points`);
* :mod:`.analysis` - the numbers at the points (:func:`analyze_points`);
* :mod:`.markup` - numbers as printed (:func:`format_number`, the paper's scalings), HTML primitives
  and the style sheet;
* :mod:`.models` - the model summaries; :mod:`.tables` - the compliance, wrench and ratio tables;
* :mod:`.figures` - embedded PNG figures: diagonals, workspace maps (:func:`map_extent`), ellipsoids;
* :mod:`.page` - the page itself (:func:`build_report`, :func:`write_report`).
"""

from __future__ import annotations

from .analysis import PointAnalysis, RobotAnalysis, analyze_points
from .figures import map_extent
from .markup import format_number
from .page import build_report, write_report
from .points import DEFAULT_DISPLACEMENT, ORTHOGLIDE_POINTS, characteristic_points

# module attributes of the former report.py, kept importable from here
from .markup import CSS, ROT_SCALE, ROUNDOFF, TRAN_SCALE  # noqa: F401, E402
from .points import home_point  # noqa: F401, E402

__all__ = [
    "ORTHOGLIDE_POINTS",
    "DEFAULT_DISPLACEMENT",
    "PointAnalysis",
    "RobotAnalysis",
    "characteristic_points",
    "analyze_points",
    "build_report",
    "write_report",
    "format_number",
    "map_extent",
]
