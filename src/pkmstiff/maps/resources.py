"""What a map costs before it is computed: bytes kept per point, working memory per point of a
chunk, the memory and disk of a whole map, and the refusal of what would not fit.

:func:`check_map_resources` is called by :func:`stiffness_map` before anything is allocated, and by
the commands (``pkmstiff map``, ``pkmstiff report``) before any work.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np

from .._util.checks import available_memory, format_bytes
from ..errors import ResourceLimitError
from .blocks import _BLOCK_BYTES
from .indices import VECTOR_INFO, index_names
from .points import MAX_POINTS

__all__ = ["DEFAULT_CHUNK", "storage_per_point", "work_per_point", "map_resources",
           "check_map_resources"]

#: points evaluated at once by default (working memory about 7 kB per point for the 3-PUU: 28 MB;
#: each chunk costs about 1 ms of Python around the kernels, 0.25 us per point at this size, and
#: 4096 points measured 10-20 % faster than 1024 in maps of the 3-PUU: benchmarks/README.md)
DEFAULT_CHUNK = 4096


def storage_per_point(*, wrench: bool = False, loaded: bool = False,
                      matrices=("compliance", "stiffness"), dtype="float64",
                      per_point_rotation: bool = False, extra_indices=()) -> int:
    """Bytes a :class:`StiffnessMap` keeps per point (points, masks, rank, indices, vectors and
    matrices), for the options of :func:`stiffness_map`; the evaluation itself needs in addition a
    working memory proportional to ``chunk`` (not to the number of points)."""
    item = np.dtype(dtype).itemsize
    names, vectors = index_names(np.zeros(6) if (wrench or loaded) else None, loaded,
                                  tuple(extra_indices))
    n = 24 + (24 if per_point_rotation else 0) + 3 + 1 + (2 if loaded else 0)
    n += item * (len(names) + sum(len(VECTOR_INFO[k][1]) for k in vectors) + 36 * len(matrices))
    return int(n)


def work_per_point(robot=None, *, loaded: bool = False) -> int:
    """Working memory of a map's evaluation per point of a chunk, bytes (an upper estimate).

    ``1 kB x (8 + the robot's passive and spring variables)``, four times that in loaded mode:
    measured with ``tracemalloc`` (numpy backend, chunks of 64 and 256) the four shipped examples
    need 7.7-17 kB unloaded and 19-58 kB loaded per point (variables 24-54), the formula gives
    33-63 kB and 130-250 kB, so it bounds them with a margin of 2-8x for robots unlike those.
    Without a robot, 64 variables are assumed.
    """
    n_vars = 64 if robot is None else sum(int(c.n_vars) for c in robot.chains)
    return 1024 * (8 + n_vars) * (4 if loaded else 1)


def map_resources(n_points: int, *, robot=None, chunk: int = DEFAULT_CHUNK, wrench: bool = False,
                  loaded: bool = False, matrices=("compliance", "stiffness"), dtype="float64",
                  per_point_rotation: bool = False, extra_indices=(), out: bool = False,
                  points_allocated: bool = True, copies: int = 1, workers: int = 1) -> dict:
    """Memory and disk a :func:`stiffness_map` of ``n_points`` points needs, bytes.

    Returns ``{"memory": ..., "disk": ..., "results": ..., "work": ...}``: without ``out`` the
    memory is the kept results (``n_points * storage_per_point(...)``) plus the working memory of
    one chunk (:func:`work_per_point` x min(chunk, n_points)); with ``out`` (streamed) it is the
    chunk's work, the masks (4 B per point, 6 loaded), an 8 MiB block buffer and, if not yet
    allocated (``points_allocated=False``), the points (24 B per point, 48 with per-point
    rotations), and ``disk`` is the whole file (about ``n_points * storage_per_point(...)``).
    ``copies`` maps over the same points (``pkmstiff map --compare``) multiply the results, the
    masks and the disk, not the points.
    """
    n = int(n_points)
    per = storage_per_point(wrench=wrench, loaded=loaded, matrices=matrices, dtype=dtype,
                            per_point_rotation=per_point_rotation, extra_indices=extra_indices)
    point_bytes = 24 + (24 if per_point_rotation else 0)
    in_flight = 1 if int(workers) <= 1 else int(workers) + 1
    work = work_per_point(robot, loaded=loaded) * min(int(chunk), max(n, 1)) * in_flight
    results = n * per * copies
    if out:
        memory = work + n * (6 if loaded else 4) * copies + _BLOCK_BYTES
        if not points_allocated:
            memory += n * point_bytes
        disk = results + copies * (1 << 20)
    else:
        memory = work + results - n * point_bytes * (copies if points_allocated else copies - 1)
        disk = 0
    return {"memory": int(memory), "disk": int(disk), "results": int(results), "work": int(work)}


def check_map_resources(n_points: int, *, out=None, what: str = "the map", **options) -> dict:
    """:func:`map_resources`, refused with a :class:`~pkmstiff.errors.ResourceLimitError` when the
    memory exceeds what is available (:func:`pkmstiff._util.checks.available_memory`) or, with ``out``
    (a path), the file exceeds the free space of its directory, or the point count exceeds
    :data:`MAX_POINTS`. The message gives the estimates and how to make the map smaller."""
    n = int(n_points)
    if n > MAX_POINTS:
        raise ResourceLimitError(f"{what} has {n:.3g} points, more than a map can index "
                                 f"({MAX_POINTS:.3g}); use fewer points", estimate=n)
    need = map_resources(n, out=out is not None, **options)
    free = available_memory()
    if free is not None and need["memory"] > free:
        chunk = min(int(options.get("chunk", DEFAULT_CHUNK)), max(n, 1))
        how = ["use fewer points"]
        if out is None:
            how += ["stream it to disk (out='map.npz', pkmstiff map -o OUT.npz)",
                    "keep fewer matrices (matrices=(), --store indices)",
                    "store float32 (--float32)"]
        if need["work"] > free / 4:
            how.append("evaluate fewer points at once (chunk, --chunk"
                       + (", or fewer workers, --workers)" if options.get("workers", 1) > 1
                          else ")"))
        kept = (f"results {format_bytes(need['results'])}" if out is None else
                f"positions and masks {format_bytes(need['memory'] - need['work'])}")
        raise ResourceLimitError(
            f"{what} of {n:,} points needs about {format_bytes(need['memory'])} of memory ({kept}, "
            f"working memory {format_bytes(need['work'])} for chunks of {chunk:,} points"
            + (f", {options['workers'] + 1} at a time" if options.get("workers", 1) > 1 else "")
            + ") and "
            f"{format_bytes(free)} is available: "
            + (how[0] if len(how) == 1 else ", ".join(how[:-1]) + " or " + how[-1]),
            estimate=need["memory"])
    if out is not None:
        folder = Path(out).parent
        try:
            disk_free = shutil.disk_usage(folder if str(folder) else ".").free
        except OSError:
            disk_free = None              # a missing folder is reported by the writer
        if disk_free is not None and need["disk"] > disk_free:
            raise ResourceLimitError(
                f"cannot write map {out}: {what} of {n:,} points needs {need['disk'] / 1e9:.3g} GB "
                f"and {folder.resolve()} has {disk_free / 1e9:.3g} GB free; use fewer points, "
                "keep fewer matrices "
                "(matrices=(), --store indices), store float32 (--float32), or write elsewhere",
                estimate=need["disk"])
    return need
