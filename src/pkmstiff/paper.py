"""The paper's application examples (section 5, Tables 1-3), recomputed with the library.

``reproduce()`` evaluates the shipped 3-PUU and 3-PRPaR Orthoglide examples at the paper's points
Q0, Q1, Q2, unloaded and loaded with delta_t = (0.5, 0.5, 0.5, 0, 0, 0), and sets the results beside
the published values. Every computed number comes from the library (``Robot.stiffness``,
``Robot.loaded``); the published numbers are data for comparison only. Also checks numerically
the paper's two conclusions: the parallelograms raise the rotational stiffness roughly tenfold, and
loading changes some compliance elements by tens of percent, more for the 3-PUU.

Run ``pkmstiff paper`` or ``python -m pkmstiff.paper``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

__all__ = ["PAPER", "POINTS", "DISPLACEMENT", "reproduce", "format_report", "PaperComparison",
           "default_examples"]

#: the paper's characteristic points (mm)
POINTS = {"Q0": (0.0, 0.0, 0.0), "Q1": (-73.65, -73.65, -73.65), "Q2": (126.35, 126.35, 126.35)}
#: the paper's loading: a prescribed platform displacement (mm, rad)
DISPLACEMENT = (0.5, 0.5, 0.5, 0.0, 0.0, 0.0)

# Published values. Each 3x3 block of the paper's tables has equal diagonal entries and equal
# off-diagonal entries (cyclic symmetry), stored as (diagonal, off-diagonal); k_tran in 1e-4 mm/N,
# k_rot in 1e-7 rad/(N mm). Table 3: the force and moment components F (N) and M (N mm), equal
# for x, y and z.
PAPER = {
    "3-PUU": {
        "unloaded": {"Q0": {"k_tran": (2.78, 0.0), "k_rot": (20.9, 0.0)},
                     "Q1": {"k_tran": (10.9, 5.5), "k_rot": (24.1, 7.5)},
                     "Q2": {"k_tran": (71.3, -35.0), "k_rot": (25.8, -7.4)}},
        "loaded": {"Q0": {"k_tran": (2.74, -0.02), "k_rot": (16.7, -0.02)},
                   "Q1": {"k_tran": (10.5, 5.3), "k_rot": (22.0, 6.0)},
                   "Q2": {"k_tran": (39.1, -18.9), "k_rot": (15.4, -0.7)}},
        "wrench": {"Q0": (1823.0, -101.0), "Q1": (234.0, 524.0), "Q2": (4104.0, -2525.0)},
    },
    "3-PRPaR": {
        "unloaded": {"Q0": {"k_tran": (2.78, 0.0), "k_rot": (1.94, 0.0)},
                     "Q1": {"k_tran": (9.86, 5.80), "k_rot": (2.06, -0.32)},
                     "Q2": {"k_tran": (21.2, -10.2), "k_rot": (2.65, 1.14)}},
        "loaded": {"Q0": {"k_tran": (2.74, -0.02), "k_rot": (1.88, 0.01)},
                   "Q1": {"k_tran": (9.55, 5.52), "k_rot": (2.05, -0.31)},
                   "Q2": {"k_tran": (16.7, -7.9), "k_rot": (2.50, 1.28)}},
        "wrench": {"Q0": (1823.0, 63.54), "Q1": (248.0, -6045.0), "Q2": (9418.0, 68376.0)},
    },
}
SCALE = {"k_tran": 1e4, "k_rot": 1e7}
EXAMPLE_FILES = {"3-PUU": "orthoglide_3puu.yaml", "3-PRPaR": "orthoglide_3prpar.yaml"}


def default_examples() -> dict:
    """Paths of the shipped example robot files (the repository's ``examples/`` folder)."""
    here = Path(__file__).resolve()
    for base in (here.parents[2] / "examples", Path.cwd() / "examples"):
        if (base / EXAMPLE_FILES["3-PUU"]).exists():
            return {k: base / v for k, v in EXAMPLE_FILES.items()}
    from .errors import PkmstiffError

    raise PkmstiffError("cannot find the example robot files; pass --puu and --prpar")


def _block_values(C, block):
    """(diagonal mean, off-diagonal mean) of a 3x3 block of the compliance, scaled like the paper."""
    b = slice(0, 3) if block == "k_tran" else slice(3, 6)
    M = np.asarray(C)[b, b] * SCALE[block]
    off = M[~np.eye(3, dtype=bool)]
    return float(np.mean(np.diag(M))), float(np.mean(off)), M


@dataclass
class PaperComparison:
    """Computed values beside the paper's, per robot, mode (unloaded/loaded) and point.

    computed[robot][mode][point][block] = (diag, off, 3x3 matrix) in the paper's scaled units;
    wrenches[robot][point] = (F, M) components (mean over x, y, z) and the full 6-vector;
    conclusions: dict of the two checks.
    """

    computed: dict = field(default_factory=dict)
    wrenches: dict = field(default_factory=dict)
    iterations: dict = field(default_factory=dict)
    conclusions: dict = field(default_factory=dict)
    files: dict = field(default_factory=dict)


def reproduce(files: dict | None = None, *, method: str = "newton") -> PaperComparison:
    """Recompute Tables 1-3 with the robot files ``files`` ({"3-PUU": path, "3-PRPaR": path};
    default the shipped examples)."""
    from .robotfile import load

    files = files or default_examples()
    out = PaperComparison(files={k: str(v) for k, v in files.items()})
    points = np.array(list(POINTS.values()))
    for name, path in files.items():
        robot = load(path)
        posture = robot.posture(points)
        unloaded = robot.stiffness(posture).compliance
        loaded = robot.loaded(posture, displacement=DISPLACEMENT, method=method)
        C_loaded = loaded.compliance
        comp = {"unloaded": {}, "loaded": {}}
        out.wrenches[name], out.iterations[name] = {}, {}
        for i, q in enumerate(POINTS):
            comp["unloaded"][q] = {b: _block_values(unloaded[i], b) for b in SCALE}
            comp["loaded"][q] = {b: _block_values(C_loaded[i], b) for b in SCALE}
            W = loaded.wrench[i]
            out.wrenches[name][q] = (float(np.mean(W[:3])), float(np.mean(W[3:])), W.tolist())
            out.iterations[name][q] = int(loaded.iterations[i])
        out.computed[name] = comp
    out.conclusions = _conclusions(out)
    return out


def _conclusions(cmp: PaperComparison) -> dict:
    """The paper's two conclusions, checked on the computed values."""
    res = {}
    if {"3-PUU", "3-PRPaR"} <= set(cmp.computed):
        ratios = {q: cmp.computed["3-PUU"]["unloaded"][q]["k_rot"][0]
                  / cmp.computed["3-PRPaR"]["unloaded"][q]["k_rot"][0] for q in POINTS}
        res["rotational_stiffness_ratio"] = ratios
    change = {}
    for name, comp in cmp.computed.items():
        worst = 0.0
        for q in POINTS:
            for b in SCALE:
                M0, M1 = comp["unloaded"][q][b][2], comp["loaded"][q][b][2]
                big = np.abs(M0) > 1e-3 * np.abs(M0).max()
                worst = max(worst, float(np.max(np.abs(M1[big] / M0[big] - 1.0))))
        change[name] = worst
    res["largest_relative_change_by_loading"] = change
    return res


def _rel(ours, paper):
    if paper == 0:
        return "    -  "
    return f"{100 * (ours / paper - 1):+6.1f}%"


def format_report(cmp: PaperComparison) -> str:
    """Tables 1-3 side by side with the paper's values and the relative differences."""
    lines = ["Reproduction of the paper's Tables 1-3 (Pashkevich, Klimchik, Chablat, Wenger)",
             f"delta_t = {DISPLACEMENT}; blocks as (diagonal, off-diagonal) of the 3x3 blocks;",
             "k_tran in 1e-4 mm/N, k_rot in 1e-7 rad/(N mm); ours = this library with the files:"]
    lines += [f"  {k}: {v}" for k, v in cmp.files.items()]
    for t, name in enumerate(cmp.computed, start=1):
        lines.append(f"\nTable {t}: {name}")
        lines.append(f"  {'mode':9s}{'point':6s}{'block':8s}{'paper diag':>11s}{'ours':>9s}{'diff':>9s}"
                     f"{'paper off':>11s}{'ours':>9s}{'diff':>9s}")
        for mode in ("unloaded", "loaded"):
            for q in POINTS:
                for b in SCALE:
                    pd, po = PAPER[name][mode][q][b]
                    od, oo, _ = cmp.computed[name][mode][q][b]
                    lines.append(f"  {mode:9s}{q:6s}{b:8s}{pd:11.3g}{od:9.3g}{_rel(od, pd):>9s}"
                                 f"{po:11.3g}{oo:9.3g}{_rel(oo, po):>9s}")
    lines.append("\nTable 3: wrench components of the loaded mode (F in N, M in N mm, each of x, y, z)")
    lines.append(f"  {'robot':9s}{'point':6s}{'paper F':>10s}{'ours':>10s}{'diff':>9s}"
                 f"{'paper M':>10s}{'ours':>10s}{'diff':>9s}  iterations")
    for name in cmp.wrenches:
        for q in POINTS:
            pF, pM = PAPER[name]["wrench"][q]
            F, M, _ = cmp.wrenches[name][q]
            lines.append(f"  {name:9s}{q:6s}{pF:10.4g}{F:10.4g}{_rel(F, pF):>9s}{pM:10.4g}{M:10.4g}"
                         f"{_rel(M, pM):>9s}  {cmp.iterations[name][q]}")
    c = cmp.conclusions
    lines.append("\nConclusions checked on our numbers:")
    if "rotational_stiffness_ratio" in c:
        r = c["rotational_stiffness_ratio"]
        paper_r = {q: PAPER["3-PUU"]["unloaded"][q]["k_rot"][0]
                   / PAPER["3-PRPaR"]["unloaded"][q]["k_rot"][0] for q in POINTS}
        lines.append("  1. rotational compliance 3-PUU / 3-PRPaR (diagonal): "
                     + ", ".join(f"{q} {r[q]:.1f} (paper {paper_r[q]:.1f})" for q in POINTS))
    ch = c["largest_relative_change_by_loading"]
    lines.append("  2. largest relative change of a compliance element by loading: "
                 + ", ".join(f"{k} {100 * v:.0f}%" for k, v in ch.items()))
    return "\n".join(lines)


def comparison_json(cmp: PaperComparison) -> dict:
    """A JSON-ready dict of the comparison."""
    def block(v):
        return {"diagonal": v[0], "off_diagonal": v[1], "matrix": np.asarray(v[2]).tolist()}

    return {
        "files": cmp.files,
        "displacement": list(DISPLACEMENT),
        "tables": {name: {mode: {q: {b: {"ours": block(v), "paper": list(PAPER[name][mode][q][b])}
                                     for b, v in blocks.items()}
                                 for q, blocks in modes.items()}
                          for mode, modes in comp.items()}
                   for name, comp in cmp.computed.items()},
        "wrench": {name: {q: {"ours": {"F": F, "M": M, "wrench": W},
                              "paper": {"F": PAPER[name]["wrench"][q][0],
                                        "M": PAPER[name]["wrench"][q][1]}}
                          for q, (F, M, W) in pts.items()}
                   for name, pts in cmp.wrenches.items()},
        "conclusions": cmp.conclusions,
    }


def main(argv=None) -> int:  # pragma: no cover - thin wrapper, tested through the CLI
    from .cli import main as cli_main

    return cli_main(["paper"] + list(argv or []))


if __name__ == "__main__":  # pragma: no cover
    import sys

    sys.exit(main(sys.argv[1:]))
