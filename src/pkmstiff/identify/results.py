"""The results of :func:`pkmstiff.identify.identify`: the fitted parameters, the fit at each
measurement, each robot's fit and the whole :class:`IdentificationResult` with its text report,
JSON summary and fitted robot file."""

from __future__ import annotations

import copy
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from .._util.jsonconv import jsonable
from ..errors import ModelError

__all__ = ["ParameterEstimate", "MeasurementResidual", "TargetFit", "IdentificationResult",
           "target_fits"]


@dataclass(frozen=True)
class ParameterEstimate:
    """One fitted parameter.

    name, paths : as given; initial, value : start and fitted value (parameter units).
    std_error : standard error (delta method p * se(log p) in log mode); inf if not identifiable.
    interval : (lo, hi) confidence interval; in log mode exp(log p +- t se(log p)), so positive and
        asymmetric.
    relative_std_error : std_error / |value|.
    identifiable : False if the data do not determine it (see IdentificationResult).
    at_bound : the fitted value sits on a bound (the interval is then not meaningful).
    log : fitted in log space.
    robots : names of the robots it applies to (in a fit of several robots ``paths`` are then
        ``"robot:path"``); factors : per path, the number there is ``factor * value``.
    """

    name: str
    paths: tuple
    initial: float
    value: float
    std_error: float
    interval: tuple
    relative_std_error: float
    identifiable: bool
    at_bound: bool
    log: bool
    robots: tuple = ()
    factors: tuple = ()


@dataclass(frozen=True, eq=False)
class MeasurementResidual:
    """The fit at one measurement.

    index, name, kind ("compliance" or "load"), position, rotation.
    model, measured : (6, 6) compliances or (6,) displacements (NaN where not measured).
    entries : (k,) weighted relative residuals (model - measured) / scale * weight, in the order
        of the measurement's entries (upper triangle, row-major) or components.
    rms, max : rms and largest |.| of the unweighted relative residuals.
    blocks : dict block name -> rms relative residual (compliance), or {"translation", "rotation"}.
    target : the name of the robot it belongs to (index counts that robot's measurements).
    """

    index: int
    name: str
    kind: str
    position: np.ndarray
    rotation: np.ndarray
    model: np.ndarray
    measured: np.ndarray
    entries: np.ndarray
    rms: float
    max: float
    blocks: dict
    target: str = ""


@dataclass(frozen=True, eq=False)
class TargetFit:
    """One robot of a fit (see :func:`identify`, ``targets=``).

    name, source : the robot's name in the fit and its file (None for a dict).
    robot, data : the fitted Robot and robot dict (aliases preserved).
    parameters : the ParameterEstimate of each parameter that applies to this robot.
    residuals : tuple of MeasurementResidual, one per measurement of this robot.
    rows : slice of IdentificationResult.residual_vector (and of its Jacobian's rows) holding this
        robot's residuals; rms, initial_rms : their rms at the optimum and at the start.
    confidence : level of the intervals.
    """

    name: str
    source: str | None
    robot: object
    data: dict
    parameters: tuple
    residuals: tuple
    rows: slice
    rms: float
    initial_rms: float
    confidence: float

    def write(self, path) -> Path:
        """Write this robot's fitted file (YAML, format pkmstiff/1), as
        :meth:`IdentificationResult.write` does for a fit of one robot."""
        return _write_fitted(path, self.data, self.source, self.parameters, self.confidence)


@dataclass(frozen=True, eq=False)
class IdentificationResult:
    """Result of :func:`identify`.

    Attributes
    ----------
    parameters : tuple of ParameterEstimate.
    values : dict name -> fitted value.
    covariance : (n, n) in parameter units, s^2 (J^T J)^-1 mapped by the delta method (rows and
        columns of non-identifiable parameters are inf/nan).
    correlation : (n, n).
    singular_values : (n,) of the column-normalised Jacobian of the residuals in the fitted
        (log) coordinates; condition_number = largest / smallest.
    null_directions : list of (n,) unit vectors (in those coordinates) along which the residuals do
        not change (to the tolerance): the parameter combinations the data cannot determine.
    jacobian : (m, n) d residual / d coordinate at the optimum (central differences).
    residual_vector : (m,) the weighted relative residuals at the optimum.
    residuals : tuple of MeasurementResidual, one per measurement.
    rms, initial_rms : rms of residual_vector at the optimum and at the start.
    s : residual standard deviation sqrt(|r|^2 / dof) (estimates the relative noise).
    dof : m - n; confidence; t_value : Student t quantile used.
    nfev, status, message : from scipy's least_squares.
    robot : the fitted Robot; data : the fitted robot dict (aliases preserved); source : its file;
        for a fit of several robots all three are None: see ``targets``.
    warnings : list of str.
    targets : tuple of TargetFit, one per robot (one for a fit of one robot); :meth:`target`
        finds one by name.
    evaluations : model evaluations in all (the optimizer's, its finite-difference Jacobians, the
        start, the optimum and the final Jacobian); ``nfev`` counts the optimizer's own only.
    """

    parameters: tuple
    values: dict
    covariance: np.ndarray
    correlation: np.ndarray
    singular_values: np.ndarray
    condition_number: float
    null_directions: list
    jacobian: np.ndarray
    residual_vector: np.ndarray
    residuals: tuple
    rms: float
    initial_rms: float
    s: float
    dof: int
    confidence: float
    t_value: float
    nfev: int
    status: int
    message: str
    robot: object
    data: dict
    source: str | None
    warnings: list
    targets: tuple = ()
    evaluations: int = 0

    @property
    def identifiable(self) -> np.ndarray:
        return np.array([p.identifiable for p in self.parameters])

    def target(self, name: str) -> TargetFit:
        """The :class:`TargetFit` of the robot called ``name``."""
        for t in self.targets:
            if t.name == name:
                return t
        raise ModelError(f"no robot {name!r} in this fit (robots: "
                         f"{', '.join(t.name for t in self.targets)})", key=name)

    def write(self, path) -> Path:
        """Write the fitted robot file (YAML, format pkmstiff/1). Comments and anchor names of the
        original are not kept; shared (aliased) objects are written once with an anchor, so ties
        survive. Relative ``file:`` spring paths are relative to the new file's folder. A fit of
        several robots writes each with ``result.target(name).write(path)``."""
        if len(self.targets) > 1:
            raise ModelError(f"this fit spans {len(self.targets)} robots "
                             f"({', '.join(t.name for t in self.targets)}): write each with "
                             "result.target(name).write(path)", file=str(path))
        return _write_fitted(path, self.data, self.source, self.parameters, self.confidence)

    def to_dict(self) -> dict:
        """JSON-ready summary (no robot objects; inf and nan as null). A fit of several robots adds
        ``robots`` and ``factors`` to each parameter, ``target`` to each residual and a
        ``targets`` list (name, source, parameters, rms, initial_rms, measurements)."""
        several = len(self.targets) > 1

        def extra(p):
            out = {"robots": list(p.robots)} if several else {}
            if several or any(f != 1.0 for f in p.factors):
                out["factors"] = list(p.factors)
            return out

        doc = jsonable({
            "parameters": [
                {"name": p.name, "paths": list(p.paths), "initial": p.initial, "value": p.value,
                 "std_error": p.std_error, "interval": list(p.interval),
                 "relative_std_error": p.relative_std_error, "identifiable": p.identifiable,
                 "at_bound": p.at_bound, "log": p.log, **extra(p)}
                for p in self.parameters],
            "confidence": self.confidence,
            "covariance": self.covariance,
            "correlation": self.correlation,
            "singular_values": self.singular_values,
            "condition_number": self.condition_number,
            "null_directions": [
                {p.name: float(v) for p, v in zip(self.parameters, d)} for d in self.null_directions],
            "rms": self.rms, "initial_rms": self.initial_rms, "s": self.s, "dof": self.dof,
            "residuals": [
                {"index": m.index, "name": m.name, "kind": m.kind, "position": m.position,
                 "rotation": m.rotation, "rms": m.rms, "max": m.max, "blocks": m.blocks,
                 "model": m.model, "measured": m.measured,
                 **({"target": m.target} if several else {})}
                for m in self.residuals],
            "nfev": self.nfev, "status": self.status, "message": self.message,
            "warnings": list(self.warnings),
        })
        if several:
            doc["targets"] = jsonable([
                {"name": t.name, "source": t.source, "parameters": [p.name for p in t.parameters],
                 "rms": t.rms, "initial_rms": t.initial_rms, "measurements": len(t.residuals)}
                for t in self.targets])
        return doc

    def summary(self) -> str:
        """A text report (what ``pkmstiff identify`` prints)."""
        n, m = len(self.parameters), len(self.residual_vector)
        several = len(self.targets) > 1
        what = (f"{len(self.targets)} robots ({', '.join(t.name for t in self.targets)})"
                if several else getattr(self.robot, 'name', 'robot'))
        out = [f"{what}: {n} parameter{'s' * (n != 1)} from "
               f"{len(self.residuals)} measurement{'s' * (len(self.residuals) != 1)} "
               f"({m} residuals, {self.dof} degrees of freedom)",
               f"{self.nfev} model evaluations: rms relative residual {self.rms:.4g} "
               f"(initial {self.initial_rms:.4g}); residual std s = {self.s:.3g}", ""]
        out += self._parameter_lines()
        out.append("")
        out += self._identifiability_lines()
        out.append("")
        out += self._residual_lines()
        for w in self.warnings:
            out.append(f"warning: {w}")
        return "\n".join(out)

    def _width(self) -> int:
        return max([9] + [len(p.name) for p in self.parameters])

    def _parameter_lines(self) -> list:
        """The summary's table of parameters (and which robots each applies to)."""
        width, pct = self._width(), f"{100 * self.confidence:g}%"
        out = [f"{'parameter':{width}s}  {'initial':>12s}  {'fitted':>12s}  {'std error':>10s}  "
               f"{'rel':>7s}  {pct + ' interval':>27s}"]
        for p in self.parameters:
            lo, hi = p.interval
            flag = "" if p.identifiable else "  NOT IDENTIFIABLE"
            flag += "  (at bound)" if p.at_bound else ""
            out.append(f"{p.name:{width}s}  {p.initial:12.6g}  {p.value:12.6g}  {p.std_error:10.3g}  "
                       f"{p.relative_std_error:7.2%}  [{lo:11.5g}, {hi:11.5g}]{flag}")
        if len(self.targets) > 1:
            every = [t.name for t in self.targets]
            for p in self.parameters:
                if list(p.robots) != every:
                    out.append(f"  {p.name} applies to {', '.join(p.robots)} only")
        return out

    def _identifiability_lines(self) -> list:
        """The summary's singular values, undetermined combinations and correlation matrix."""
        out = ["identifiability: singular values of the column-scaled Jacobian "
               + ", ".join(f"{v:.3g}" for v in self.singular_values)
               + f"; condition number {self.condition_number:.3g}"]
        if self.null_directions:
            for d in self.null_directions:
                terms = " ".join(f"{v:+.3g}*{'log ' if p.log else ''}{p.name}"
                                 for p, v in zip(self.parameters, d) if abs(v) > 0.05)
                out.append(f"  the data do not determine the combination {terms}")
        else:
            out.append("  all parameters identifiable")
        if len(self.parameters) > 1:
            width = self._width()
            out.append("correlation:")
            for p, row in zip(self.parameters, self.correlation):
                out.append(f"  {p.name:{width}s} " + " ".join(
                    "    nan" if not np.isfinite(v) else f"{v:+7.3f}" for v in row))
        return out

    def _residual_lines(self) -> list:
        """The summary's residuals per measurement (grouped by robot in a fit of several)."""
        several = len(self.targets) > 1
        out = ["residuals per measurement (relative, unweighted):"]
        for t in self.targets if several else [None]:
            if t is not None:
                out.append(f"  {t.name}: rms {t.rms:.4g} (initial {t.initial_rms:.4g})")
            for r in self.residuals if t is None else t.residuals:
                pos = ", ".join(f"{v:g}" for v in r.position)
                blocks = "  ".join(f"{k} {v:.3g}" for k, v in r.blocks.items())
                out.append(f"  {r.index:3d} {r.name:12s} at ({pos})  rms {r.rms:.3g}  "
                           f"max {r.max:.3g}   {blocks}")
        return out


def _write_fitted(path, data, source, parameters, confidence) -> Path:
    """Write a fitted robot dict to YAML with a comment listing the fitted values."""
    path = Path(path)
    header = ["# fitted by pkmstiff identify" + (f" from {source}" if source else "")]
    for p in parameters:
        lo, hi = p.interval
        header.append(f"#   {p.name} = {p.value:.8g}  (std error {p.std_error:.3g}, "
                      f"{100 * confidence:g}% interval [{lo:.6g}, {hi:.6g}])")
    text = "\n".join(header) + "\n" + yaml.safe_dump(data, sort_keys=False,
                                                     default_flow_style=None, width=100)
    try:
        path.write_text(text, encoding="utf-8")
    except OSError as exc:
        raise ModelError(f"cannot write the fitted robot file: {exc.strerror or exc}",
                         file=str(path)) from None
    return path


def target_fits(robots, problems, fitted, pieces, found, places, r, r0, confidence):
    """Per robot its :class:`TargetFit` and, all robots together, the :class:`MeasurementResidual`
    of every measurement: (tuple of TargetFit, tuple of MeasurementResidual).

    ``fitted[k]`` is robot k's (fitted Robot, model outputs) at the optimum, ``pieces[k]`` per
    measurement (weighted relative residuals, unweighted, block labels), ``found`` the
    ParameterEstimates, ``places[i][k]`` parameter i's places in robot k, ``r`` and ``r0`` the
    residual vectors at the optimum and at the start."""
    reports, fits, row = [], [], 0
    for k, (rb, problem, (robot_fit, outputs), per) in enumerate(zip(robots, problems, fitted,
                                                                     pieces)):
        mine = [_measurement_residual(i, meas, model, piece, rb.name)
                for i, (meas, model, piece) in enumerate(zip(rb.measurements, outputs, per))]
        rows = slice(row, row + sum(len(pc[0]) for pc in per))
        row = rows.stop
        fits.append(TargetFit(
            name=rb.name, source=rb.source, robot=robot_fit, data=copy.deepcopy(problem.data),
            parameters=tuple(e for e, where in zip(found, places) if where[k]),
            residuals=tuple(mine), rows=rows, rms=float(np.sqrt(np.mean(r[rows] ** 2))),
            initial_rms=float(np.sqrt(np.mean(r0[rows] ** 2))), confidence=float(confidence)))
        reports.extend(mine)
    return tuple(fits), tuple(reports)


def _measurement_residual(i, meas, model, piece, target) -> MeasurementResidual:
    """The :class:`MeasurementResidual` of measurement ``i`` of a robot from its model output and
    its (weighted relative residuals, unweighted, block labels)."""
    wrel, rel, labels = piece
    blocks = {}
    for b in dict.fromkeys(labels.tolist()):
        sel = labels == b
        blocks[b] = float(np.sqrt(np.mean(rel[sel] ** 2)))
    measured = meas.compliance if meas.kind == "compliance" else meas.displacement
    return MeasurementResidual(
        index=i, name=meas.name or f"#{i}", kind=meas.kind, position=meas.position,
        rotation=meas.rotation, model=np.array(model), measured=np.array(measured),
        entries=wrel, rms=float(np.sqrt(np.mean(rel ** 2))),
        max=float(np.max(np.abs(rel))), blocks=blocks, target=target)
