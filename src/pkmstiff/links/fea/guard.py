"""The memory limit and the progress of one link FEA (:class:`_Guard`).

Each estimate (:mod:`.estimate`) is checked against the room left -- ``max_memory`` minus what the
FEA already holds, or the memory available now (:func:`available_memory`) -- before meshing, after
meshing and before the factorization; work that would not fit is refused with
:class:`~pkmstiff.errors.ResourceLimitError`, giving the estimate and sizes that fit. A MemoryError
all the same becomes that error too, naming the stage reached. Progress: status lines and a bar
on stderr, or a callback.
"""

from __future__ import annotations

import math
import os
import time

from ..._util.checks import memory_room as available_memory  # (bytes, source)
from ..._util.checks import short_repr
from ..._util.progress import ProgressBar, status
from ...errors import InputError, ResourceLimitError
from .estimate import (_FACTOR_BYTES, _FLOPS, _bytes, _costs, _count, _estimate_counts,
                       _estimate_geometry, _level_size, _plan_counts, _plan_geometry, _seconds)
from .tetra import _equivalent_size

__all__ = ["available_memory"]

#: "auto" progress shows stages when the whole FEA is expected to take longer than this
_AUTO_PROGRESS_SECONDS = 1.5


def _rss() -> float:
    """Resident memory of this process in bytes (0 where it cannot be read)."""
    try:
        import psutil

        return float(psutil.Process().memory_info().rss)
    except Exception:  # noqa: BLE001 - psutil missing or failing: /proc
        pass
    try:
        with open("/proc/self/statm") as fh:
            return float(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError, AttributeError):
        return 0.0


class _Guard:
    """The memory limit and the progress of one :func:`link_compliance_fea` call.

    Checks each estimate against the room left (``max_memory`` minus what the FEA already holds, or
    the memory available now), raises ResourceLimitError with suggestions, tracks the stage for an
    out-of-memory message, and writes the progress lines.
    """

    def __init__(self, geometry, order, refine, factor, h0, max_memory, progress):
        self.geometry, self.order, self.refine, self.factor = geometry, order, int(refine), factor
        self.h0 = h0
        self.max_memory = max_memory
        self.rss0 = _rss()
        self.t0 = time.perf_counter()
        self.plan = None
        self.measures = None      # (V, S, lmax, tmin) once known: suggestions of sizes
        self.counts = None        # (nv, nt, nbf, h, lmax) of a mesh file's mesh: fewer splits
        self.level = 0
        self.stage = "starting"
        self.estimate = None      # the current level's latest estimate
        if progress is None or progress is False:
            self.mode = None
        elif progress is True:
            self.mode = "on"
        elif isinstance(progress, str) and progress == "auto":
            self.mode = "auto"
        elif callable(progress):
            self.mode = "callback"
        else:
            raise InputError("progress must be None, True, 'auto' or a callable(done, total), "
                             f"got {short_repr(progress)}", argument="progress")
        self.progress = progress
        self.show = self.mode == "on"
        self.bar = None

    # -- the limit ------------------------------------------------------------------------------
    def room(self):
        """(bytes the FEA may still allocate, a phrase saying which limit)."""
        if self.max_memory is not None:
            held = max(_rss() - self.rss0, 0.0)
            return self.max_memory - held, f"the limit max_memory = {_bytes(self.max_memory)}"
        room, where = available_memory()
        return room, f"the {_bytes(room)} of {where}" if math.isfinite(room) else where

    def _where(self, level=None):
        level = self.level if level is None else level
        est = self.plan[level] if self.plan else None
        size = est.size if est is not None else None
        text = self.geometry.describe()
        if size is not None:
            text += f" at mesh size {size:.4g}"
        if self.refine:
            text += f" (mesh {level + 1} of {self.refine + 1})"
        return text

    def _refuse(self, est, need, room, where, when):
        raise ResourceLimitError(
            f"link FEA too large: {self._where(self._level_of(est))} needs {est.describe()} "
            f"({when}), more than {where}. {self._suggest(room, est)}",
            estimate=est.memory)

    def _level_of(self, est):
        if self.plan and est in self.plan:
            return self.plan.index(est)
        return self.level

    def check_plan(self, plan):
        """Before meshing: the finest mesh (the largest) must fit."""
        self.plan = plan
        finest = plan[-1]          # the smallest size: the largest estimate
        room, where = self.room()
        if finest.memory > room:
            self._refuse(finest, finest.memory, room, where, "estimate before meshing")
        self.expect(sum(e.seconds for e in plan))

    def geometry_read(self, measures, size):
        """A CAD or surface file read (before meshing it at ``size``): plan from its volume and
        area at the first mesh, then the meshing line."""
        if self.level == 0:
            self.measures, self.h0 = measures, size
            self.check_plan(_plan_geometry(measures, size, self.order, self.refine,
                                           self.factor))
        self.meshing(size)

    def meshing(self, size):
        est = self.plan[self.level] if self.plan else None
        self.stage = f"meshing {self._where()}"
        self.estimate = est
        about = f", about {_count(est.elements)} tetrahedra" if est is not None else ""
        self.status(f"meshing {self._where()}{about}")

    def file_mesh(self, points, t, nbf):
        """A mesh file used as it is (``nbf`` boundary triangles): plan from its counts (its 1:8
        splits for ``refine``)."""
        ext = points.max(axis=0) - points.min(axis=0)
        h = _equivalent_size(points, t)
        self.counts = (points.shape[0], t.shape[0], nbf, h, float(ext.max()))
        self.check_plan(_plan_counts(*self.counts[:3], self.order, h, self.counts[4],
                                     self.refine))

    def meshed(self, points, t, nbf, size, seconds):
        """After meshing (``nbf`` boundary triangles), with the real counts: check again before
        assembling."""
        ext = points.max(axis=0) - points.min(axis=0)
        h = size if size is not None else _equivalent_size(points, t)
        est = _estimate_counts(points.shape[0], t.shape[0], nbf, self.order, h,
                               float(ext.max()), size)
        self.estimate = est
        self.expect(est.seconds)
        self.status(f"meshed in {seconds:.1f} s: {t.shape[0]:,} tetrahedra, {points.shape[0]:,} "
                    f"vertices, {est.dofs:,.0f} DOFs")
        room, where = self.room()
        need = est.memory - est.memory_mesh   # the mesh is held already
        if need > room:
            self._refuse(est, need, room, where, "after meshing")
        self.stage = (f"assembling the stiffness matrix of {t.shape[0]:,} tetrahedra and "
                      f"{est.dofs:,.0f} DOFs ({self._where()})")

    def before_factor(self, n, nnz, envelope, elements):
        """Before the factorization, with the real envelope of the ordered system."""
        est = _costs(elements, n / 3.0, float(n), float(nnz), float(envelope), self.order,
                     "matrix", self.estimate.size if self.estimate else None)
        self.estimate = est
        self.stage = f"factorizing the {n:,}-DOF system ({self._where()})"
        need = _FACTOR_BYTES * envelope      # the matrices are held already
        self.expect(est.seconds)
        self.status(f"solving 6 load cases, {n:,} DOFs, ~{_seconds(envelope**2 / n / _FLOPS)}, "
                    f"~{_bytes(need)} for the factor")
        room, where = self.room()
        if need > room:
            self._refuse(est, need, room, where, "with the real envelope of the ordered system")

    def _suggest(self, room, est):
        """How to coarsen: fewer refinements and/or a larger size, each with its estimate."""
        # a correction when the real counts came out above the geometric model
        plan_est = self.plan[self._level_of(est)] if self.plan else None
        scale = max(1.0, est.memory / plan_est.memory) if plan_est is not None and \
            plan_est.memory > 0 else 1.0
        fits = lambda e: e.memory * scale <= room  # noqa: E731
        level = self._level_of(est)
        if self.measures is not None and self.h0 is not None:
            tips = self._geometry_tips(fits, level)
        elif self.counts is not None:
            tips = self._file_tips(fits, level)
        else:
            tips = []
        text = "Coarsen it: " + "; or ".join(tips) + "." if tips else \
            "Use a coarser mesh or a machine with more memory."
        if self.max_memory is None:
            text += " (--max-memory / max_memory= sets the limit instead of the available memory.)"
        return text

    def _geometry_tips(self, fits, level):
        """Tips from the geometry's measures: the largest size that ``fits``, then the most
        refinements below ``level`` that fit."""
        tips = []
        for r in range(min(self.refine, level) - 1, -1, -1):
            e = _estimate_geometry(self.measures, _level_size(self.h0, self.factor, r),
                                   self.order)
            if fits(e):
                tips.append(f"--refine {r} (refine={r}): {e.describe()}")
                break
        # from h0 (or from a millionth of the extent: a finer mesh has over 10^18 elements)
        lmax = self.measures[2]
        for size in _nice_sizes(max(self.h0, 1e-6 * lmax), max(1000 * self.h0, lmax)):
            e = _estimate_geometry(self.measures, _level_size(size, self.factor, self.refine),
                                   self.order)
            if fits(e):
                tips.insert(0, f"--size {size:g} (mesh_size={size:g}): {e.describe()}"
                            + (" at the finest mesh" if self.refine else ""))
                break
        return tips

    def _file_tips(self, fits, level):
        """Tips for a mesh file used as it is: fewer 1:8 splits that ``fits``, or a coarser mesh."""
        tips = []
        nv, nt, nbf, h, lmax = self.counts
        for r in range(min(self.refine, level) - 1, -1, -1):
            e = _plan_counts(nv, nt, nbf, self.order, h, lmax, r)[-1]
            if fits(e):
                tips.append(f"--refine {r} (refine={r}): {e.describe()}")
                break
        tips.append("a coarser mesh in the file")
        return tips

    # -- out of memory ---------------------------------------------------------------------------
    def out_of_memory(self):
        """The ResourceLimitError for a MemoryError that happened all the same: the stage reached,
        the estimate, the memory left, and meshes estimated at most half as large."""
        est = self.estimate
        reached = f" (estimated {est.describe()})" if est is not None else ""
        room, where = self.room()
        tips = self._suggest(min(room, est.memory / 2), est) if est is not None else \
            "Use a coarser mesh."
        return ResourceLimitError(f"out of memory while {self.stage}{reached}; {where} now. "
                                  f"{tips}", estimate=None if est is None else est.memory)

    # -- progress --------------------------------------------------------------------------------
    def expect(self, seconds):
        if self.mode == "auto" and seconds > _AUTO_PROGRESS_SECONDS:
            self.show = True

    def status(self, text):
        if self.show:
            if self.bar is not None:
                self.bar.close()
            status(text)

    def level_done(self, done):
        """After mesh ``done`` of the study: the callback gets (meshes done, meshes); the bar
        shows the share of the estimated work done (the finest mesh costs most), so that its ETA
        is weighted."""
        total = self.refine + 1
        if self.mode == "callback":
            self.progress(done, total)
        elif self.show and total > 1:
            if self.bar is None:
                self.bar = ProgressBar(label="link-fea, % of the estimated work")
                self.bar.start = self.t0
            w = [e.seconds for e in self.plan] if self.plan and len(self.plan) == total \
                else [8.0**k for k in range(total)]
            pct = 100 if done >= total else int(round(100 * sum(w[:done]) / sum(w)))
            self.bar(min(max(pct, 0), 100), 100)

    def close(self):
        if self.bar is not None:
            self.bar.close()


def _nice_sizes(h0, upto):
    """Sizes above h0 from the series 1, 1.25, 1.5, 2, 2.5, 3, 4, 5, 6, 8 x 10^k, up to ``upto``
    (at most 10 decades)."""
    k = math.floor(math.log10(h0)) - 1
    out = []
    for _ in range(12):
        for m in (1, 1.25, 1.5, 2, 2.5, 3, 4, 5, 6, 8):
            s = float(f"{m * 10.0**k:.6g}")
            if h0 * (1 + 1e-9) < s <= upto:
                out.append(s)
        k += 1
    return out
