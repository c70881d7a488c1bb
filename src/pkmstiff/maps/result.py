"""The map result: :class:`StiffnessMap` (masks, status, statistics, sub-maps, text summary, the
``.npz`` and CSV files it writes) and :func:`index_ratio`.

Every array has the point axis first (N points, flat, in input order). Index values of points where
an index is not defined are NaN in the stored arrays only; every statistic is taken over the valid
points by mask. Arrays may be read-only memory maps of a file (a streamed map, ``load_map(...,
mmap=True)``): everything here reads them block by block (:mod:`pkmstiff.maps.blocks`).
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import PkmstiffError
from .blocks import _block_rows, _blocks, _rows
from .indices import _MATRIX_GROUP, INDEX_INFO, VECTOR_INFO, index_unit
from .npz import _NpzWriter
from .points import _AXES, parse_plane

__all__ = ["StiffnessMap", "IndexStatistics", "index_ratio", "STATUS", "FORMAT"]

#: status codes of :attr:`StiffnessMap.status`, in order of precedence
OK, NOT_EVALUATED, UNREACHABLE, SINGULAR, UNSTABLE, LOADED_FAILED, OUT_OF_LIMITS = range(7)
STATUS = {
    OK: "ok",
    NOT_EVALUATED: "not evaluated",
    UNREACHABLE: "unreachable",
    SINGULAR: "singular",
    UNSTABLE: "loaded unstable",
    LOADED_FAILED: "loaded failed",
    OUT_OF_LIMITS: "out of limits",
}

#: the first word of a map file's metadata (``meta`` of the ``.npz``, first line of the CSV)
FORMAT = "pkmstiff-map/1"


@dataclass(frozen=True)
class IndexStatistics:
    """min / mean / max of one index over the points where it is valid; ``count`` valid points,
    ``argmin`` / ``argmax`` flat point indices (-1 and NaN values when no point is valid)."""

    name: str
    unit: str
    count: int
    min: float
    mean: float
    max: float
    argmin: int
    argmax: int


@dataclass(frozen=True, eq=False)
class StiffnessMap:
    """A stiffness map: results at every point of a point set, in input order.

    Point axis first everywhere (N points, flat; :meth:`grid` reshapes to the grid ``shape``).

    Attributes
    ----------
    points : (N, 3) float64
        Tool points, world frame, robot length unit.
    rotation : (3,) or (N, 3) float64
        Platform orientation(s), rotation vectors in rad (world frame): one for all points or one
        per point.
    shape, kind, axes, axis_names, plane :
        Grid structure, as in :class:`PointSet`.
    evaluated : (N,) bool
        False for points not evaluated (an interrupted run).
    reachable : (N,) bool
        IK found an exact solution of every chain (False where not evaluated).
    singular : (N,) bool
        K has rank < 6 (manipulator singularity); the compliance and the indices are undefined.
    rank : (N,) int8
        Rank of K; -1 where not evaluated or unreachable.
    loaded_converged, stable : (N,) bool or None
        Loaded mode only: the loaded equilibrium was found / is stable (K^F positive definite and
        every chain internally stable).
    out_of_limits : (N,) bool or None
        Robots with joint limits only: the IK reached the point but a joint lies outside its
        limits (:attr:`pkmstiff.posture.Posture.out_of_limits`); such a point is not
        ``reachable`` and has its own status. None for a robot without limits.
    indices : dict {name: (N,) float}
        Scalar indices (:data:`INDEX_INFO`); NaN where the index is not defined (see
        :meth:`valid_mask`).
    vectors : dict {name: (N, 3) or (N, 6) float}
        ``c_tran_max_dir`` (unit vector, sign fixed so that its largest component is positive),
        ``deflection`` (C w: translation, rotation) and ``loaded_displacement`` (as
        :attr:`pkmstiff.loaded.LoadedResult.displacement`); NaN where undefined.
    matrices : dict {name: (N, 6, 6) float}
        The kept 6x6 matrices (:data:`MATRICES`): ``compliance`` (NaN at singular points),
        ``stiffness`` (also at singular points), ``loaded_compliance``, ``loaded_stiffness``;
        NaN where undefined.
    wrench : (6,) float64 or None
        The external wrench (force at the tool point, moment; world frame).
    loaded : bool
    robot_name, robot_source : str
    units : dict
        The robot's units, e.g. ``{"length": "mm", "force": "N"}``.
    elapsed : float
        Seconds of evaluation.
    interrupted : bool
        The run was stopped (KeyboardInterrupt) before every point was evaluated.
    options : dict
        Evaluation options (chunk, dtype, IK and loaded-mode options), for the record.
    """

    points: np.ndarray
    rotation: np.ndarray
    shape: tuple
    kind: str
    axes: tuple
    axis_names: tuple
    plane: tuple | None
    evaluated: np.ndarray
    reachable: np.ndarray
    singular: np.ndarray
    rank: np.ndarray
    indices: dict
    vectors: dict
    matrices: dict
    wrench: np.ndarray | None = None
    loaded: bool = False
    loaded_converged: np.ndarray | None = None
    stable: np.ndarray | None = None
    robot_name: str = ""
    robot_source: str | None = None
    units: dict = field(default_factory=lambda: {"length": "mm", "force": "N"})
    elapsed: float = 0.0
    interrupted: bool = False
    options: dict = field(default_factory=dict)
    out_of_limits: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.points)

    # -- masks --------------------------------------------------------------------------------------
    @property
    def valid(self) -> np.ndarray:
        """(N,) bool: evaluated, reachable and not singular (the unloaded indices are defined)."""
        return self.evaluated & self.reachable & ~self.singular

    @property
    def loaded_valid(self) -> np.ndarray:
        """(N,) bool: :attr:`valid` and a stable loaded equilibrium was found (loaded mode)."""
        if not self.loaded:
            return np.zeros(len(self), dtype=bool)
        return self.valid & self.loaded_converged & self.stable

    @property
    def status(self) -> np.ndarray:
        """(N,) uint8 status code per point (:data:`STATUS`): 0 ok, 1 not evaluated, 2 unreachable,
        3 singular, 4 loaded equilibrium unstable, 5 loaded equilibrium not found, 6 out of the
        joint limits (reached by the IK, but some joint outside its limits)."""
        s = np.zeros(len(self), dtype=np.uint8)
        if self.loaded:
            s[~self.stable] = UNSTABLE
            s[~self.loaded_converged] = LOADED_FAILED
        s[self.singular] = SINGULAR
        s[~self.reachable] = UNREACHABLE
        if self.out_of_limits is not None:
            s[self.out_of_limits & ~self.reachable] = OUT_OF_LIMITS
        s[~self.evaluated] = NOT_EVALUATED
        return s

    def counts(self) -> dict:
        """Number of points per status name (:data:`STATUS`); ``"out of limits"`` only for a map
        of a robot with joint limits (:attr:`out_of_limits` not None)."""
        s = self.status
        return {name: int(np.sum(s == code)) for code, name in STATUS.items()
                if code != OUT_OF_LIMITS or self.out_of_limits is not None}

    def _group_mask(self, group: str) -> np.ndarray:
        if group in ("unloaded", "wrench"):
            return self.valid
        if group == "loaded":
            return self.loaded_valid
        if group == "reachable":
            return self.evaluated & self.reachable
        if group == "loaded_converged":
            return self.valid & self.loaded_converged
        raise KeyError(group)

    def valid_mask(self, name: str) -> np.ndarray:
        """(N,) bool: where index (or vector, or matrix) ``name`` is defined and finite."""
        if name in self.indices:
            a, group = self.indices[name], INDEX_INFO[name][0]
        elif name in self.vectors:
            a, group = self.vectors[name], VECTOR_INFO[name][0]
        elif name in self.matrices:
            a, group = self.matrices[name], _MATRIX_GROUP[name]
        else:
            raise PkmstiffError(f"no index named {name!r} in this map; indices: "
                                f"{', '.join(self.indices)}")
        mask = self._group_mask(group)
        axes = tuple(range(1, a.ndim))
        for s in _blocks(len(a), _block_rows(a)):        # blockwise: a may be a file's mapping
            mask[s] &= np.isfinite(_rows(a, s)).all(axis=axes)
        return mask

    # -- access -------------------------------------------------------------------------------------
    def unit(self, name: str) -> str:
        """Unit of an index, e.g. ``"mm/N"``."""
        return index_unit(name, self.units)

    def index(self, name: str) -> np.ndarray:
        """(N,) values of an index (NaN where undefined)."""
        if name not in self.indices:
            raise PkmstiffError(f"no index named {name!r} in this map; indices: "
                                f"{', '.join(self.indices)}")
        return self.indices[name]

    def grid(self, name: str, masked: bool = True):
        """An index reshaped to the grid ``shape``; a masked array (invalid points masked) unless
        ``masked=False``."""
        values = self.index(name).reshape(self.shape)
        if not masked:
            return values
        return np.ma.MaskedArray(values, mask=~self.valid_mask(name).reshape(self.shape))

    def statistics(self, names=None) -> dict:
        """{name: :class:`IndexStatistics`} over the valid points of each index (float64 sums).

        Computed in blocks of 2^20 points (float64; 2^21 for float32), so that a map memory-mapped
        from a file is read piecewise; the mean is the sum of the blocks' float64 sums (for at most
        one block exactly ``values.mean()``)."""
        out = {}
        for name in (self.indices if names is None else names):
            v = self.index(name)
            group = self._group_mask(INDEX_INFO[name][0])
            count, total = 0, 0.0
            lo = hi = None                                 # (value, flat index)
            for s in _blocks(len(v), _block_rows(v)):
                block = _rows(v, s)
                idx = np.nonzero(group[s] & np.isfinite(block))[0]
                if not len(idx):
                    continue
                vals = block[idx].astype(np.float64)
                count, total = count + len(idx), total + vals.sum()
                i, j = int(np.argmin(vals)), int(np.argmax(vals))
                if lo is None or vals[i] < lo[0]:          # strict: the first minimum wins
                    lo = (float(vals[i]), s.start + int(idx[i]))
                if hi is None or vals[j] > hi[0]:
                    hi = (float(vals[j]), s.start + int(idx[j]))
            unit = self.unit(name)
            if not count:
                out[name] = IndexStatistics(name, unit, 0, math.nan, math.nan, math.nan, -1, -1)
                continue
            out[name] = IndexStatistics(name, unit, count, lo[0], float(total / count), hi[0],
                                        lo[1], hi[1])
        return out

    def nearest(self, point, valid_only: bool = True) -> int:
        """Flat index of the map point nearest to ``point`` (3,), among valid points by default."""
        p = np.asarray(point, dtype=float).reshape(3)
        d = np.empty(len(self))
        for s in _blocks(len(self), _block_rows(self.points)):
            d[s] = np.linalg.norm(_rows(self.points, s) - p, axis=1)
        if valid_only:
            if not self.valid.any():
                raise PkmstiffError("the map has no valid point")
            d = np.where(self.valid, d, np.inf)
        return int(np.argmin(d))

    # -- sub-maps -----------------------------------------------------------------------------------
    def subset(self, idx, *, shape=None, kind="points", axes=(), axis_names=(), plane=None):
        """A map of the points ``idx`` (flat indices or a boolean mask), unstructured by default."""
        idx = np.asarray(idx)
        if idx.dtype == bool:
            idx = np.nonzero(idx)[0]
        take = (lambda a: None if a is None else a[idx])
        rot = self.rotation if self.rotation.ndim == 1 else self.rotation[idx]
        return dataclasses.replace(
            self, points=self.points[idx], rotation=rot,
            shape=tuple(shape) if shape is not None else (len(idx),), kind=kind, axes=tuple(axes),
            axis_names=tuple(axis_names), plane=plane,
            evaluated=take(self.evaluated), reachable=take(self.reachable),
            singular=take(self.singular), rank=take(self.rank),
            loaded_converged=take(self.loaded_converged), stable=take(self.stable),
            out_of_limits=take(self.out_of_limits),
            indices={k: v[idx] for k, v in self.indices.items()},
            vectors={k: v[idx] for k, v in self.vectors.items()},
            matrices={k: v[idx] for k, v in self.matrices.items()})

    def slice_plane(self, plane=None) -> "StiffnessMap":
        """The plane layer of a box map nearest to ``plane`` (``"z=0"``; default: the middle layer
        normal to z), as a plane map; a plane map is returned as it is."""
        if self.kind == "plane" and plane is None:
            return self
        if self.kind != "box":
            raise PkmstiffError(f"a plane can be cut only from a box grid; this map is a {self.kind}")
        axis, value = parse_plane(plane) if plane is not None else ("z", None)
        k = _AXES.index(axis)
        coords = self.axes[k]
        layer = len(coords) // 2 if value is None else int(np.argmin(np.abs(coords - value)))
        flat = np.arange(len(self)).reshape(self.shape)
        idx = np.take(flat, layer, axis=k)
        keep = [i for i in range(3) if i != k]
        return self.subset(idx.ravel(), shape=idx.shape, kind="plane",
                           axes=[self.axes[i] for i in keep],
                           axis_names=[_AXES[i] for i in keep], plane=(axis, float(coords[layer])))

    # -- reports ------------------------------------------------------------------------------------
    def describe(self) -> str:
        """One line: the point set."""
        if self.kind == "box":
            rng = ", ".join(f"{a}: {ax[0]:g}..{ax[-1]:g}" for a, ax in zip(self.axis_names,
                                                                           self.axes))
            return f"{' x '.join(map(str, self.shape))} box grid ({rng}) {self.units['length']}"
        if self.kind == "plane":
            rng = ", ".join(f"{a}: {ax[0]:g}..{ax[-1]:g}" for a, ax in zip(self.axis_names,
                                                                           self.axes))
            return (f"{' x '.join(map(str, self.shape))} grid on the plane {self.plane[0]} = "
                    f"{self.plane[1]:g} ({rng}) {self.units['length']}")
        return f"{len(self)} points"

    def summary(self) -> str:
        """A text table: the point set, status counts, and min / mean / max of every index over its
        valid points."""
        lines = [f"{self.robot_name}: {self.describe()}, {self.elapsed:.3g} s"]
        if self.rotation.ndim == 1:
            lines[0] += f", rotation ({', '.join(f'{v:g}' for v in self.rotation)}) rad"
        if self.wrench is not None:
            L, F = self.units["length"], self.units["force"]
            lines.append(f"  wrench F = ({', '.join(f'{v:g}' for v in self.wrench[:3])}) {F}, "
                         f"M = ({', '.join(f'{v:g}' for v in self.wrench[3:])}) {F} {L}"
                         + (" (linear and loaded)" if self.loaded else " (linear)"))
        c = self.counts()
        parts = [f"{len(self)} points", f"{c['ok']} valid", f"{c['unreachable']} unreachable",
                 f"{c['singular']} singular"]
        if "out of limits" in c:
            parts.insert(3, f"{c['out of limits']} out of limits")
        if self.loaded:
            parts += [f"{c['loaded unstable']} loaded unstable",
                      f"{c['loaded failed']} loaded failed"]
        if c["not evaluated"]:
            parts.append(f"{c['not evaluated']} not evaluated (interrupted)")
        lines.append("  " + ", ".join(parts))
        stats = self.statistics()
        w = max([5] + [len(n) for n in stats])
        wu = max([4] + [len(s.unit) for s in stats.values()])
        lines.append(f"  {'index':{w}s}  {'unit':{wu}s}  {'valid':>8s}  {'min':>11s}  "
                     f"{'mean':>11s}  {'max':>11s}")
        for s in stats.values():
            lines.append(f"  {s.name:{w}s}  {s.unit:{wu}s}  {s.count:8d}  {s.min:11.4g}  "
                         f"{s.mean:11.4g}  {s.max:11.4g}")
        return "\n".join(lines)

    # -- files --------------------------------------------------------------------------------------
    def _meta(self) -> dict:
        return {
            "format": FORMAT,
            "robot": self.robot_name,
            "source": self.robot_source,
            "units": dict(self.units),
            "shape": list(self.shape),
            "kind": self.kind,
            "axes": [np.asarray(a).tolist() for a in self.axes],
            "axis_names": list(self.axis_names),
            "plane": None if self.plane is None else [self.plane[0], float(self.plane[1])],
            "rotation": self.rotation.tolist() if self.rotation.ndim == 1 else None,
            "wrench": None if self.wrench is None else self.wrench.tolist(),
            "loaded": bool(self.loaded),
            "elapsed": float(self.elapsed),
            "interrupted": bool(self.interrupted),
            "options": self.options,
            "indices": list(self.indices),
            "vectors": list(self.vectors),
            "matrices": list(self.matrices),
            "index_units": {k: self.unit(k) for k in self.indices},
        }

    def _arrays(self) -> dict:
        """The members of the ``.npz`` file, in their order."""
        arrays = {"points": self.points, "rotation": self.rotation, "evaluated": self.evaluated,
                  "reachable": self.reachable, "singular": self.singular, "rank": self.rank,
                  "meta": np.array(json.dumps(self._meta()))}
        if self.loaded:
            arrays["loaded_converged"] = self.loaded_converged
            arrays["stable"] = self.stable
        if self.out_of_limits is not None:
            arrays["out_of_limits"] = self.out_of_limits
        arrays.update({f"index/{k}": v for k, v in self.indices.items()})
        arrays.update({f"vector/{k}": v for k, v in self.vectors.items()})
        arrays.update({f"matrix/{k}": v for k, v in self.matrices.items()})
        return arrays

    def save(self, path) -> Path:
        """Write the map to a ``.npz`` file (numpy, no pickles, uncompressed): arrays ``points``,
        ``rotation``, the masks, ``rank``, ``index/<name>``, ``vector/<name>``, ``matrix/<name>``,
        and ``meta`` (a JSON string). Read it back with :func:`load_map`.

        A map whose arrays are memory-mapped from a file (a streamed map, ``load_map(...,
        mmap=True)``) is copied block by block, through a temporary file renamed onto ``path`` at
        the end, so that saving it (even onto the file it is mapped from) needs no more memory
        than a block."""
        path = Path(path)
        arrays = self._arrays()
        if any(isinstance(a, np.memmap) for a in arrays.values()):
            writer = _NpzWriter(path)
            try:
                for name, a in arrays.items():
                    writer.add(name, a)
                return writer.close()
            except BaseException:
                writer.abort()
                raise
        with open(path, "wb") as fh:
            np.savez(fh, **arrays)
        return path

    def _csv_columns(self, matrices: bool):
        """[(header, unit, getter(s, rows) -> column values, kind)] with kind 'f', 'i', 'p';
        ``rows(a)`` gives the rows ``s`` of array ``a`` (read once per block)."""
        L, F = self.units["length"], self.units["force"]
        cols = [("point", "", lambda s, rows: np.arange(s.start, s.stop), "i")]
        cols += [(a, L, (lambda s, rows, k=k: rows(self.points)[:, k]), "p")
                 for k, a in enumerate(_AXES)]
        if self.rotation.ndim == 2:
            cols += [(a, "rad", (lambda s, rows, k=k: rows(self.rotation)[:, k]), "p")
                     for k, a in enumerate(("rx", "ry", "rz"))]
        status = None

        def get_status(s, rows):
            nonlocal status
            if status is None:
                status = self.status
            return status[s]

        cols.append(("status", "", get_status, "i"))
        masks = ["evaluated", "reachable", "singular"] + (["loaded_converged", "stable"]
                                                          if self.loaded else []) + (
            ["out_of_limits"] if self.out_of_limits is not None else [])
        cols += [(m, "", (lambda s, rows, m=m: getattr(self, m)[s]), "i") for m in masks]
        cols.append(("rank", "", lambda s, rows: self.rank[s], "i"))
        cols += [(k, self.unit(k), (lambda s, rows, k=k: rows(self.indices[k])), "f")
                 for k in self.indices]
        for k, v in self.vectors.items():
            _, comps, units = VECTOR_INFO[k]
            cols += [(f"{k}_{c}", u.format(L=L, F=F),
                      (lambda s, rows, k=k, j=j: rows(self.vectors[k])[:, j]), "f")
                     for j, (c, u) in enumerate(zip(comps, units))]
        if matrices:
            for k in self.matrices:
                cols += [(f"{k}_{i + 1}{j + 1}", "", (lambda s, rows, k=k, i=i, j=j:
                                                       rows(self.matrices[k])[:, i, j]), "f")
                         for i in range(6) for j in range(6)]
        return cols

    def to_csv(self, path, *, matrices: bool = False, block: int = 65536) -> Path:
        """Write one row per point to a CSV file.

        The first line is a comment ``# pkmstiff-map/1 {json metadata}`` (read CSVs with
        ``comment="#"``: ``pandas.read_csv(path, comment="#")``), the second the header, each column
        with its unit in brackets, e.g. ``c_tx [mm/N]``. Columns: ``point`` (flat index), ``x y z``
        (and ``rx ry rz`` for per-point rotations), ``status`` (code, :data:`STATUS`), the masks as
        0/1, ``rank``, the indices, the vectors' components, and, with ``matrices=True``, the kept
        6x6 matrices row by row (``compliance_11 ... compliance_66``). Undefined values are ``nan``.
        Floats are written with enough digits to read back exactly. Rows are written ``block`` at
        a time, reading each array's block once (from the file, for a memory-mapped map), so the
        memory needed does not grow with the number of points.
        """
        path = Path(path)
        cols = self._csv_columns(matrices)
        float32 = self.options.get("dtype") == "float32"
        ffmt = "%.9g" if float32 else "%.17g"
        fmts = {"i": "%d", "p": "%.17g", "f": ffmt}
        header = ",".join(f"{n} [{u}]" if u else n for n, u, _, _ in cols)
        meta = self._meta()
        meta["csv_matrices"] = bool(matrices)
        with open(path, "w", newline="") as fh:
            fh.write(f"# {FORMAT} {json.dumps(meta)}\n{header}\n")
            fmt = ",".join(fmts[k] for *_, k in cols)
            for s in _blocks(len(self), max(1, int(block))):
                cache = {}

                def rows(a, s=s, cache=cache):
                    if id(a) not in cache:
                        cache[id(a)] = _rows(a, s)
                    return cache[id(a)]

                data = np.column_stack([np.asarray(g(s, rows), dtype=np.float64)
                                        for _, _, g, _ in cols])
                np.savetxt(fh, data, fmt=fmt, delimiter=",")
        return path



def index_ratio(a: StiffnessMap, b: StiffnessMap, name: str) -> np.ndarray:
    """(N,) ratio a / b of an index of two maps over the same points; NaN where either is invalid."""
    if a.points.shape != b.points.shape or not all(
            np.array_equal(_rows(a.points, s), _rows(b.points, s))
            for s in _blocks(len(a), _block_rows(a.points))):
        raise PkmstiffError("the two maps are not over the same points")
    ia, ib = a.index(name), b.index(name)
    valid = a.valid_mask(name) & b.valid_mask(name)
    out = np.full(len(a), np.nan)
    for s in _blocks(len(a), _block_rows(ia)):
        va, vb = _rows(ia, s).astype(np.float64), _rows(ib, s).astype(np.float64)
        m = valid[s] & (vb != 0)
        out[s][m] = va[m] / vb[m]
    return out

