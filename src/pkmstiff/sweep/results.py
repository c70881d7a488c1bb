"""The results of a study: :class:`StudyResult` (values (V, P, k) and status (V, P)), its
per-variant statistics, the text table, the JSON summary and the ``.npz`` and CSV writers (keys and
columns in ``docs/sweep.md``)."""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass

import numpy as np

from .._util.jsonconv import jsonable
from ..errors import SweepError
from ..maps import NOT_EVALUATED, OK, OUT_OF_LIMITS, SINGULAR, UNREACHABLE
from .evaluate import STATUS
from .fields import is_number
from .study import Study
from .variants import label

__all__ = ["StudyResult", "versions", "COUNT_KEYS"]

#: the per-variant point counts of :meth:`StudyResult.summary`, written to the ``.npz`` as (V,)
#: int64 arrays under the same names (an out-of-limits point, status 6, in ``n_out_of_limits``
#: only: neither valid nor unreachable)
COUNT_KEYS = ("n_evaluated", "n_valid", "n_unreachable", "n_out_of_limits", "n_singular")


@dataclass(frozen=True, eq=False)
class StudyResult:
    """Results of :func:`run_study`.

    Attributes
    ----------
    study : Study
    variants : list of tuples, one value per variable (V variants)
    values : ndarray (V, P, k) float64
        Index values per variant, point and index (units :attr:`units`); NaN where status != 0.
    status : ndarray (V, P) int8
        0 ok, 1 not evaluated (interrupted run), 2 unreachable, 3 singular stiffness, 6 out of
        limits (reached with a joint outside its ``limits``) (:data:`STATUS`, the codes of
        :mod:`pkmstiff.maps`).
    chunk : int, points per task used
    scheduler : str, where it ran (``"in-process"``, ``"local-cluster (N workers)"`` or the address)
    elapsed : float, seconds
    joint_limits : bool
        Whether the study's robot has joint limits (or some point came out of limits): then the
        text table and the JSON summary count the out-of-limits points apart
        (``n_out_of_limits``); without limits they are as before limits existed.
    backend : str or None
        The compute backend every task ran on (``"numba"`` or ``"numpy"``, decided once for the
        run): maps of the same robots at the same points on that backend
        (``pkmstiff.backend(...)``) give the same bits.
    """

    study: Study
    variants: list
    values: np.ndarray
    status: np.ndarray
    chunk: int
    scheduler: str
    elapsed: float
    joint_limits: bool = False
    backend: str | None = None

    @property
    def indices(self) -> tuple:
        return self.study.indices

    @property
    def units(self) -> tuple:
        return self.study.index_units()

    @property
    def points(self) -> np.ndarray:
        return self.study.points

    @property
    def valid(self) -> np.ndarray:
        """(V, P) bool: reachable and non-singular."""
        return self.status == OK

    def variant_table(self) -> np.ndarray:
        """(V, n_variables) float: the variants' values (NaN for non-numeric values)."""
        nv = len(self.study.variables)
        table = np.full((len(self.variants), nv), np.nan)
        for i, var in enumerate(self.variants):
            for j, v in enumerate(var):
                if is_number(v):
                    table[i, j] = v
        return table

    def variant_labels(self) -> np.ndarray:
        """(V, n_variables) str: the variants' values as text."""
        return np.array([[label(v) for v in var] for var in self.variants], dtype=str).reshape(
            len(self.variants), len(self.study.variables))

    def summary(self) -> dict:
        """Per-variant statistics over the valid points.

        Returns a dict of arrays: ``min``, ``mean``, ``max`` (V, k) (NaN for a variant without a valid
        point), ``reachable_fraction``, ``valid_fraction`` (V,) over the evaluated points, and
        ``n_valid``, ``n_unreachable``, ``n_out_of_limits``, ``n_singular``, ``n_evaluated`` (V,)
        int. An out-of-limits point (status 6) is counted in ``n_out_of_limits`` only, not in
        ``n_unreachable``, and is not reachable (``reachable_fraction`` leaves it out); for a
        robot without joint limits ``n_out_of_limits`` is 0."""
        valid = self.valid
        n_valid = valid.sum(axis=1)
        evaluated = (self.status != NOT_EVALUATED).sum(axis=1)
        V, _, k = self.values.shape
        mn, mean, mx = (np.full((V, k), np.nan) for _ in range(3))
        for i in range(V):
            if n_valid[i]:
                sel = self.values[i][valid[i]]
                mn[i], mean[i], mx[i] = sel.min(axis=0), sel.mean(axis=0), sel.max(axis=0)
        n_unreach = (self.status == UNREACHABLE).sum(axis=1)
        n_limits = (self.status == OUT_OF_LIMITS).sum(axis=1)
        denom = np.maximum(evaluated, 1)
        return {"min": mn, "mean": mean, "max": mx,
                "reachable_fraction": np.where(evaluated > 0, (evaluated - n_unreach - n_limits)
                                               / denom, np.nan),
                "valid_fraction": np.where(evaluated > 0, n_valid / denom, np.nan),
                "n_valid": n_valid, "n_unreachable": n_unreach, "n_out_of_limits": n_limits,
                "n_singular": (self.status == SINGULAR).sum(axis=1), "n_evaluated": evaluated}

    def summary_table(self) -> str:
        """The per-variant summary as a text table (one row per variant and index); for a robot
        with joint limits (:attr:`joint_limits`) a column ``out of limits`` (percent of the
        evaluated points) after ``reachable``."""
        s = self.summary()
        # the out-of-limits column: only for a robot with limits (the table is otherwise as before)
        lim_head, lim_blank = ((f"  {'out of limits':>13}", " " * 15) if self.joint_limits
                               else ("", ""))
        names = [v.name for v in self.study.variables]
        labels = self.variant_labels()
        w = [max(len(n), *(len(lbl) for lbl in labels[:, j])) for j, n in enumerate(names)]
        iw = max(len("index"), *(len(i) for i in self.indices))
        uw = max(len("unit"), *(len(u) for u in self.units))
        head = (f"{'variant':>7}  " + "  ".join(f"{n:>{w[j]}}" for j, n in enumerate(names))
                + f"  {'reachable':>9}{lim_head}  {'valid':>6}  {'index':<{iw}}  {'min':>11}  "
                  f"{'mean':>11}  {'max':>11}  {'unit':<{uw}}")
        lines = [head, "-" * len(head)]
        for i in range(len(self.variants)):
            vals = "  ".join(f"{labels[i, j]:>{w[j]}}" for j in range(len(names)))
            n = s["n_evaluated"][i]
            lim = (f"  {100 * s['n_out_of_limits'][i] / max(n, 1):12.1f}%" if lim_head and n
                   else lim_head and f"  {'-':>13}")
            frac = (f"{100 * s['reachable_fraction'][i]:8.1f}%{lim}  "
                    f"{100 * s['valid_fraction'][i]:5.1f}%" if n else f"{'-':>9}{lim}  {'-':>6}")
            for j, (name, unit) in enumerate(zip(self.indices, self.units)):
                stats = "  ".join(f"{x:11.4g}" if np.isfinite(x) else f"{'-':>11}"
                                  for x in (s["min"][i, j], s["mean"][i, j], s["max"][i, j]))
                if j == 0:
                    lines.append(f"{i:>7}  {vals}  {frac}  {name:<{iw}}  {stats}  {unit:<{uw}}")
                else:
                    lines.append(f"{'':>7}  {' ' * len(vals)}  {'':>9}{lim_blank}  {'':>6}  "
                                 f"{name:<{iw}}  "
                                 f"{stats}  {unit:<{uw}}")
        return "\n".join(lines)

    def to_json(self) -> dict:
        """A JSON-able summary (no per-point values): study, variants, per-variant statistics
        (``n_out_of_limits`` after ``n_unreachable`` for a robot with joint limits only)."""
        s = self.summary()

        def num(x):
            return float(x) if np.isfinite(x) else None

        return {
            "study": self.study.name,
            "source": self.study.source,
            "robot": self.study.robot_source,
            "scheduler": self.scheduler,
            "chunk": int(self.chunk),
            "elapsed_s": float(self.elapsed),
            "n_points": int(self.study.n_points),
            "variables": [v.name for v in self.study.variables],
            "indices": list(self.indices),
            "units": list(self.units),
            "variants": [
                {"index": i,
                 "values": {v.name: jsonable(x) for v, x in zip(self.study.variables, var)},
                 "n_evaluated": int(s["n_evaluated"][i]),
                 "n_valid": int(s["n_valid"][i]),
                 "n_unreachable": int(s["n_unreachable"][i]),
                 # a robot with joint limits only: the JSON of one without is as before
                 **({"n_out_of_limits": int(s["n_out_of_limits"][i])} if self.joint_limits
                    else {}),
                 "n_singular": int(s["n_singular"][i]),
                 "reachable_fraction": num(s["reachable_fraction"][i]),
                 "valid_fraction": num(s["valid_fraction"][i]),
                 "stats": {name: {"min": num(s["min"][i, j]), "mean": num(s["mean"][i, j]),
                                  "max": num(s["max"][i, j])}
                           for j, name in enumerate(self.indices)}}
                for i, var in enumerate(self.variants)],
        }

    def save_npz(self, path) -> None:
        """Write the results to an ``.npz`` file (no pickled objects; keys in ``docs/sweep.md``),
        with the per-variant counts :data:`COUNT_KEYS` (``n_out_of_limits`` 0 for a robot without
        joint limits)."""
        s = self.summary()
        study = self.study
        arrays = {
            "values": self.values, "status": self.status,
            "points": study.points, "rotation": study.rotation,
            "indices": np.array(self.indices, dtype=str), "units": np.array(self.units, dtype=str),
            "variables": np.array([v.name for v in study.variables], dtype=str),
            "paths": np.array([" ".join(v.paths) for v in study.variables], dtype=str),
            "variants": self.variant_table(), "variant_labels": self.variant_labels(),
            "wrench": np.full(6, np.nan) if study.wrench is None else study.wrench,
            "summary_min": s["min"], "summary_mean": s["mean"], "summary_max": s["max"],
            "reachable_fraction": s["reachable_fraction"], "valid_fraction": s["valid_fraction"],
            # the per-variant point counts by status (out of limits apart from unreachable)
            **{key: s[key].astype(np.int64) for key in COUNT_KEYS},
            "study_json": np.array(json.dumps(jsonable(study.to_dict()))),
            "versions": np.array(json.dumps(versions())),
        }
        try:
            with open(path, "wb") as fh:
                np.savez(fh, **arrays)
        except OSError as exc:
            raise SweepError(f"cannot write {path}: {exc.strerror or exc}") from None

    def save_csv(self, path) -> None:
        """Write one row per (variant, point): variant, variables, point, x, y, z, status, indices
        (empty where status is not ok). Floats are written with ``repr`` (round-trip exact)."""
        study = self.study
        header = (["variant"] + [v.name for v in study.variables] + ["point", "x", "y", "z",
                                                                     "rx", "ry", "rz", "status"]
                  + list(self.indices))
        labels = self.variant_labels()
        try:
            with open(path, "w", newline="", encoding="utf-8") as fh:
                w = csv.writer(fh)
                w.writerow(header)
                P = study.n_points
                pts = [[repr(float(c)) for c in np.concatenate([p, r])]
                       for p, r in zip(study.points, study.rotation)]
                for i in range(len(self.variants)):
                    lab = list(labels[i])
                    for p in range(P):
                        st = int(self.status[i, p])
                        vals = ([repr(float(x)) for x in self.values[i, p]] if st == OK
                                else [""] * len(self.indices))
                        w.writerow([i] + lab + [p] + pts[p] + [STATUS[st]] + vals)
        except OSError as exc:
            raise SweepError(f"cannot write {path}: {exc.strerror or exc}") from None


def versions() -> dict:
    """The versions that decide a result's bits: numpy, scipy, Python, the machine type and
    pkmstiff (recorded in the results, compared between the client and the Dask workers)."""
    import platform

    import scipy

    from .. import __version__

    return {"numpy": np.__version__, "scipy": scipy.__version__, "python": platform.python_version(),
            "machine": platform.machine(), "pkmstiff": __version__}
