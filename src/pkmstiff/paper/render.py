"""The comparison with the paper as text (:func:`format_report`, ``pkmstiff paper``) and as JSON
(:func:`comparison_json`, ``pkmstiff paper --json``)."""

from __future__ import annotations

import math

import numpy as np

from .reproduce import PaperComparison
from .tables import (DISPLACEMENT, MODES, PAPER, PAPER_TEXT, POINTS, SCALE, _principal,
                     paper_rounding)

__all__ = ["format_report", "comparison_json"]


def _rel(ours, paper_text, ref=None):
    """Relative difference as text. A paper zero (exact, by symmetry) is compared with the block's
    diagonal ``ref`` instead (marked *). A difference within the paper's rounding is marked ~."""
    paper = float(paper_text)
    if paper == 0.0:
        if ref:
            return f"{100 * ours / ref:+6.1f}%*"
        return "     - "
    mark = "~" if abs(ours - paper) <= paper_rounding(paper_text) else " "
    return f"{100 * (ours / paper - 1):+6.1f}%{mark}"


def _num(v):
    """A number for a table cell: 3 significant digits, round-off small values as 0."""
    return f"{v:.3g}" if abs(v) >= 5e-5 else "0"


def format_report(cmp: PaperComparison) -> str:
    """Tables 1-3 side by side with the paper's values and the relative differences, the paper's
    conclusions checked on both, and the diagnostics."""
    lines = ["Reproduction of the paper's Tables 1-3 (Pashkevich, Klimchik, Chablat, Wenger, section 5)",
             f"delta_t = {DISPLACEMENT}; each 3x3 block as (diagonal, off-diagonal), equal by the",
             "cyclic symmetry; k_tran in 1e-4 mm/N, k_rot in 1e-7 rad/(N mm). The unloaded rows are",
             "the identification data (pkmstiff paper --identify); the loaded rows and Table 3 are",
             "predictions. diff = ours/paper - 1; ~ within the paper's rounding; * a paper zero, the",
             "difference given relative to the block's diagonal. Robot files:"]
    lines += [f"  {k}: {v}" for k, v in cmp.files.items()]
    lines += _table_lines(cmp)
    lines += _principal_lines(cmp)
    lines += _loading_change_lines(cmp)
    lines += _wrench_lines(cmp)
    if cmp.matched_force:
        lines += _matched_force_lines(cmp)
    lines += _conclusion_lines(cmp.conclusions)
    return "\n".join(lines)


def _table_lines(cmp: PaperComparison) -> list:
    """Tables 1 and 2: each block's diagonal and off-diagonal, the paper's beside ours."""
    lines = []
    for t, name in enumerate(cmp.computed, start=1):
        if name not in PAPER:
            continue
        lines.append(f"\nTable {t}: {name}")
        lines.append(f"  {'mode':9s}{'point':6s}{'block':8s}{'paper diag':>11s}{'ours':>9s}"
                     f"{'diff':>10s}{'paper off':>11s}{'ours':>9s}{'diff':>10s}")
        for mode in MODES:
            for q in POINTS:
                for b in SCALE:
                    pd, po = PAPER_TEXT[name][mode][q][b]
                    od, oo, _ = cmp.computed[name][mode][q][b]
                    lines.append(f"  {mode:9s}{q:6s}{b:8s}{pd:>11s}{_num(od):>9s}"
                                 f"{_rel(od, pd):>10s}{po:>11s}{_num(oo):>9s}"
                                 f"{_rel(oo, po, od):>10s}")
    return lines


def _principal_lines(cmp: PaperComparison) -> list:
    """The principal compliances of the k_tran blocks along and across the loading direction."""
    lines = ["\nPrincipal compliances of the k_tran blocks: along the diagonal (1,1,1) = the",
             "loading direction (diag + 2 off) and across it (diag - off), paper vs ours:"]
    lines.append(f"  {'robot':9s}{'mode':9s}{'point':6s}{'paper along':>12s}{'ours':>8s}"
                 f"{'paper across':>13s}{'ours':>8s}")
    for name in cmp.computed:
        if name not in PAPER:
            continue
        for mode in MODES:
            for q in POINTS:
                pa, px = _principal(*PAPER[name][mode][q]["k_tran"])
                oa, ox = _principal(*cmp.computed[name][mode][q]["k_tran"][:2])
                lines.append(f"  {name:9s}{mode:9s}{q:6s}{pa:12.3g}{oa:8.3g}{px:13.3g}{ox:8.3g}")
    return lines


def _loading_change(u, ld, ref) -> str:
    """loaded/unloaded - 1 as text; for an unloaded zero, the loaded value relative to ``ref``
    (marked *)."""
    if u == 0.0 or abs(u) <= 1e-9 * abs(ref):
        return f"{100 * ld / ref:+.1f}%*"
    return f"{100 * (ld / u - 1):+.1f}%"


def _loading_change_lines(cmp: PaperComparison) -> list:
    """The change of each block by loading, the paper's beside ours."""
    lines = ["\nChange by loading, loaded/unloaded - 1 (the loaded mode's own effect, free of the",
             "unloaded fit error; a paper zero unloaded: the loaded value, relative to the diagonal):"]
    lines.append(f"  {'robot':9s}{'point':6s}{'block':8s}{'paper diag':>11s}{'ours':>8s}"
                 f"{'paper off':>11s}{'ours':>8s}")
    for name in cmp.computed:
        if name not in PAPER:
            continue
        for q in POINTS:
            for b in SCALE:
                pu, pl = PAPER[name]["unloaded"][q][b], PAPER[name]["loaded"][q][b]
                ou, ol = cmp.computed[name]["unloaded"][q][b], cmp.computed[name]["loaded"][q][b]
                cells = (_loading_change(pu[0], pl[0], pu[0]), _loading_change(ou[0], ol[0], ou[0]),
                         _loading_change(pu[1], pl[1], pu[0]), _loading_change(ou[1], ol[1], ou[0]))
                lines.append(f"  {name:9s}{q:6s}{b:8s}{cells[0]:>11s}{cells[1]:>8s}{cells[2]:>11s}"
                             f"{cells[3]:>8s}")
    return lines


def _wrench_lines(cmp: PaperComparison) -> list:
    """Table 3: the loaded mode's force and moment components, and why F is a component."""
    lines = ["\nTable 3: wrench of the loaded mode, components (each of x, y, z; F in N, M in N mm)"]
    lines.append(f"  {'robot':9s}{'point':6s}{'paper F':>9s}{'ours':>9s}{'diff':>9s}"
                 f"{'paper M':>10s}{'ours':>10s}{'diff':>9s}  iterations")
    for name in cmp.wrenches:
        if name not in PAPER:
            continue
        for q in POINTS:
            pF, pM = PAPER_TEXT[name]["wrench"][q]
            F, M, _ = cmp.wrenches[name][q]
            lines.append(f"  {name:9s}{q:6s}{pF:>9s}{F:9.4g}{_rel(F, pF):>9s}{pM:>10s}{M:10.4g}"
                         f"{_rel(M, pM):>9s}  {cmp.iterations[name][q]}")
    if "3-PUU" in PAPER and "Q0" in POINTS:
        c0 = float(PAPER["3-PUU"]["loaded"]["Q0"]["k_tran"][0]) / SCALE["k_tran"]
        lines.append(f"  F is a component, not a norm: at Q0 the paper's own loaded k_tran is "
                     f"isotropic,\n  {c0 * 1e4:.2f}e-4 mm/N, so 0.5 mm needs about {0.5 / c0:.0f} N per "
                     f"axis (paper: 1823 N); a norm would be {math.sqrt(3) * 0.5 / c0:.0f} N.")
    return lines


def _matched_force_lines(cmp: PaperComparison) -> list:
    """The matched-force diagnostic at Q2 (the displacement scaled so that F is the paper's)."""
    lines = ["\nDiagnostic: the loaded mode at Q2 with delta_t scaled so that F equals the "
             "paper's"]
    lines.append(f"  {'robot':9s}{'factor':>7s}{'F':>8s}{'M':>10s}{'paper M':>9s}   "
                 f"{'k_tran':>14s}{'paper':>14s}   {'k_rot':>13s}{'paper':>13s}")
    for name, m in cmp.matched_force.items():
        kt, kr = m["blocks"]["k_tran"], m["blocks"]["k_rot"]
        pt = "/".join(PAPER_TEXT[name]["loaded"]["Q2"]["k_tran"])
        pr = "/".join(PAPER_TEXT[name]["loaded"]["Q2"]["k_rot"])
        lines.append(f"  {name:9s}{m['factor']:7.3f}{m['F']:8.0f}{m['M']:10.4g}"
                     f"{PAPER_TEXT[name]['wrench']['Q2'][1]:>9s}   "
                     f"{kt[0]:7.3g}/{kt[1]:<6.3g}{pt:>14s}   {kr[0]:6.3g}/{kr[1]:<6.3g}{pr:>13s}")
    return lines


def _where(d) -> str:
    """A largest change by loading as text: the change in percent and where (point, block, entry)."""
    where = d["where"]
    return f"{100 * d['change']:+.0f}% ({' '.join(where)})" if where else "-"


def _conclusion_lines(c: dict) -> list:
    """The paper's two conclusions computed from its numbers and from ours."""
    lines = ["\nThe paper's conclusions, computed the same way from its numbers and from ours:"]
    if "rotational_stiffness_ratio" in c:
        r, pr = c["rotational_stiffness_ratio"], c["rotational_stiffness_ratio_paper"]
        lines.append("  1. rotational compliance 3-PUU / 3-PRPaR (diagonal, unloaded): "
                     + ", ".join(f"{q} {r[q]:.1f} (paper {pr[q]:.1f})" for q in POINTS))
    lines.append("  2. largest relative change of a compliance element by loading "
                 "(diagonal entries; any entry):")
    for name, ch in c["loading_change"].items():
        p = c["loading_change_paper"].get(name)
        ours = f"ours {_where(ch['diagonal'])}; {_where(ch['any'])}"
        theirs = f"   paper {_where(p['diagonal'])}; {_where(p['any'])}" if p else ""
        lines.append(f"     {name:8s} {ours}{theirs}")
    return lines


def comparison_json(cmp: PaperComparison) -> dict:
    """A JSON-ready dict of the comparison."""
    def block(v):
        return {"diagonal": v[0], "off_diagonal": v[1], "matrix": np.asarray(v[2]).tolist()}

    doc = {
        "files": cmp.files,
        "displacement": list(DISPLACEMENT),
        "points": {q: list(p) for q, p in POINTS.items()},
        "units": {"k_tran": "1e-4 mm/N", "k_rot": "1e-7 rad/(N mm)", "coupling": "1/N",
                  "F": "N", "M": "N mm"},
        "tables": {name: {mode: {q: {b: {"ours": block(v),
                                         "paper": list(PAPER[name][mode][q][b])
                                         if name in PAPER else None}
                                     for b, v in blocks.items()}
                                 for q, blocks in modes.items()}
                          for mode, modes in comp.items()}
                   for name, comp in cmp.computed.items()},
        "coupling": {name: {mode: {q: M.tolist() for q, M in pts.items()}
                            for mode, pts in modes.items()}
                     for name, modes in cmp.coupling.items()},
        "wrench": {name: {q: {"ours": {"F": F, "M": M, "wrench": W},
                              "paper": {"F": PAPER[name]["wrench"][q][0],
                                        "M": PAPER[name]["wrench"][q][1]} if name in PAPER else None}
                          for q, (F, M, W) in pts.items()}
                   for name, pts in cmp.wrenches.items()},
        "iterations": cmp.iterations,
        "matched_force": {name: {**{k: v for k, v in m.items() if k != "blocks"},
                                 "blocks": {b: block(v) for b, v in m["blocks"].items()}}
                          for name, m in cmp.matched_force.items()},
        "conclusions": cmp.conclusions,
    }
    return doc

