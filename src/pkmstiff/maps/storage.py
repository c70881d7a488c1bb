"""Where the results of a :func:`stiffness_map` run go, chunk by chunk: arrays in memory
(:class:`_InMemory`) or an ``.npz`` file streamed as the chunks are done (:class:`_Streamed`).

Both take a chunk's results with ``put(slice, results)``, forget the chunk in progress at an
interrupt with ``discard(slice)``, and clean up with ``abort()``.
"""

from __future__ import annotations

import dataclasses
import shutil
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..errors import PkmstiffError, ResourceLimitError
from .blocks import _block_rows, _blocks, _rows
from .npz import _SMALL_MEMBERS, _map_npz, _NpzWriter

if TYPE_CHECKING:
    from .result import StiffnessMap

__all__: list = []


class _InMemory:
    """The result arrays of :func:`stiffness_map` held in memory: {group: {name: (N, ...)}}, NaN
    until a chunk is put."""

    def __init__(self, n, layout, dtype):
        self.arrays = {group: {k: np.full((n,) + shape, np.nan, dtype=dtype)
                               for k, shape in members.items()}
                       for group, members in layout.items()}

    def put(self, s, r):
        for group, arrays in self.arrays.items():
            for k, a in arrays.items():
                a[s] = r[group][k]

    def discard(self, s):
        for arrays in self.arrays.values():
            for a in arrays.values():
                a[s] = np.nan

    def abort(self):
        pass


class _Streamed:
    """The result arrays of :func:`stiffness_map` streamed to an ``.npz`` file: each chunk's rows
    are appended to every result member as the chunk is done; :meth:`finish` fills the rows not
    evaluated with NaN, writes points, masks and meta, and returns the map memory-mapped from the
    file. Member order: points, rotation, the masks, rank, (loaded masks), index/, vector/, matrix/,
    meta (last: its size is known only at the end)."""

    _PREFIX = {"indices": "index", "vectors": "vector", "matrices": "matrix"}

    def __init__(self, path, fixed, layout, dtype):
        self.path = Path(path)
        self.writer = _NpzWriter(self.path)
        try:
            self.fixed = {k: self.writer.reserve(k, dt, shape) for k, (dt, shape) in fixed.items()}
            n = fixed["points"][1][0]
            self.members = {group: {k: self.writer.reserve(f"{self._PREFIX[group]}/{k}", dtype,
                                                           (n,) + shape)
                                    for k, shape in members.items()}
                            for group, members in layout.items()}
            self._streamed = [m for members in self.members.values() for m in members.values()]
            need = self.writer.end + (1 << 20)
            free = shutil.disk_usage(self.path.parent).free
            if need > free:
                raise ResourceLimitError(
                    f"cannot write map {self.path}: it needs {need / 1e9:.3g} GB and "
                    f"{self.path.parent.resolve()} has {free / 1e9:.3g} GB free; keep fewer "
                    "matrices (matrices=(), --store indices), store float32, or write elsewhere",
                    estimate=need)
        except BaseException:
            self.writer.abort()
            raise
        self._snapshot = (0, [m.state for m in self._streamed])

    def _io(self, action, *args):
        try:
            action(*args)
        except OSError as exc:
            raise PkmstiffError(f"cannot write map {self.path}: {exc.strerror or exc}") from None

    def put(self, s, r):
        self._snapshot = (s.start, [m.state for m in self._streamed])
        for group, members in self.members.items():
            for k, m in members.items():
                self._io(self.writer.append, m, r[group][k])

    def discard(self, s):
        """Forget rows from ``s.start`` on (the chunk in progress at an interrupt); they are
        overwritten by the fill of :meth:`finish`."""
        start, states = self._snapshot
        for m, state in zip(self._streamed, states):
            if m.state[0] > s.start:          # written past the chunk's start: back to before it
                assert start == s.start
                m.state = state

    def finish(self, shell: StiffnessMap) -> StiffnessMap:
        """Complete the file from ``shell`` (the map's masks, points and metadata; its index,
        vector and matrix values are not used) and return the map: ``shell`` with its points and
        results memory-mapped from the file (what ``load_map(path, mmap=True)`` gives, keeping the
        masks already in memory)."""
        try:
            for m in self._streamed:
                self._io(self.writer.fill, m, np.nan)
            arrays = shell._arrays()
            for k, m in self.fixed.items():
                a = arrays[k]
                for s in _blocks(len(a), _block_rows(a)):
                    self._io(self.writer.append, m, _rows(a, s))
            self._io(self.writer.add, "meta", arrays["meta"])
            self._io(self.writer.close)
        except BaseException:
            self.writer.abort()
            raise
        z = _map_npz(self.path, skip=_SMALL_MEMBERS)
        return dataclasses.replace(
            shell, points=z["points"], rotation=z["rotation"],
            **{group: {k: z[f"{self._PREFIX[group]}/{k}"] for k in members}
               for group, members in self.members.items()})

    def abort(self):
        self.writer.abort()
