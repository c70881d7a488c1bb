"""Reading map files back: :func:`load_map` for the ``pkmstiff-map/1`` files that
:meth:`StiffnessMap.save`, :meth:`StiffnessMap.to_csv` and ``stiffness_map(..., out=...)`` write.
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np

from ..errors import PkmstiffError
from .indices import VECTOR_INFO
from .npz import _map_npz
from .points import _AXES
from .result import FORMAT, StiffnessMap

__all__ = ["load_map"]


def load_map(path, *, mmap: bool = False) -> StiffnessMap:
    """Read a map written by :meth:`StiffnessMap.save` or ``stiffness_map(..., out=path)``
    (``.npz``) or by :meth:`StiffnessMap.to_csv` (``.csv``; matrices only if it was written with
    ``matrices=True``).

    With ``mmap=True`` (``.npz`` only) the arrays with a point axis (points, per-point rotations,
    indices, vectors, matrices) are :class:`numpy.memmap` read-only views of the file instead of
    being read into memory; the masks and ``rank`` (a few bytes per point) are read. Statistics,
    summaries, CSV export and :meth:`StiffnessMap.save` then read the file in blocks, so a map far
    larger than the memory can be summarized and converted. The file must stay in place while the
    map is used (replacing it, e.g. by saving a map onto it, is safe: the old data stay mapped)."""
    path = Path(path)
    if not path.exists():
        raise PkmstiffError(f"{path}: map file not found")
    try:
        if path.suffix.lower() == ".npz":
            return _load_npz(path, mmap=mmap)
        if mmap:
            raise PkmstiffError(f"{path}: mmap=True needs a .npz map")
        return _load_csv(path)
    except PkmstiffError:
        raise
    except (ValueError, KeyError, OSError, json.JSONDecodeError, zipfile.BadZipFile) as exc:
        raise PkmstiffError(f"{path}: not a readable pkmstiff map: {exc}") from None


def _from_meta(meta, points, rotation, masks, rank, indices, vectors, matrices) -> StiffnessMap:
    """The map from a file's metadata (the JSON of :meth:`StiffnessMap._meta`) and its arrays."""
    if meta.get("format") != FORMAT:
        raise PkmstiffError(f"unknown map format {meta.get('format')!r} (expected {FORMAT})")
    loaded = bool(meta["loaded"])
    return StiffnessMap(
        points=points, rotation=rotation, shape=tuple(meta["shape"]), kind=meta["kind"],
        axes=tuple(np.array(a, dtype=float) for a in meta["axes"]),
        axis_names=tuple(meta["axis_names"]),
        plane=None if meta["plane"] is None else (meta["plane"][0], float(meta["plane"][1])),
        evaluated=masks["evaluated"], reachable=masks["reachable"], singular=masks["singular"],
        rank=rank, indices=indices, vectors=vectors, matrices=matrices,
        wrench=None if meta["wrench"] is None else np.array(meta["wrench"], dtype=float),
        loaded=loaded, loaded_converged=masks.get("loaded_converged"), stable=masks.get("stable"),
        robot_name=meta["robot"], robot_source=meta["source"], units=meta["units"],
        elapsed=meta["elapsed"], interrupted=meta["interrupted"], options=meta["options"],
        out_of_limits=masks.get("out_of_limits"))


def _load_npz(path, mmap: bool = False) -> StiffnessMap:
    """A map from its ``.npz``: read into memory, or memory-mapped (:func:`_map_npz`)."""
    if mmap:
        return _from_npz_arrays(_map_npz(path))
    with np.load(path, allow_pickle=False) as z:
        return _from_npz_arrays(z)


def _from_npz_arrays(z) -> StiffnessMap:
    """The map from the members of a ``.npz`` (an open NpzFile or a dict of arrays)."""
    meta = json.loads(str(z["meta"]))
    masks = {k: z[k] for k in ("evaluated", "reachable", "singular", "loaded_converged",
                               "stable", "out_of_limits") if k in z}
    return _from_meta(meta, z["points"], z["rotation"], masks, z["rank"],
                      {k: z[f"index/{k}"] for k in meta["indices"]},
                      {k: z[f"vector/{k}"] for k in meta["vectors"]},
                      {k: z[f"matrix/{k}"] for k in meta["matrices"]})


def _load_csv(path) -> StiffnessMap:
    """A map from the CSV of :meth:`StiffnessMap.to_csv` (metadata on its first line)."""
    with open(path) as fh:
        first = fh.readline()
        header = fh.readline()
        if not first.startswith(f"# {FORMAT} "):
            raise PkmstiffError(f"{path}: not a map CSV (no '# {FORMAT}' first line)")
        meta = json.loads(first[len(f"# {FORMAT} "):])
        names = [h.split(" [")[0] for h in header.strip().split(",")]
        data = np.loadtxt(fh, delimiter=",", ndmin=2)
    col = {n: data[:, i] for i, n in enumerate(names)}
    dtype = np.float32 if meta["options"].get("dtype") == "float32" else np.float64
    points = np.column_stack([col[a] for a in _AXES])
    rotation = (np.column_stack([col[a] for a in ("rx", "ry", "rz")]) if meta["rotation"] is None
                else np.array(meta["rotation"], dtype=float))
    masks = {m: col[m].astype(bool) for m in ("evaluated", "reachable", "singular",
                                              "loaded_converged", "stable", "out_of_limits")
             if m in col}
    indices = {k: col[k].astype(dtype) for k in meta["indices"]}
    vectors = {k: np.column_stack([col[f"{k}_{c}"] for c in VECTOR_INFO[k][1]]).astype(dtype)
               for k in meta["vectors"]}
    matrices = {}
    if meta.get("csv_matrices"):
        matrices = {k: np.stack([col[f"{k}_{i + 1}{j + 1}"] for i in range(6) for j in range(6)],
                                axis=1).reshape(-1, 6, 6).astype(dtype) for k in meta["matrices"]}
    return _from_meta(meta, points, rotation, masks, col["rank"].astype(np.int8), indices,
                      vectors, matrices)
