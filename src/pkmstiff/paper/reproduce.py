"""Tables 1-3 recomputed with the library (:func:`reproduce`): the compliance blocks at Q0, Q1,
Q2, unloaded and loaded, the loaded mode's wrenches, the paper's two conclusions computed from our
numbers and from the paper's, and the matched-force diagnostic at Q2."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..posture import Posture
from ..robotfile import load, read_robot_dict, robot_from_dict
from .mirror import mirror_robot_dict
from .tables import DISPLACEMENT, PAPER, POINTS, SCALE, _block_values, default_examples

__all__ = ["PaperComparison", "reproduce"]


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
    files = files or default_examples()
    out = PaperComparison(files={k: str(v) + (" (mirror image)" if mirror else "")
                                 for k, v in files.items()})
    points = np.array(list(POINTS.values()))
    for name, path in files.items():
        robot = _robot(path, mirror)
        posture = robot.posture(points)
        _tables_of(out, name, robot, posture, method)
        if diagnostics and name in PAPER:
            out.matched_force[name] = _matched_force(robot, posture, out.wrenches[name], name,
                                                     method)
    out.conclusions = _conclusions(out)
    return out


def _robot(path, mirror):
    """The robot of the file ``path``, or of its mirror image (:func:`mirror_robot_dict`)."""
    if mirror:
        data = read_robot_dict(path)  # the reader's limits apply
        return robot_from_dict(mirror_robot_dict(data), source=str(path))
    return load(path)


def _tables_of(out: PaperComparison, name, robot, posture, method) -> None:
    """Fill ``out``'s entries of robot ``name`` at the paper's points (``posture``): the compliance
    blocks and coupling blocks, unloaded and loaded, the loaded wrenches and iterations."""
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


def _matched_force(robot, posture, wrenches, name, method, point="Q2"):
    """The loaded mode at ``point`` with the paper's displacement scaled so that our force
    component equals the paper's F: separates the loaded-mode formulation from the unloaded
    stiffness along the loading direction, which sets the wrench of a prescribed displacement."""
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
    """The paper's blocks of robot ``name`` in ``mode`` in the layout of
    :attr:`PaperComparison.computed` (no matrix)."""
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

