"""The paper's application examples (section 5, Tables 1-3), recomputed with the library.

Two parts:

* :func:`reproduce` evaluates the shipped 3-PUU and 3-PRPaR Orthoglide examples at the paper's points
  Q0, Q1, Q2, unloaded and loaded with delta_t = (0.5, 0.5, 0.5, 0, 0, 0), and sets the results beside
  the published values (:func:`format_report`, :func:`comparison_json`). Every computed number comes
  from the library (``Robot.stiffness``, ``Robot.loaded``); the published numbers are data for
  comparison only. It also checks the paper's two conclusions numerically (the parallelograms raise
  the rotational stiffness roughly tenfold; loading changes some compliance elements by tens of
  percent, more for the 3-PUU) and runs two diagnostics that explain the deviations (the wrench at
  Q2 with the displacement scaled to the paper's force; the principal compliances along and across
  the loading direction).
* :func:`identify_paper` re-identifies the examples' unknown physical parameters from the paper's
  **unloaded** compliance blocks only (Table 1 and Table 2, unloaded rows), jointly for both robots
  (the actuators, feet, leg length and platform are shared; the 3-PRPaR's bars have half the 3-PUU
  limb's cross-section area) by one :func:`pkmstiff.identify.identify` over both robots
  (``targets=``) and, per robot, the same ``identify`` on that robot alone
  (:attr:`PaperFit.per_robot`).

Run ``pkmstiff paper`` (``--identify`` for the fit) or ``python -m pkmstiff.paper``.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field
from decimal import Decimal
from pathlib import Path

import numpy as np

__all__ = ["PAPER", "PAPER_TEXT", "POINTS", "DISPLACEMENT", "SCALE", "reproduce", "format_report",
           "comparison_json", "PaperComparison", "default_examples", "paper_measurements",
           "FitParameter", "FIT_PARAMETERS", "OPTIONAL_PARAMETERS", "FOOT_OFFSET", "FIT_START",
           "FIXED_PARAMETERS", "identify_paper", "PaperFit", "paper_rounding", "mirror_robot_dict"]

#: the paper's characteristic points (mm)
POINTS = {"Q0": (0.0, 0.0, 0.0), "Q1": (-73.65, -73.65, -73.65), "Q2": (126.35, 126.35, 126.35)}
#: the paper's loading: a prescribed platform displacement (mm, rad)
DISPLACEMENT = (0.5, 0.5, 0.5, 0.0, 0.0, 0.0)
#: the direction of the paper's points and of its loading
DIAGONAL = np.ones(3) / math.sqrt(3.0)

# Published values, as printed (so that the rounding of each number is known). Each 3x3 block of
# the paper's tables has equal diagonal entries and equal off-diagonal entries (cyclic symmetry),
# stored as (diagonal, off-diagonal); k_tran in 1e-4 mm/N, k_rot in 1e-7 rad/(N mm). Table 3: the
# force and moment components F (N) and M (N mm), equal for x, y and z.
PAPER_TEXT = {
    "3-PUU": {
        "unloaded": {"Q0": {"k_tran": ("2.78", "0"), "k_rot": ("20.9", "0")},
                     "Q1": {"k_tran": ("10.9", "5.5"), "k_rot": ("24.1", "7.5")},
                     "Q2": {"k_tran": ("71.3", "-35.0"), "k_rot": ("25.8", "-7.4")}},
        "loaded": {"Q0": {"k_tran": ("2.74", "-0.02"), "k_rot": ("16.7", "-0.02")},
                   "Q1": {"k_tran": ("10.5", "5.3"), "k_rot": ("22.0", "6.0")},
                   "Q2": {"k_tran": ("39.1", "-18.9"), "k_rot": ("15.4", "-0.7")}},
        "wrench": {"Q0": ("1823", "-101"), "Q1": ("234", "524"), "Q2": ("4104", "-2525")},
    },
    "3-PRPaR": {
        "unloaded": {"Q0": {"k_tran": ("2.78", "0"), "k_rot": ("1.94", "0")},
                     "Q1": {"k_tran": ("9.86", "5.80"), "k_rot": ("2.06", "-0.32")},
                     "Q2": {"k_tran": ("21.2", "-10.2"), "k_rot": ("2.65", "1.14")}},
        "loaded": {"Q0": {"k_tran": ("2.74", "-0.02"), "k_rot": ("1.88", "0.01")},
                   "Q1": {"k_tran": ("9.55", "5.52"), "k_rot": ("2.05", "-0.31")},
                   "Q2": {"k_tran": ("16.7", "-7.9"), "k_rot": ("2.50", "1.28")}},
        "wrench": {"Q0": ("1823", "63.54"), "Q1": ("248", "-6045"), "Q2": ("9418", "68376")},
    },
}


def _numbers(tree):
    if isinstance(tree, dict):
        return {k: _numbers(v) for k, v in tree.items()}
    return tuple(float(s) for s in tree)


#: the same values as floats
PAPER = _numbers(PAPER_TEXT)
SCALE = {"k_tran": 1e4, "k_rot": 1e7}
EXAMPLE_FILES = {"3-PUU": "orthoglide_3puu.yaml", "3-PRPaR": "orthoglide_3prpar.yaml"}
MODES = ("unloaded", "loaded")


def paper_rounding(text: str) -> float:
    """Half a unit of the last printed digit of a published number (its rounding error); 0 for an
    exact zero (the paper's zeros are the cyclic symmetry's, not rounded values)."""
    if float(text) == 0.0:
        return 0.0
    return 0.5 * 10.0 ** Decimal(text).as_tuple().exponent


def default_examples() -> dict:
    """Paths of the shipped example robot files (the repository's ``examples/`` folder)."""
    here = Path(__file__).resolve()
    for base in (here.parents[2] / "examples", Path.cwd() / "examples"):
        if (base / EXAMPLE_FILES["3-PUU"]).exists() and (base / EXAMPLE_FILES["3-PRPaR"]).exists():
            return {k: base / v for k, v in EXAMPLE_FILES.items()}
    from .errors import PkmstiffError

    raise PkmstiffError("cannot find the example robot files; pass --puu and --prpar")


def _block_values(C, block):
    """(diagonal mean, off-diagonal mean, 3x3 block) of a compliance, scaled like the paper."""
    b = slice(0, 3) if block == "k_tran" else slice(3, 6)
    M = np.asarray(C)[b, b] * SCALE[block]
    off = M[~np.eye(3, dtype=bool)]
    return float(np.mean(np.diag(M))), float(np.mean(off)), M


def _principal(diag, off):
    """Eigenvalues of a symmetric circulant 3x3 block (a on the diagonal, b off it): along the
    diagonal direction (1, 1, 1) a + 2b, across it (twice) a - b."""
    return diag + 2.0 * off, diag - off


# =================================================================================================
# The other hand: reflection through the plane y = z
# =================================================================================================
_SWAP = {"tx": "tx", "ty": "tz", "tz": "ty", "rx": "rx", "ry": "rz", "rz": "ry"}


def _angle_value(v):
    """A robot-file angle (number in rad or a 'deg'/'rad' string) in rad."""
    if isinstance(v, str):
        t = v.strip()
        if t.endswith("deg"):
            return math.radians(float(t[:-3]))
        if t.endswith("rad"):
            return float(t[:-3])
        return float(t)
    return float(v)


def _mirror_transform(tr):
    """A TRANSFORM reflected through y = z: M T M with M the swap of y and z (translations along y
    and z swap, a rotation about x changes sign, about y becomes about z with the opposite angle)."""
    if tr is None:
        return None
    if isinstance(tr, list):
        return [_mirror_transform(t) for t in tr]
    if isinstance(tr, dict) and "matrix" in tr:
        T = np.array(tr["matrix"], dtype=float)
        P = np.diag([1.0, 1.0, 1.0, 1.0])[[0, 2, 1, 3]]
        return {"matrix": (P @ T @ P).tolist()}
    (key, value), = tr.items()
    if key[0] == "t":
        return {_SWAP[key]: value}
    return {_SWAP[key]: -_angle_value(value)}


def _mirror_spring(spring):
    from .errors import ModelError

    s = copy.deepcopy(spring)
    for kind in ("stiffness", "compliance"):
        if kind in s:
            D = np.diag([1.0, 1.0, 1.0, -1.0, -1.0, -1.0])[[0, 2, 1, 3, 5, 4]]
            s[kind] = (D @ np.array(s[kind], dtype=float) @ D.T).tolist()
    if "beam" in s:
        s["beam"] = _mirror_beam(s["beam"])
    if "multibeam" in s:
        s["multibeam"] = [{"beam": _mirror_beam(it["beam"])} if "beam" in it
                          else {"fixed": _mirror_transform(it["fixed"])} for it in s["multibeam"]]
    if "file" in s:
        raise ModelError("mirror: a spring read from a file cannot be mirrored here")
    return s


def _mirror_beam(beam):
    # every section kind is symmetric about its own axes, so the mirror image of a section whose
    # axes are turned by phi from (y, z) is the section turned by 90 deg - phi
    b = dict(beam)
    b["rotation"] = math.pi / 2 - _angle_value(b.get("rotation", 0.0))
    return b


def mirror_robot_dict(data: dict) -> dict:
    """The mirror image of a robot file's dict, reflected through the world plane y = z.

    The reflection maps each chain onto a chain of right-handed frames (``M T M``, M the swap of
    y and z), so the result is an ordinary robot file: translations along y and z swap, rotations
    about y and z swap and change sign, joint axes swap, beam sections turn by ``90 deg - phi``,
    6x6 matrices transform as twists (``(v, w) -> (M v, -M w)``), parallelogram axes swap. Its
    compliance at ``M p`` is ``D C D^T``, ``D = blockdiag(M, -M)``: for the Orthoglide points
    (x = y = z) the paper's k_tran and k_rot blocks (diagonal and off-diagonal means) are the same,
    the force F is the same and the moment M changes sign. Used to check that the handedness of
    the examples is not determined by the paper's Tables 1-2 (``pkmstiff paper --mirror``).
    """
    out = copy.deepcopy(data)
    out["name"] = f"{data.get('name', 'robot')} (mirror image)"
    out["springs"] = {k: _mirror_spring(v) for k, v in data.get("springs", {}).items()}
    done = {}
    for chain in out["chains"]:
        for key in ("base", "tool"):
            if key in chain:
                chain[key] = _mirror_transform(chain[key])
        els = chain["elements"]
        if id(els) in done:               # a YAML alias: mirror the shared list once
            chain["elements"] = done[id(els)]
            continue
        new = []
        for e in els:
            e = copy.deepcopy(e)
            if "fixed" in e:
                e["fixed"] = _mirror_transform(e["fixed"])
            for key in ("actuator", "spring1"):
                if key in e:
                    rot = e[key][0] == "r"
                    e[key] = _SWAP[e[key]]
                    if rot and "initial" in e:
                        e["initial"] = -_angle_value(e["initial"])
            if "passive" in e:
                axes = e["passive"]
                e["passive"] = _SWAP[axes] if isinstance(axes, str) else [_SWAP[a] for a in axes]
                if "initial" in e:
                    ini = e["initial"] if isinstance(e["initial"], list) else [e["initial"]]
                    ax = [axes] if isinstance(axes, str) else axes
                    ini = [-_angle_value(v) if a[0] == "r" else v for a, v in zip(ax, ini)]
                    e["initial"] = ini if isinstance(e["initial"], list) else ini[0]
            if "parallelogram" in e:
                e["parallelogram"]["axis"] = _SWAP[e["parallelogram"]["axis"]]
                if "initial" in e:
                    e["initial"] = -_angle_value(e["initial"])
            new.append(e)
        done[id(els)] = new
        chain["elements"] = new
    return out


# =================================================================================================
# Tables 1-3
# =================================================================================================
@dataclass
class PaperComparison:
    """Computed values beside the paper's, per robot, mode (unloaded/loaded) and point.

    computed[robot][mode][point][block] = (diag, off, 3x3 matrix) in the paper's scaled units;
    wrenches[robot][point] = (F, M) components (mean over x, y, z) and the full 6-vector;
    coupling[robot][mode][point] = the 3x3 coupling block C[0:3, 3:6] in 1/N (the paper does not
    print it); iterations[robot][point] of the loaded solve;
    conclusions: the paper's two conclusions computed from our numbers and from the paper's;
    matched_force[robot]: the diagnostic at Q2 (displacement scaled so that F is the paper's);
    files: the robot files used.
    """

    computed: dict = field(default_factory=dict)
    wrenches: dict = field(default_factory=dict)
    coupling: dict = field(default_factory=dict)
    iterations: dict = field(default_factory=dict)
    conclusions: dict = field(default_factory=dict)
    matched_force: dict = field(default_factory=dict)
    files: dict = field(default_factory=dict)


def reproduce(files: dict | None = None, *, method: str = "newton", diagnostics: bool = True,
              mirror: bool = False) -> PaperComparison:
    """Recompute Tables 1-3 with the robot files ``files`` ({"3-PUU": path, "3-PRPaR": path};
    default the shipped examples; either may be left out). ``diagnostics=False`` skips the
    matched-force run at Q2; ``mirror=True`` uses the mirror images of the files
    (:func:`mirror_robot_dict`)."""
    from .robotfile import load, robot_from_dict

    files = files or default_examples()
    out = PaperComparison(files={k: str(v) + (" (mirror image)" if mirror else "")
                                 for k, v in files.items()})
    points = np.array(list(POINTS.values()))
    for name, path in files.items():
        if mirror:
            from .robotfile import read_robot_dict  # the reader's limits apply

            data = read_robot_dict(path)
            robot = robot_from_dict(mirror_robot_dict(data), source=str(path))
        else:
            robot = load(path)
        posture = robot.posture(points)
        unloaded = robot.stiffness(posture).compliance
        loaded = robot.loaded(posture, displacement=DISPLACEMENT, method=method)
        C_loaded = loaded.compliance
        comp = {"unloaded": {}, "loaded": {}}
        coup = {"unloaded": {}, "loaded": {}}
        out.wrenches[name], out.iterations[name] = {}, {}
        for i, q in enumerate(POINTS):
            comp["unloaded"][q] = {b: _block_values(unloaded[i], b) for b in SCALE}
            comp["loaded"][q] = {b: _block_values(C_loaded[i], b) for b in SCALE}
            coup["unloaded"][q] = unloaded[i][:3, 3:].copy()
            coup["loaded"][q] = C_loaded[i][:3, 3:].copy()
            W = loaded.wrench[i]
            out.wrenches[name][q] = (float(np.mean(W[:3])), float(np.mean(W[3:])), W.tolist())
            out.iterations[name][q] = int(loaded.iterations[i])
        out.computed[name] = comp
        out.coupling[name] = coup
        if diagnostics and name in PAPER:
            out.matched_force[name] = _matched_force(robot, posture, out.wrenches[name], name,
                                                     method)
    out.conclusions = _conclusions(out)
    return out


def _matched_force(robot, posture, wrenches, name, method, point="Q2"):
    """The loaded mode at ``point`` with the paper's displacement scaled so that our force
    component equals the paper's F: separates the loaded-mode formulation from the unloaded
    stiffness along the loading direction, which sets the wrench of a prescribed displacement."""
    from .posture import Posture

    i = list(POINTS).index(point)
    F_paper = PAPER[name]["wrench"][point][0]
    sub = Posture(robot, posture.position[i:i + 1], posture.rotation[i:i + 1],
                  tuple(v[i:i + 1] for v in posture.variables), posture.residual[i:i + 1],
                  posture.iterations, posture.reachable[i:i + 1], (1,))

    def solve(f):
        res = robot.loaded(sub, displacement=np.array(DISPLACEMENT) * f, method=method)
        return res, float(np.mean(res.wrench[0][:3]))

    # secant iterations on the displacement factor: F(factor) = F_paper (F is monotonic here)
    f0, F0 = 1.0, wrenches[point][0]
    f1 = F_paper / F0
    res, F1 = solve(f1)
    for _ in range(8):
        if abs(F1 - F_paper) <= 1e-4 * abs(F_paper) or F1 == F0:
            break
        f0, F0, f1 = f1, F1, f1 + (F_paper - F1) * (f1 - f0) / (F1 - F0)
        res, F1 = solve(f1)
    factor = f1
    d = np.array(DISPLACEMENT) * factor
    W = res.wrench[0]
    C = res.compliance[0]
    return {"point": point, "factor": float(factor), "displacement": d.tolist(),
            "F": float(np.mean(W[:3])), "M": float(np.mean(W[3:])),
            "blocks": {b: _block_values(C, b) for b in SCALE}}


def _largest_change(before, after, diagonal_only):
    """Largest |after / before - 1| over the entries of the 3x3 blocks (diagonal only or every
    entry that is not zero by symmetry) at all points, and where."""
    worst, where = 0.0, None
    for q in POINTS:
        for b in SCALE:
            d0, o0 = before[q][b][:2]
            d1, o1 = after[q][b][:2]
            pairs = [(d0, d1, "diag")] + ([] if diagonal_only else [(o0, o1, "off")])
            for v0, v1, kind in pairs:
                if abs(v0) <= 1e-9 * abs(d0):
                    continue
                ch = v1 / v0 - 1.0
                if abs(ch) > abs(worst):
                    worst, where = ch, (q, b, kind)
    return float(worst), where


def _paper_blocks(name, mode):
    return {q: {b: (*PAPER[name][mode][q][b], None) for b in SCALE} for q in POINTS}


def _conclusions(cmp: PaperComparison) -> dict:
    """The paper's two conclusions, from our numbers and from the paper's (the same formulas)."""
    res = {}
    if {"3-PUU", "3-PRPaR"} <= set(cmp.computed):
        ours = {q: cmp.computed["3-PUU"]["unloaded"][q]["k_rot"][0]
                / cmp.computed["3-PRPaR"]["unloaded"][q]["k_rot"][0] for q in POINTS}
        paper = {q: PAPER["3-PUU"]["unloaded"][q]["k_rot"][0]
                 / PAPER["3-PRPaR"]["unloaded"][q]["k_rot"][0] for q in POINTS}
        res["rotational_stiffness_ratio"] = ours
        res["rotational_stiffness_ratio_paper"] = paper
    change, change_paper = {}, {}
    for name, comp in cmp.computed.items():
        change[name] = {}
        for key, diag in (("diagonal", True), ("any", False)):
            v, where = _largest_change(comp["unloaded"], comp["loaded"], diag)
            change[name][key] = {"change": v, "where": list(where) if where else None}
        if name in PAPER:
            change_paper[name] = {}
            for key, diag in (("diagonal", True), ("any", False)):
                v, where = _largest_change(_paper_blocks(name, "unloaded"),
                                           _paper_blocks(name, "loaded"), diag)
                change_paper[name][key] = {"change": v, "where": list(where) if where else None}
    res["largest_relative_change_by_loading"] = {k: v["any"]["change"] for k, v in change.items()}
    res["loading_change"] = change
    res["loading_change_paper"] = change_paper
    return res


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
    lines.append("\nPrincipal compliances of the k_tran blocks: along the diagonal (1,1,1) = the")
    lines.append("loading direction (diag + 2 off) and across it (diag - off), paper vs ours:")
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
    lines.append("\nChange by loading, loaded/unloaded - 1 (the loaded mode's own effect, free of the")
    lines.append("unloaded fit error; a paper zero unloaded: the loaded value, relative to the diagonal):")
    lines.append(f"  {'robot':9s}{'point':6s}{'block':8s}{'paper diag':>11s}{'ours':>8s}"
                 f"{'paper off':>11s}{'ours':>8s}")

    def change(u, ld, ref):
        if u == 0.0 or abs(u) <= 1e-9 * abs(ref):
            return f"{100 * ld / ref:+.1f}%*"
        return f"{100 * (ld / u - 1):+.1f}%"
    for name in cmp.computed:
        if name not in PAPER:
            continue
        for q in POINTS:
            for b in SCALE:
                pu, pl = PAPER[name]["unloaded"][q][b], PAPER[name]["loaded"][q][b]
                ou, ol = cmp.computed[name]["unloaded"][q][b], cmp.computed[name]["loaded"][q][b]
                lines.append(f"  {name:9s}{q:6s}{b:8s}{change(pu[0], pl[0], pu[0]):>11s}"
                             f"{change(ou[0], ol[0], ou[0]):>8s}{change(pu[1], pl[1], pu[0]):>11s}"
                             f"{change(ou[1], ol[1], ou[0]):>8s}")
    lines.append("\nTable 3: wrench of the loaded mode, components (each of x, y, z; F in N, M in N mm)")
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
    if cmp.matched_force:
        lines.append("\nDiagnostic: the loaded mode at Q2 with delta_t scaled so that F equals the "
                     "paper's")
        lines.append(f"  {'robot':9s}{'factor':>7s}{'F':>8s}{'M':>10s}{'paper M':>9s}   "
                     f"{'k_tran':>14s}{'paper':>14s}   {'k_rot':>13s}{'paper':>13s}")
        for name, m in cmp.matched_force.items():
            kt, kr = m["blocks"]["k_tran"], m["blocks"]["k_rot"]
            pt = "/".join(PAPER_TEXT[name]["loaded"]["Q2"]["k_tran"])
            pr = "/".join(PAPER_TEXT[name]["loaded"]["Q2"]["k_rot"])
            lines.append(f"  {name:9s}{m['factor']:7.3f}{m['F']:8.0f}{m['M']:10.4g}"
                         f"{PAPER_TEXT[name]['wrench']['Q2'][1]:>9s}   "
                         f"{kt[0]:7.3g}/{kt[1]:<6.3g}{pt:>14s}   {kr[0]:6.3g}/{kr[1]:<6.3g}{pr:>13s}")
    c = cmp.conclusions
    lines.append("\nThe paper's conclusions, computed the same way from its numbers and from ours:")
    if "rotational_stiffness_ratio" in c:
        r, pr = c["rotational_stiffness_ratio"], c["rotational_stiffness_ratio_paper"]
        lines.append("  1. rotational compliance 3-PUU / 3-PRPaR (diagonal, unloaded): "
                     + ", ".join(f"{q} {r[q]:.1f} (paper {pr[q]:.1f})" for q in POINTS))
    lines.append("  2. largest relative change of a compliance element by loading "
                 "(diagonal entries; any entry):")
    for name, ch in c["loading_change"].items():
        p = c["loading_change_paper"].get(name)

        def fmt(d):
            where = d["where"]
            return f"{100 * d['change']:+.0f}% ({' '.join(where)})" if where else "-"
        ours = f"ours {fmt(ch['diagonal'])}; {fmt(ch['any'])}"
        theirs = f"   paper {fmt(p['diagonal'])}; {fmt(p['any'])}" if p else ""
        lines.append(f"     {name:8s} {ours}{theirs}")
    return "\n".join(lines)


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


# =================================================================================================
# Identification from the unloaded rows of Tables 1 and 2
# =================================================================================================
@dataclass(frozen=True)
class FitParameter:
    """One physical parameter of the joint fit.

    paths: {robot: ((path, factor), ...)}: the number at ``path`` in that robot's file is
    ``factor * value`` (paths of one robot are tied; a YAML alias shares a value between chains).
    bounds: (lower, upper) in ``unit`` (the fit is in log p, so p stays positive).
    """

    name: str
    unit: str
    paths: dict
    bounds: tuple
    note: str = ""


_BAR = 1.0 / math.sqrt(2.0)   # bar diameter / limb diameter: half the cross-section area

#: the parameters identified from the paper's unloaded rows (paths in the shipped examples)
FIT_PARAMETERS = (
    FitParameter("actuator stiffness", "N/mm",
                 {"3-PUU": (("chains[0].elements[0].stiffness", 1.0),),
                  "3-PRPaR": (("chains[0].elements[0].stiffness", 1.0),)},
                 (1e3, 1e5), "servo loop and screw transmission of a machine-tool axis"),
    FitParameter("foot length", "mm",
                 {"3-PUU": (("chains[0].elements[1].fixed[1].tx", 1.0), ("springs.foot.beam.length", 1.0)),
                  "3-PRPaR": (("chains[0].elements[1].fixed[1].tx", 1.0), ("springs.foot.beam.length", 1.0))},
                 (20.0, 400.0), "foot arm along the actuator axis (geometry and beam length tied)"),
    FitParameter("foot depth", "mm",
                 {"3-PUU": (("springs.foot.beam.section.rectangle.height", 1.0),),
                  "3-PRPaR": (("springs.foot.beam.section.rectangle.height", 1.0),)},
                 (5.0, 100.0), "foot section along the foot's offset"),
    FitParameter("foot thickness", "mm",
                 {"3-PUU": (("springs.foot.beam.section.rectangle.width", 1.0),),
                  "3-PRPaR": (("springs.foot.beam.section.rectangle.width", 1.0),)},
                 (5.0, 100.0), "foot section along the first joint axis"),
    FitParameter("leg diameter", "mm",
                 {"3-PUU": (("springs.leg.beam.section.circle.diameter", 1.0),),
                  "3-PRPaR": (("springs.bar.beam.section.circle.diameter", _BAR),)},
                 (8.0, 40.0), "3-PUU limb; each 3-PRPaR bar has 1/sqrt(2) of it (half the area)"),
    FitParameter("platform offset", "mm",
                 {"3-PUU": (("chains[0].elements[8].fixed.tx", 1.0),),
                  "3-PRPaR": (("chains[0].elements[7].fixed.tx", 1.0),)},
                 (10.0, 100.0), "platform joint centre to the tool point"),
    FitParameter("parallelogram width", "mm",
                 {"3-PRPaR": (("chains[0].elements[5].parallelogram.width", 1.0),)},
                 (20.0, 300.0), "distance between the parallelogram's bars"),
)

#: the foot offset (leg line to actuator axis: the base offset of the three chains and the foot's
#: rigid offset arm, tied), held fixed in the shipped fit; ``pkmstiff paper --identify
#: --free-offset`` frees it to show that it is not identifiable
FOOT_OFFSET = FitParameter(
    "foot offset", "mm",
    {r: (("chains[0].base.tz", 1.0), ("chains[1].base[2].tz", 1.0), ("chains[2].base[2].tz", 1.0),
         ("chains[0].elements[3].fixed[1].tz", -1.0)) for r in ("3-PUU", "3-PRPaR")},
    (20.0, 200.0), "leg line to actuator axis (base offsets and the foot's offset arm tied)")
OPTIONAL_PARAMETERS = (FOOT_OFFSET,)

#: the documented neutral start of the fit (the plausible guesses the examples had before)
FIT_START = {"actuator stiffness": 4391.33, "foot length": 100.0, "foot depth": 40.0,
             "foot thickness": 30.0, "leg diameter": 15.6, "platform offset": 30.0,
             "parallelogram width": 60.0, "foot offset": 80.0}

#: held fixed: not identifiable from the unloaded blocks (or given by the paper); for the report
FIXED_PARAMETERS = (
    ("leg length", "310.25 mm", "given by the paper (joint centre to joint centre, both robots)"),
    ("foot offset", "80 mm", "leg line to actuator axis; freed (--free-offset) it lowers the rms "
                             "only to 1.5 %, trades with the actuator stiffness and the foot arm "
                             "(correlations 0.99) and drives the actuator stiffness to its bound"),
    ("foot offset arm", "rigid", "its compliance is not separable from the foot arm's"),
    ("material", "aluminium, E = 70000 N/mm2, G = 26000 N/mm2",
     "only E x section is determined; E and the section dimensions trade exactly"),
    ("joint axes", "U joints / R joints along the world axes, legs along the actuator axes at Q0",
     "the Orthoglide's geometry"),
    ("handedness", "chain x: offset along +z, first joint axis along y",
     "not determined by Tables 1-2: the mirror image (pkmstiff paper --mirror) has the same "
     "unloaded blocks, the same loaded blocks and F to 0.1 %, and opposite moments M; this hand "
     "gives M the paper's sign at Q1 and Q2 (the one choice informed by Table 3)"),
)


def paper_measurements(robot: str, mode: str = "unloaded") -> list:
    """The paper's compliance blocks of ``robot`` ("3-PUU" or "3-PRPaR") in ``mode`` at Q0, Q1, Q2
    as :func:`pkmstiff.identify.compliance_measurement` objects (translational and rotational
    blocks, in mm/N and rad/(N mm); the residuals are relative to each block's largest entry)."""
    from .identify import compliance_measurement

    out = []
    for q, at in POINTS.items():
        blocks = {}
        for b in SCALE:
            d, o = PAPER[robot][mode][q][b]
            blocks[b] = (np.full((3, 3), o) + np.eye(3) * (d - o)) / SCALE[b]
        out.append(compliance_measurement(at, translational=blocks["k_tran"],
                                          rotational=blocks["k_rot"], name=f"{robot} {q}"))
    return out


@dataclass
class PaperFit:
    """Result of :func:`identify_paper`.

    parameters: per parameter a dict (name, unit, bounds, start, value, std_error, interval,
    relative_std_error, identifiable, at_bound, note); values {name: value};
    singular_values, condition_number, correlation of the column-scaled Jacobian of the joint fit;
    rms (all residuals), rms_by_robot, s, dof; residuals[robot] = per point and block the rms of
    the relative residuals; tables[robot] = the fitted blocks (diag, off) beside the paper's;
    per_robot[robot] = the library's :class:`pkmstiff.identify.IdentificationResult` of that
    robot's parameters from its own table only, started at the joint values (None if not run);
    data[robot] = the fitted robot dicts; shipped[robot] = the values in the files given;
    nfev = model evaluations in all (each evaluates both robots); identification = the joint fit's
    :class:`pkmstiff.identify.IdentificationResult` (its ``targets`` hold each robot's fit).
    """

    parameters: list
    values: dict
    singular_values: np.ndarray
    condition_number: float
    correlation: np.ndarray
    rms: float
    rms_by_robot: dict
    initial_rms: float
    s: float
    dof: int
    confidence: float
    residuals: dict
    tables: dict
    shipped: dict
    per_robot: dict
    data: dict
    nfev: int
    warnings: list
    identification: object = None

    def summary(self) -> str:
        pct = f"{100 * self.confidence:g}%"
        out = ["Joint identification of both Orthoglide examples from the paper's unloaded compliance",
               "blocks only (Table 1 and Table 2, unloaded rows; 2 x 3 points x 2 blocks x 6 entries);",
               "residuals relative to each block's largest entry, as pkmstiff.identify does.",
               f"{self.nfev} model evaluations; rms relative residual {self.rms:.4f} (start "
               f"{self.initial_rms:.4f}); 3-PUU {self.rms_by_robot.get('3-PUU', math.nan):.4f}, "
               f"3-PRPaR {self.rms_by_robot.get('3-PRPaR', math.nan):.4f}; s = {self.s:.4f}, "
               f"{self.dof} degrees of freedom", ""]
        w = max(len(p["name"]) for p in self.parameters)
        out.append(f"  {'parameter':{w}s} {'unit':5s} {'bounds':>14s} {'start':>9s} {'fitted':>10s} "
                   f"{'std err':>8s} {'rel':>6s} {pct + ' interval':>21s} {'shipped':>10s}")
        for p in self.parameters:
            lo, hi = p["interval"]
            flag = "" if p["identifiable"] else "  NOT IDENTIFIABLE"
            flag += "  (at bound)" if p["at_bound"] else ""
            b = f"[{p['bounds'][0]:g}, {p['bounds'][1]:g}]"
            ship = self.shipped.get(p["name"])
            ship = f"{ship:10.6g}" if ship is not None else f"{'-':>10s}"
            out.append(f"  {p['name']:{w}s} {p['unit']:5s} {b:>14s} {p['start']:9.5g} "
                       f"{p['value']:10.6g} {p['std_error']:8.3g} {p['relative_std_error']:6.1%} "
                       f"[{lo:8.4g}, {hi:8.4g}] {ship}{flag}")
        out.append("  (the paper's numbers are rounded, not noisy: s measures the model mismatch, and the")
        out.append("   intervals are the linearised ones for that level of misfit, not measurement errors)")
        out.append("")
        out.append("  identifiability: singular values of the column-scaled Jacobian "
                   + ", ".join(f"{v:.3g}" for v in self.singular_values)
                   + f"; condition number {self.condition_number:.3g}")
        out.append("  correlation:")
        for p, row in zip(self.parameters, self.correlation):
            out.append(f"    {p['name']:{w}s} " + " ".join(
                "   nan" if not np.isfinite(v) else f"{v:+6.2f}" for v in row))
        out.append("")
        out.append("  held fixed:")
        for name, value, why in FIXED_PARAMETERS:
            out.append(f"    {name}: {value} - {why}")
        out.append("")
        out.append("  fitted blocks vs the paper (diag/off; relative residuals per block):")
        for robot, tab in self.tables.items():
            for q in POINTS:
                cells = []
                for b in SCALE:
                    (od, oo), (pd, po) = tab[q][b]
                    cells.append(f"{b} {od:.3g}/{_num(oo)} (paper {pd:g}/{po:g}, rms "
                                 f"{self.residuals[robot][q][b]:.3f})")
                out.append(f"    {robot:8s} {q}: " + "; ".join(cells))
        if any(v is not None for v in self.per_robot.values()):
            out.append("")
            out.append("  each table alone (pkmstiff.identify.identify on one robot, started at the "
                       "joint values):")
            for robot, res in self.per_robot.items():
                if res is None:
                    continue
                flags = [p.name for p in res.parameters if not p.identifiable]
                out.append(f"    {robot}: rms {res.rms:.4f}, condition number "
                           f"{res.condition_number:.3g}, smallest singular value "
                           f"{res.singular_values[-1]:.2g}"
                           + (f"; not identifiable: {', '.join(flags)}" if flags else ""))
                out.append("      " + ", ".join(f"{p.name} {p.value:.5g} (rel se "
                                                f"{p.relative_std_error:.0%})" for p in res.parameters))
        for wmsg in self.warnings:
            out.append(f"  warning: {wmsg}")
        return "\n".join(out)

    def to_dict(self) -> dict:
        from .identify import _jsonable

        return _jsonable({
            "parameters": self.parameters, "values": self.values,
            "singular_values": self.singular_values, "condition_number": self.condition_number,
            "correlation": self.correlation, "rms": self.rms, "rms_by_robot": self.rms_by_robot,
            "initial_rms": self.initial_rms, "s": self.s, "dof": self.dof,
            "confidence": self.confidence, "residuals": self.residuals,
            "tables": {r: {q: {b: {"ours": list(v[0]), "paper": list(v[1])} for b, v in t.items()}
                           for q, t in tab.items()} for r, tab in self.tables.items()},
            "shipped": self.shipped,
            "fixed": [{"name": n, "value": v, "why": w} for n, v, w in FIXED_PARAMETERS],
            "per_robot": {r: (res.to_dict() if res is not None else None)
                          for r, res in self.per_robot.items()},
            "nfev": self.nfev, "warnings": self.warnings,
        })

    def write(self, folder) -> dict:
        """Write the fitted robot files into ``folder`` (``orthoglide_3puu_fitted.yaml``, ...;
        comments are not kept) and return their paths."""
        import yaml

        from .errors import ModelError

        folder = Path(folder)
        paths = {}
        for robot, data in self.data.items():
            path = folder / EXAMPLE_FILES[robot].replace(".yaml", "_fitted.yaml")
            head = [f"# {robot} identified by pkmstiff paper --identify from the paper's unloaded "
                    "rows (Tables 1-2)"]
            head += [f"#   {p['name']} = {p['value']:.6g} {p['unit']}" for p in self.parameters
                     if robot in p["robots"]]
            try:
                folder.mkdir(parents=True, exist_ok=True)
                path.write_text("\n".join(head) + "\n" + yaml.safe_dump(
                    data, sort_keys=False, default_flow_style=None, width=100), encoding="utf-8")
            except OSError as exc:
                raise ModelError(f"cannot write the fitted robot file: {exc.strerror or exc}",
                                 file=str(path)) from None
            paths[robot] = path
        return paths


def _file_values(data_by_robot, parameters):
    """The parameters' values in the given robot dicts (first robot that has each)."""
    from .identify import get_value

    out = {}
    for par in parameters:
        for robot, slots in par.paths.items():
            if robot in data_by_robot and slots:
                path, factor = slots[0]
                out[par.name] = get_value(data_by_robot[robot], path) / factor
                break
    return out


def _identify_parameter(par, robots, start):
    """The :class:`pkmstiff.identify.Parameter` of a :class:`FitParameter` for the given robots
    (None if it applies to none of them): per-robot paths with their factors, log p within the
    bounds, started at ``start``."""
    from .identify import Parameter

    paths = {r: tuple(slots) for r, slots in par.paths.items() if r in robots and slots}
    if not paths:
        return None
    return Parameter(paths, name=par.name, lower=par.bounds[0], upper=par.bounds[1], log=True,
                     initial=float(start))


def identify_paper(files: dict | None = None, *, start="guess", parameters=FIT_PARAMETERS,
                   confidence: float = 0.95, per_robot: bool = False, diff_step: float = 1e-4,
                   identifiability_tol: float = 1e-6, progress=None) -> PaperFit:
    """Identify the Orthoglide examples' parameters jointly from the paper's unloaded rows.

    files: {"3-PUU": path, "3-PRPaR": path}, default the shipped examples (their structure: the
        ``paths`` of ``parameters`` must exist in them).
    start: "guess" (:data:`FIT_START`, the examples' former plausible guesses), "files" (the values
        in the files) or a {name: value} dict.
    parameters: :class:`FitParameter` objects (default :data:`FIT_PARAMETERS`).
    per_robot: also run :func:`pkmstiff.identify.identify` on each robot alone (its own table and
        parameters, started at the joint values), for its identifiability diagnostics.
    progress: None, True (status lines on stderr) or a callable taking one message: the fits'
        stages and evaluations (``progress`` of :func:`pkmstiff.identify.identify`).

    The fit is one :func:`pkmstiff.identify.identify` over both robots (``targets=``, each robot
    with its own table; the shared parameters written into both files, with the factors of
    :class:`FitParameter`): relative residuals per block, ``least_squares`` in log p within the
    bounds, central-difference Jacobian at the optimum, column-scaled singular values,
    ``cov = s^2 (J^T J)^-1``, Student-t intervals in log p.

    Raises
    ------
    ModelError
        A bad start or a path missing in a file; ConvergenceError: the fit fails (see
        :func:`pkmstiff.identify.identify`).
    """
    from .errors import ModelError, PkmstiffError
    from .identify import identify
    from .robotfile import read_robot_dict

    files = files or default_examples()
    parameters = tuple(parameters)
    datas = {r: read_robot_dict(p) for r, p in files.items()}
    shipped = _file_values(datas, parameters)
    if isinstance(start, dict):
        p0 = {**FIT_START, **start}
    elif start == "files":
        p0 = shipped
    elif start == "guess":
        p0 = dict(FIT_START)
    else:
        raise ModelError(f"start must be 'guess', 'files' or a dict, got {start!r}")
    used = [par for par in parameters if any(r in par.paths for r in files)]
    measurements = {r: paper_measurements(r) for r in files}
    res = identify(targets={r: (files[r], measurements[r]) for r in files},
                   parameters=[_identify_parameter(par, files, p0[par.name]) for par in used],
                   confidence=confidence, diff_step=diff_step,
                   identifiability_tol=identifiability_tol, progress=progress,
                   progress_label="paper --identify (" + " + ".join(files) + ")")
    estimates = [{"name": e.name, "unit": par.unit, "bounds": list(par.bounds), "start": e.initial,
                  "value": e.value, "std_error": e.std_error, "interval": list(e.interval),
                  "relative_std_error": e.relative_std_error, "identifiable": e.identifiable,
                  "at_bound": e.at_bound, "note": par.note, "robots": list(e.robots)}
                 for par, e in zip(used, res.parameters)]

    # per robot and block: rms of the relative residuals; fitted blocks beside the paper's
    blocks = {"k_tran": "translational", "k_rot": "rotational"}
    residuals, tables = {}, {}
    for t in res.targets:
        residuals[t.name] = {q: {b: m.blocks[blocks[b]] for b in SCALE}
                             for q, m in zip(POINTS, t.residuals)}
        tables[t.name] = {q: {b: (_block_values(m.model, b)[:2], PAPER[t.name]["unloaded"][q][b])
                              for b in SCALE} for q, m in zip(POINTS, t.residuals)}

    warnings = list(res.warnings)
    per = {r: None for r in files}
    if per_robot:
        for r in files:
            alone = [_identify_parameter(par, (r,), res.values[par.name]) for par in used]
            try:
                per[r] = identify(targets={r: (res.target(r).data, measurements[r])},
                                  parameters=[a for a in alone if a is not None],
                                  confidence=confidence, diff_step=diff_step, progress=progress,
                                  progress_label=f"paper --identify ({r} alone)")
            except PkmstiffError as exc:      # pragma: no cover - reported, not fatal
                warnings.append(f"{r} alone: {exc}")
    return PaperFit(parameters=estimates, values=dict(res.values),
                    singular_values=res.singular_values, condition_number=res.condition_number,
                    correlation=res.correlation, rms=res.rms,
                    rms_by_robot={t.name: t.rms for t in res.targets},
                    initial_rms=res.initial_rms, s=res.s, dof=res.dof, confidence=res.confidence,
                    residuals=residuals, tables=tables, shipped=shipped, per_robot=per,
                    data={t.name: t.data for t in res.targets}, nfev=res.evaluations,
                    warnings=warnings, identification=res)


def main(argv=None) -> int:  # pragma: no cover - thin wrapper, tested through the CLI
    from .cli import main as cli_main

    return cli_main(["paper"] + list(argv or []))


if __name__ == "__main__":  # pragma: no cover
    import sys

    sys.exit(main(sys.argv[1:]))
