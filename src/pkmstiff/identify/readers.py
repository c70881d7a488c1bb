"""Reading measurement data: the measurements file (YAML, format ``pkmstiff-measurements/1``, see
``docs/identification.md``) and the (load, deflection) CSV of a static load experiment."""

from __future__ import annotations

import csv
import difflib
import io
import math
from pathlib import Path

import numpy as np

from .._util.checks import available_memory, format_bytes
from .._util.numbers import scalar
from .._util.yamlio import read_yaml
from ..errors import MeasurementError
from .measurements import (BLOCKS, ComplianceMeasurement, LoadMeasurement, compliance_measurement,
                           load_measurement)

__all__ = ["MEASUREMENTS_FORMAT", "measurements_from_list", "load_measurements", "read_load_csv"]

MEASUREMENTS_FORMAT = "pkmstiff-measurements/1"
_COMPLIANCE_KEYS = {"name", "at", "rotation", "compliance", "blocks", "mask", "sigma", "weight"}
_LOAD_KEYS = {"name", "at", "rotation", "wrench", "displacement", "loaded", "steps", "components",
              "sigma", "weight"}


# -- the measurements file ------------------------------------------------------------------------
def measurements_from_list(items, *, file=None) -> list:
    """Measurements from parsed YAML: a list of mappings (see docs/identification.md), or a mapping
    ``{format: pkmstiff-measurements/1, measurements: [...]}``."""
    if isinstance(items, dict):
        items = _measurement_list(items, file)
    if not isinstance(items, list) or not items:
        raise MeasurementError("expected a non-empty list of measurements", file=file,
                               key="measurements")
    out = []
    for i, m in enumerate(items):
        if isinstance(m, (ComplianceMeasurement, LoadMeasurement)):
            out.append(m)
        else:
            out.append(_measurement(m, i, file))
    return out


def _measurement_list(doc: dict, file):
    """The ``measurements`` list of a measurements file's top-level mapping, checked."""
    extra = set(doc) - {"format", "measurements", "description", "units"}
    if extra:
        raise MeasurementError(f"unknown top-level keys {sorted(extra)}; a measurements file has "
                               "format, description, units and measurements", file=file)
    fmt = doc.get("format", MEASUREMENTS_FORMAT)
    if fmt != MEASUREMENTS_FORMAT:
        raise MeasurementError(f"expected format: {MEASUREMENTS_FORMAT}, got {fmt!r}", file=file,
                               key="format")
    return doc.get("measurements")


def _measurement(m, i: int, file):
    """The measurement of mapping ``m``, item ``i`` of the list (a compliance or a load one)."""
    key = f"measurements[{i}]"
    if not isinstance(m, dict):
        raise MeasurementError(f"a measurement is a mapping, got {m!r}", file=file, key=key)
    name = m.get("name", f"#{i}")
    if "at" not in m:
        raise MeasurementError("a measurement needs the pose 'at: [x, y, z]'", file=file, key=key)
    if "compliance" in m:
        allowed, kind = _COMPLIANCE_KEYS, "compliance"
    elif "wrench" in m or "displacement" in m:
        allowed, kind = _LOAD_KEYS, "load"
    else:
        raise MeasurementError("a measurement needs 'compliance' (6x6 or blocks) or 'wrench' "
                               "and 'displacement'", file=file, key=key)
    unknown = [k for k in m if k not in allowed]
    if unknown:
        close = difflib.get_close_matches(str(unknown[0]), sorted(allowed), n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise MeasurementError(f"unknown key {unknown[0]!r}{hint} in a {kind} measurement; "
                               f"allowed: {', '.join(sorted(allowed))}", file=file,
                               key=f"{key}.{unknown[0]}")
    if kind == "compliance":
        return _compliance_item(m, name, file, key)
    return _load_item(m, name, file, key)


def _compliance_item(m: dict, name, file, key):
    c = m["compliance"]
    if isinstance(c, dict):
        extra = set(c) - set(BLOCKS)
        if extra:
            raise MeasurementError(f"unknown compliance blocks {sorted(extra)}; blocks are "
                                   f"{', '.join(BLOCKS)}", file=file, key=f"{key}.compliance")
        return compliance_measurement(
            m["at"], rotation=m.get("rotation"), translational=c.get("translational"),
            rotational=c.get("rotational"), coupling=c.get("coupling"),
            blocks=m.get("blocks"), mask=m.get("mask"), sigma=m.get("sigma"),
            weight=m.get("weight", 1.0), name=name, _file=file, _key=key)
    return compliance_measurement(
        m["at"], c, rotation=m.get("rotation"), blocks=m.get("blocks"),
        mask=m.get("mask"), sigma=m.get("sigma"), weight=m.get("weight", 1.0),
        name=name, _file=file, _key=key)


def _load_item(m: dict, name, file, key):
    for k in ("wrench", "displacement"):
        if k not in m:
            raise MeasurementError(f"a load measurement needs {k!r}", file=file, key=key)
    loaded = m.get("loaded", False)
    if not isinstance(loaded, bool):
        raise MeasurementError("loaded must be true or false", file=file,
                               key=f"{key}.loaded")
    return load_measurement(
        m["at"], m["wrench"], m["displacement"], rotation=m.get("rotation"), loaded=loaded,
        steps=m.get("steps", 1), components=m.get("components"), sigma=m.get("sigma"),
        weight=m.get("weight", 1.0), name=name, _file=file, _key=key)


def load_measurements(path) -> list:
    """Read a measurements file (YAML, format ``pkmstiff-measurements/1``; docs/identification.md)."""
    path = Path(path)
    data = read_yaml(path, "measurements file", MeasurementError)  # the strict, bounded reader
    return measurements_from_list(data, file=str(path))


def read_measurements(measurements) -> list:
    """The measurement objects of a measurements file's path, its parsed contents or a list."""
    if isinstance(measurements, (str, Path)):
        return load_measurements(measurements)
    if isinstance(measurements, dict):
        return measurements_from_list(measurements)
    if not isinstance(measurements, (list, tuple)):
        raise MeasurementError(f"expected a list of measurements, a measurements file or its parsed "
                               f"contents, got {type(measurements).__name__}")
    return measurements_from_list(list(measurements))


# -- the load CSV ---------------------------------------------------------------------------------
def read_load_csv(path, *, load_column: str = "load", deflection_column: str = "deflection"):
    """Read (load, deflection) pairs from a CSV file: two arrays (n,).

    The file has a header row naming the columns (``load``, ``deflection``, case-insensitive; other
    columns are ignored) or no header and exactly the two columns load, deflection. Delimiter
    comma, semicolon or tab; lines starting with ``#`` and blank lines are skipped.
    """
    path = Path(path)
    rows = _csv_rows(path)
    header = [c.lower() for c in rows[0]]
    if all(scalar(c) is not None for c in rows[0]):
        if len(rows[0]) != 2:
            raise MeasurementError(f"a CSV file without a header must have exactly two columns "
                                   f"(load, deflection); the first row has {len(rows[0])}",
                                   file=str(path))
        i_load, i_defl, body, first = 0, 1, rows, 1
    else:
        missing = [c for c in (load_column, deflection_column) if c.lower() not in header]
        if missing:
            raise MeasurementError(f"CSV header {rows[0]} lacks the column(s) "
                                   f"{', '.join(map(repr, missing))}", file=str(path))
        i_load, i_defl = header.index(load_column.lower()), header.index(deflection_column.lower())
        body, first = rows[1:], 2
    loads, defl = [], []
    for n, row in enumerate(body):
        vals = []
        for i in (i_load, i_defl):
            v = scalar(row[i]) if i < len(row) else None
            if v is None or not math.isfinite(v):
                raise MeasurementError(f"data row {n + first}: column {i + 1} is "
                                       f"{row[i] if i < len(row) else 'missing'!r}, not a number",
                                       file=str(path))
            vals.append(v)
        loads.append(vals[0])
        defl.append(vals[1])
    return np.array(loads), np.array(defl)


def _csv_rows(path: Path) -> list:
    """The rows (lists of stripped cells) of a CSV file, without comment and blank lines; the
    delimiter (``;``, tab or ``,``) is the first of those in the first line."""
    if path.exists() and not path.is_dir() and not path.is_file():
        raise MeasurementError("cannot read CSV file: not a regular file (a device or pipe)",
                               file=str(path))
    try:
        size = path.stat().st_size if path.is_file() else 0
        free = available_memory()
        if free is not None and 20 * size > free:  # the text, its lines and the parsed rows
            raise MeasurementError(f"cannot read CSV file: {format_bytes(size)} would need about "
                                   f"{format_bytes(20 * size)} of memory to parse "
                                   f"({format_bytes(free)} available)", file=str(path))
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise MeasurementError(f"cannot read CSV file: {exc.strerror or exc}", file=str(path)) from None
    except UnicodeDecodeError:
        raise MeasurementError("cannot read CSV file: not UTF-8 text", file=str(path)) from None
    lines = [ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    if not lines:
        raise MeasurementError("the CSV file has no data", file=str(path))
    delim = next((d for d in (";", "\t", ",") if d in lines[0]), ",")
    return [[c.strip() for c in row] for row in csv.reader(io.StringIO("\n".join(lines)),
                                                         delimiter=delim)]
