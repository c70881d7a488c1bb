"""Memory checks of a study, made before anything large is allocated: a design variable's values,
a points grid (:func:`check_memory`) and a run's result arrays and task list (:func:`check_size`).
Both refuse with a :class:`~pkmstiff.errors.ResourceLimitError` carrying the estimate."""

from __future__ import annotations

from .._util.checks import available_memory, format_bytes
from ..errors import ResourceLimitError

__all__ = ["check_memory", "check_size"]


def check_memory(need: int, what: str, file, key) -> None:
    """Refuse (ResourceLimitError naming the file and key) ``need`` bytes for ``what`` that would
    not fit in the memory available."""
    free = available_memory()
    if free is not None and need > free:
        where = ": ".join(str(w) for w in (file, key) if w)
        raise ResourceLimitError(f"{where}: {what} need {format_bytes(need)} of memory and "
                                 f"{format_bytes(free)} is available; make the study smaller",
                                 estimate=need)


def check_size(study, chunk: int) -> None:
    """Refuse a run whose result arrays and task list would not fit in memory, before either is
    allocated: values (V, P, k) float64, status (V, P) int8, and about 200 B per task (its slice
    and bookkeeping; a Dask future costs more on the scheduler)."""
    V, P, k = study.n_variants, study.n_points, len(study.indices)
    tasks = V * -(-P // chunk)
    need = V * P * (8 * k + 1) + 200 * tasks
    free = available_memory()
    if free is not None and need > free:
        raise ResourceLimitError(
            f"{study.source or 'the study'}: {V:,} variant(s) x {P:,} point(s) x {k} indices need "
            f"about {format_bytes(need)} of memory for the results ({tasks:,} tasks of {chunk:,} "
            f"points) and {format_bytes(free)} is available; use fewer variants, points or "
            "indices", estimate=need)
