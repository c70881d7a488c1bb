"""The result of the paper's identification (:class:`PaperFit`): the summary printed by
``pkmstiff paper --identify``, its JSON (``--json``) and the fitted robot files (``--write``)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from .._util.jsonconv import jsonable
from ..errors import ModelError
from .parameters import FIXED_PARAMETERS
from .render import _num
from .tables import EXAMPLE_FILES, POINTS, SCALE

__all__ = ["PaperFit"]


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
        """The fit as text: the residuals, the parameters with their statistics, identifiability,
        what is held fixed, the fitted blocks beside the paper's, and each table alone."""
        out = self._head_lines()
        out += self._parameter_lines()
        out += self._identifiability_lines()
        out += self._block_lines()
        out += self._per_robot_lines()
        for wmsg in self.warnings:
            out.append(f"  warning: {wmsg}")
        return "\n".join(out)

    def _name_width(self) -> int:
        """The width of the parameter-name column."""
        return max(len(p["name"]) for p in self.parameters)

    def _head_lines(self) -> list:
        """What was fitted to what, and the residuals."""
        return ["Joint identification of both Orthoglide examples from the paper's unloaded compliance",
                "blocks only (Table 1 and Table 2, unloaded rows; 2 x 3 points x 2 blocks x 6 entries);",
                "residuals relative to each block's largest entry, as pkmstiff.identify does.",
                f"{self.nfev} model evaluations; rms relative residual {self.rms:.4f} (start "
                f"{self.initial_rms:.4f}); 3-PUU {self.rms_by_robot.get('3-PUU', math.nan):.4f}, "
                f"3-PRPaR {self.rms_by_robot.get('3-PRPaR', math.nan):.4f}; s = {self.s:.4f}, "
                f"{self.dof} degrees of freedom", ""]

    def _parameter_lines(self) -> list:
        """The parameter table: bounds, start, fitted value, standard error, interval, shipped."""
        pct = f"{100 * self.confidence:g}%"
        w = self._name_width()
        out = []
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
        return out

    def _identifiability_lines(self) -> list:
        """Singular values, condition number and correlations; the parameters held fixed."""
        w = self._name_width()
        out = []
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
        return out

    def _block_lines(self) -> list:
        """The fitted blocks (diag/off) beside the paper's, with the rms residual of each block."""
        out = []
        out.append("  fitted blocks vs the paper (diag/off; relative residuals per block):")
        for robot, tab in self.tables.items():
            for q in POINTS:
                cells = []
                for b in SCALE:
                    (od, oo), (pd, po) = tab[q][b]
                    cells.append(f"{b} {od:.3g}/{_num(oo)} (paper {pd:g}/{po:g}, rms "
                                 f"{self.residuals[robot][q][b]:.3f})")
                out.append(f"    {robot:8s} {q}: " + "; ".join(cells))
        return out

    def _per_robot_lines(self) -> list:
        """Each robot's table fitted alone (when :func:`identify_paper` ran it)."""
        out = []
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
        return out

    def to_dict(self) -> dict:
        """A JSON-ready dict of the fit (``pkmstiff paper --identify --json``)."""
        return jsonable({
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

