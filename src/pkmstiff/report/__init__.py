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

The loaded mode (:mod:`.loads`) is a prescribed displacement (default (0.5, 0.5, 0.5, 0, 0, 0)),
with or without gravity, or the direct problem under a wrench and/or gravity (the deflection).

Characteristic points (:func:`choose_points`): given, or the Orthoglide's Q0 = (0, 0, 0),
Q1 = (-73.65, -73.65, -73.65) and Q2 = (126.35, 126.35, 126.35) (length unit of the file) for a
robot of its kind (translational, home point at Q0, reaching them); otherwise points of the
workspace around the home pose (:mod:`.workspace`: the direct kinematics of the actuated joints'
``initial`` values): Q0 there and one point along each world axis the platform moves along,
half-way to the border of the usable region; the page says how and why candidates were dropped.

Every number comes from the library (:meth:`Robot.stiffness`, :meth:`Robot.loaded`); the HTML cells
carry the unrounded value in a ``data-value`` attribute (and a tooltip).

The package, one job a module:

* :mod:`.points` - the characteristic points (:data:`ORTHOGLIDE_POINTS`, :func:`choose_points`);
* :mod:`.workspace` - the default points from the robot's workspace (:func:`.workspace.home_pose`);
* :mod:`.loads` - the loaded mode's load (:class:`LoadCase`) and its statement in the page;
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
from .loads import LoadCase
from .points import (DEFAULT_DISPLACEMENT, ORTHOGLIDE_POINTS, PointChoice, characteristic_points,
                     choose_points)

# module attributes of the former report.py, kept importable from here
from .markup import CSS, ROT_SCALE, ROUNDOFF, TRAN_SCALE  # noqa: F401, E402
from .points import home_point  # noqa: F401, E402

__all__ = [
    "ORTHOGLIDE_POINTS",
    "DEFAULT_DISPLACEMENT",
    "PointAnalysis",
    "RobotAnalysis",
    "characteristic_points",
    "choose_points",
    "PointChoice",
    "LoadCase",
    "analyze_points",
    "build_report",
    "write_report",
    "format_number",
    "map_extent",
]
