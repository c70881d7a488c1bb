"""Values as the report writes them: numbers (the paper's display scalings, significant digits,
round-off) and the HTML primitives (the inline style sheet, escaping, number cells with their
unrounded ``data-value``, 3x3 matrices and vectors, positions and units)."""

from __future__ import annotations

import html
import math

import numpy as np

__all__ = ["TRAN_SCALE", "ROT_SCALE", "ROUNDOFF", "format_number", "CSS"]

#: display scalings of the paper: k_tran x 1e4, k_rot x 1e7
TRAN_SCALE = 1e4
ROT_SCALE = 1e7
#: entries below this fraction of their 3x3 block's largest entry print as 0 (round-off)
ROUNDOFF = 1e-10


def _decimals(v: float, digits: int) -> int | None:
    """Decimal places :func:`format_number` uses for ``v`` (None: exponent notation)."""
    if v == 0 or not math.isfinite(v):
        return 0
    e = math.floor(math.log10(abs(v)))
    if e >= 6 or e < -4:
        return None
    return max(digits - 1 - e, 0)


def format_number(v: float, digits: int = 3) -> str:
    """``v`` with ``digits`` significant digits in fixed notation (never fewer integer digits:
    1807.26 -> '1807'), exponent notation below 1e-4 or from 1e6 on; ASCII minus, so that
    ``float(text)`` reads it back."""
    v = float(v)
    if not math.isfinite(v):
        return "-" if math.isnan(v) else ("inf" if v > 0 else "-inf")
    if v == 0:
        return "0"
    d = _decimals(v, digits)
    text = f"{v:.{digits - 1}e}" if d is None else f"{v:.{d}f}"
    if float(text) == 0:  # e.g. -0.0004 rounded: print a plain 0
        return "0"
    return text


def _clean_block(B: np.ndarray) -> np.ndarray:
    """A 3x3 block with round-off entries (below ROUNDOFF of its largest entry) set to 0."""
    B = np.array(B, dtype=float)
    m = np.abs(B).max()
    B[np.abs(B) < ROUNDOFF * m] = 0.0
    return B


CSS = """
:root { --fg:#1d232b; --muted:#5b6673; --line:#d5dbe2; --accent:#1f5f99; --bg2:#f4f6f9; }
* { box-sizing: border-box; }
body { font-family: "DejaVu Sans", "Segoe UI", Helvetica, Arial, sans-serif; color: var(--fg);
       margin: 0; background: #fff; line-height: 1.45; font-size: 15px; }
main { max-width: 1180px; margin: 0 auto; padding: 24px 28px 60px; }
header.top { border-bottom: 3px solid var(--accent); margin-bottom: 18px; }
h1 { font-size: 1.7em; margin: 0 0 6px; }
h2 { font-size: 1.3em; margin: 34px 0 10px; padding-bottom: 4px; border-bottom: 1px solid var(--line);
     color: var(--accent); }
h3 { font-size: 1.08em; margin: 22px 0 8px; }
p.meta, .muted { color: var(--muted); font-size: 0.9em; }
nav.toc { background: var(--bg2); border: 1px solid var(--line); border-radius: 6px; padding: 8px 16px;
          font-size: 0.92em; margin: 12px 0 4px; }
nav.toc a { color: var(--accent); text-decoration: none; margin-right: 16px; white-space: nowrap; }
table { border-collapse: collapse; }
table.grid { margin: 8px 0 14px; font-size: 0.92em; }
table.grid th, table.grid td { border: 1px solid var(--line); padding: 5px 9px; vertical-align: middle; }
table.grid th { background: var(--bg2); font-weight: 600; text-align: left; }
table.grid td.num, table.grid th.num { text-align: right; font-variant-numeric: tabular-nums; }
table.grid tr.mode th { background: #e6eef7; color: var(--accent); text-align: left; }
table.compliance td.cell { text-align: center; }
table.mat { display: inline-table; margin: 2px auto; border-left: 2px solid var(--fg);
            border-right: 2px solid var(--fg); border-radius: 4px; }
table.mat td { border: none; padding: 1px 7px; text-align: right; font-variant-numeric: tabular-nums;
               font-family: "DejaVu Sans Mono", Menlo, Consolas, monospace; font-size: 0.92em; }
table.vec td { border: none; padding: 0 5px; text-align: right; font-variant-numeric: tabular-nums;
               font-family: "DejaVu Sans Mono", Menlo, Consolas, monospace; font-size: 0.92em; }
table.vec { display: inline-table; vertical-align: middle; }
.bad { color: #a1260d; }
.ok { color: #1c7a35; }
.note { background: #fff8e1; border-left: 4px solid #e0a800; padding: 6px 12px; margin: 10px 0;
        font-size: 0.92em; }
figure { margin: 14px 0 22px; }
figure img { max-width: 100%; height: auto; border: 1px solid var(--line); border-radius: 4px; }
figcaption { color: var(--muted); font-size: 0.88em; margin-top: 4px; }
.cols { display: flex; gap: 20px; flex-wrap: wrap; }
.cols > section { flex: 1 1 480px; min-width: 0; }
code, .mono { font-family: "DejaVu Sans Mono", Menlo, Consolas, monospace; font-size: 0.92em; }
.desc { max-width: 900px; }
footer { margin-top: 40px; color: var(--muted); font-size: 0.85em; border-top: 1px solid var(--line);
         padding-top: 8px; }
"""


def _e(text) -> str:
    """``text`` escaped for HTML text and attribute values."""
    return html.escape(str(text), quote=True)


def _num_cell(v, digits, scale=1.0, attrs="") -> str:
    """A <td> with the scaled, rounded value as text and the unscaled value in data-value."""
    shown = format_number(v * scale, digits)
    return f'<td data-value="{float(v)!r}" title="{float(v):.10g}"{attrs}>{shown}</td>'


def _matrix_html(B, scale, digits, **data) -> str:
    """A 3x3 block (round-off entries as 0) scaled by ``scale``, with ``data-`` attributes."""
    B = _clean_block(B)
    attrs = "".join(f' data-{k}="{_e(v)}"' for k, v in data.items())
    rows = "".join("<tr>" + "".join(_num_cell(v, digits, scale) for v in row) + "</tr>" for row in B)
    return f'<table class="mat"{attrs} data-scale="{scale:g}">{rows}</table>'


def _vector_html(v, digits, **data) -> str:
    """A row of number cells (a force or moment vector) with ``data-`` attributes."""
    attrs = "".join(f' data-{k}="{_e(x)}"' for k, x in data.items())
    cells = "".join(_num_cell(x, digits) for x in v)
    return f'<table class="vec"{attrs}><tr>{cells}</tr></table>'


def _position_text(p, unit) -> str:
    """A (3,) position as text, ``x, y, z = v`` when its coordinates are equal."""
    p = np.asarray(p, dtype=float)
    p = p + 0.0  # no "-0.00"
    if np.all(p == p[0]):
        return f"x, y, z = {p[0]:.2f} {unit}"
    return f"(x, y, z) = ({', '.join(f'{v:.2f}' for v in p)}) {unit}"


def _units(robot):
    """(length unit, force unit) of ``robot``'s file (default mm, N)."""
    L = robot.units.get("length", "mm")
    F = robot.units.get("force", "N")
    return L, F

