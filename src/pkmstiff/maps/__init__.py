"""Workspace stiffness maps: the stiffness model evaluated at many platform poses, chunk by chunk.

A map is built in two steps: a *point set* (:func:`box_grid`, :func:`plane_grid`, :func:`load_points`,
or any ``(..., 3)`` array of tool-point positions), then :func:`stiffness_map`, which at every point

1. solves the inverse kinematics (:func:`pkmstiff.posture.solve_posture` with
   ``on_unreachable="mark"``): points no chain configuration reaches are marked *unreachable*;
2. computes the unloaded Cartesian stiffness K and compliance C = K^-1
   (:func:`pkmstiff.stiffness.manipulator_stiffness`): points where K is singular (rank < 6) are
   marked *singular*;
3. derives scalar indices (compliance along the axes, worst deflection direction, smallest
   translational stiffness eigenvalue and its condition number, ...), and, for a given external
   wrench, the linear deflection C w and optionally (``loaded=True``) the loaded equilibrium
   displacement (:func:`pkmstiff.loaded.solve_loaded`): points whose loaded equilibrium is unstable or
   was not found are marked too.

Nothing is dropped: the :class:`StiffnessMap` keeps one entry per input point, in input order, with
boolean masks and a status code per point. Index values of points where an index is not defined
are NaN *in the stored arrays only*; every statistic (:meth:`StiffnessMap.statistics`) is taken over
the valid points by mask, so invalid points never poison a min/mean/max.

Out of core: with ``out="map.npz"`` the results are streamed to the file chunk by chunk as they
are computed (memory: the chunk's working set and a few bytes per point of masks, whatever is
stored); the file equals what :meth:`StiffnessMap.save` writes for the in-memory map, and the map
returned reads it (read-only memory-mapped arrays; statistics, summaries, CSV export and saving
go through it block by block). :func:`load_map` with ``mmap=True`` reopens such a file the same way.

Frames and units: positions, twists and wrenches are in the world frame at the tool point, in the
robot file's units (``robot.units``, e.g. mm and N); rotations are rotation vectors in rad.
Index definitions and units: :data:`INDEX_INFO` and ``docs/maps.md``.

The package, one job per module:

* :mod:`~pkmstiff.maps.points` -- point sets (grids, the plane grammar) and the one
  points-file reader;
* :mod:`~pkmstiff.maps.indices` -- the index, vector and matrix tables; index values from C, K;
* :mod:`~pkmstiff.maps.evaluate` -- one chunk of points through IK, stiffness, loaded mode;
* :mod:`~pkmstiff.maps.run` -- :func:`stiffness_map`: options, allocation, chunks, interrupts;
* :mod:`~pkmstiff.maps.storage` -- where a run's results go: memory, or a streamed ``.npz``;
* :mod:`~pkmstiff.maps.result` -- :class:`StiffnessMap`: masks, statistics, summaries, files;
* :mod:`~pkmstiff.maps.mapfile` -- :func:`load_map`;
* :mod:`~pkmstiff.maps.resources` -- memory and disk estimates, checked before allocating;
* :mod:`~pkmstiff.maps.npz` -- the zip64 ``.npz`` writer built in place, and its mapped reader;
* :mod:`~pkmstiff.maps.blocks` -- block-wise reading of (possibly memory-mapped) arrays.
"""

from __future__ import annotations

# tests patch ``pkmstiff.maps.shutil.disk_usage`` (the disk-space checks of resources and storage)
import shutil  # noqa: F401

from .._util.progress import ProgressBar
from .indices import (INDEX_INFO, MATRICES, OPTIONAL_INDICES, VECTOR_INFO,  # noqa: F401
                      index_names, index_unit)
from .mapfile import load_map
from .points import (MAX_POINTS, PointSet, check_point_count, _counts,  # noqa: F401
                     as_point_set, box_grid, load_points, parse_plane, plane_grid)
from .resources import (DEFAULT_CHUNK, check_map_resources, map_resources,  # noqa: F401
                        storage_per_point, work_per_point)
from .result import (FORMAT, LOADED_FAILED, NOT_EVALUATED, OK, OUT_OF_LIMITS,  # noqa: F401
                     SINGULAR, STATUS, UNREACHABLE, UNSTABLE, IndexStatistics, StiffnessMap,
                     index_ratio)
from .run import stiffness_map

__all__ = [
    "PointSet",
    "box_grid",
    "plane_grid",
    "parse_plane",
    "load_points",
    "as_point_set",
    "stiffness_map",
    "StiffnessMap",
    "IndexStatistics",
    "ProgressBar",
    "load_map",
    "index_ratio",
    "index_unit",
    "storage_per_point",
    "map_resources",
    "check_map_resources",
    "work_per_point",
    "MAX_POINTS",
    "INDEX_INFO",
    "OPTIONAL_INDICES",
    "STATUS",
    "MATRICES",
    "DEFAULT_CHUNK",
]
