"""The ``pkmstiff identify`` and ``pkmstiff fit-actuator`` commands (stiffness identification).

``identify ROBOT MEASUREMENTS --param PATH ...`` fits numbers of a robot file to measured
compliances or displacements (:func:`pkmstiff.identify.identify`), ``identify --target NAME ROBOT
MEASUREMENTS ...`` several robots sharing parameters at once; ``fit-actuator DATA.csv`` fits an
actuator's stiffness to static load experiments (:func:`pkmstiff.identify.fit_actuator_stiffness`).
Both print a text report or, with ``--json``, one JSON object; see ``docs/identification.md``.
The heavy modules are imported only when a command runs.
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

from ._common import check_output, dump_json, finite, positive_int

__all__ = ["register", "run_identify", "run_fit_actuator"]


def _confidence(text: str) -> float:
    """argparse type: a confidence level, strictly between 0 and 1."""
    value = finite(text)
    if not 0.0 < value < 1.0:
        raise argparse.ArgumentTypeError(f"confidence must lie strictly between 0 and 1, got {text}")
    return value


def _bound(text: str):
    """A bound: a number, or 'none' / '-' / 'inf' / '-inf' for no bound."""
    if text.strip().lower() in ("none", "-", "inf", "+inf", "-inf"):
        return None
    return finite(text)


def register(subparsers) -> None:
    """Add the ``identify`` and ``fit-actuator`` subcommands to the ``pkmstiff`` parser."""
    p = subparsers.add_parser(
        "identify", help="fit stiffness parameters of a robot file to measurements",
        description="Fit selected numbers of a robot file (actuator stiffness, spring scale "
                    "factors, section dimensions, ...) to measured Cartesian compliances or "
                    "(wrench, displacement) pairs by nonlinear least squares, and report the "
                    "fitted values with standard errors, confidence intervals, identifiability "
                    "and the residual at each measurement. See docs/identification.md.")
    p.add_argument("robot", nargs="?", help="robot file (format pkmstiff/1)")
    p.add_argument("measurements", nargs="?",
                   help="measurements file (YAML, see docs/identification.md)")
    p.add_argument("--target", nargs=3, action="append", default=[],
                   metavar=("NAME", "ROBOT", "MEASUREMENTS"),
                   help="instead of ROBOT MEASUREMENTS: one robot of a joint fit of several robots, "
                        "with its name, robot file and measurements file (repeat for each robot); "
                        "a --param PATH then applies to every robot, NAME:PATH to that robot only")
    p.add_argument("--param", "-p", action="append", required=True, metavar="PATH",
                   help="a number of the robot file to fit, by its path, e.g. springs.leg.scale, "
                        "chains[0].elements[0].stiffness, springs.leg.beam.section.circle.diameter "
                        "(repeat for several; PATH1,PATH2 ties several paths to one value; with "
                        "--target, NAME:PATH is a path of robot NAME)")
    p.add_argument("--bound", nargs=3, action="append", default=[], metavar=("PARAM", "LO", "HI"),
                   help="bounds of a parameter (its PATH as given to --param); 'none' for no bound")
    p.add_argument("--initial", nargs=2, action="append", default=[], metavar=("PARAM", "VALUE"),
                   help="start a parameter at VALUE instead of the file's value")
    p.add_argument("--linear", action="append", default=[], metavar="PARAM",
                   help="fit this parameter itself rather than its logarithm (for values that may "
                        "be zero or negative, e.g. an off-diagonal matrix entry)")
    p.add_argument("--confidence", type=_confidence, default=0.95,
                   help="level of the confidence intervals (default 0.95)")
    p.add_argument("--max-evaluations", type=positive_int, default=None, metavar="N",
                   help="limit of model evaluations of the optimizer (a positive integer; "
                        "default 100 x (parameters + 1))")
    p.add_argument("-o", "--output", metavar="FITTED.yaml",
                   help="write the fitted robot file here (with several --target: a folder, "
                        "receiving NAME.yaml for each robot)")
    p.add_argument("--plot", metavar="FILE", help="write a residual plot (needs pkmstiff[plot])")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument("--no-progress", action="store_true",
                   help="no progress lines on stderr (the fit's stages and, every 2 s, its model "
                        "evaluations)")
    p.set_defaults(run=run_identify)

    f = subparsers.add_parser(
        "fit-actuator", help="actuator stiffness from static load experiments (CSV)",
        description="Fit deflection = c * load + offset by linear regression (paper section 4.1) "
                    "and report the stiffness k = 1/c with its standard error, confidence interval, "
                    "residuals and R^2. The CSV file has a header with the columns load and "
                    "deflection (other columns are ignored), or no header and exactly those two "
                    "columns.")
    f.add_argument("data", help="CSV file of (load, deflection) pairs")
    f.add_argument("--no-intercept", action="store_true",
                   help="fit a line through the origin (no offset)")
    f.add_argument("--load-column", default="load", metavar="NAME",
                   help="name of the load column (default load)")
    f.add_argument("--deflection-column", default="deflection", metavar="NAME",
                   help="name of the deflection column (default deflection)")
    f.add_argument("--confidence", type=_confidence, default=0.95,
                   help="level of the confidence intervals (default 0.95)")
    f.add_argument("--plot", metavar="FILE", help="write a residual plot (needs pkmstiff[plot])")
    f.add_argument("--json", action="store_true", help="print the result as JSON")
    f.set_defaults(run=run_fit_actuator)


def run_identify(args, out) -> int:
    """Run ``pkmstiff identify``: the fit, its report (text or JSON) on ``out``, the fitted robot
    files (-o) and the residual plot (--plot); exit status 0."""
    from ..errors import ModelError
    from ..identify import identify, plot_residuals

    params, bounds, initial = _parameters(args)
    _check_outputs(args)
    options = dict(bounds=bounds or None, initial=initial or None, confidence=args.confidence,
                   max_nfev=args.max_evaluations, progress=None if args.no_progress else True)
    if args.target:
        result = identify(targets=_targets(args), parameters=params, **options)
    else:
        if args.robot is None or args.measurements is None:
            raise ModelError("give a robot file and a measurements file (ROBOT MEASUREMENTS), or "
                             "--target NAME ROBOT MEASUREMENTS for each robot of a joint fit")
        result = identify(args.robot, params, args.measurements, **options)
    files, written = _write_fitted(args, result)
    plotted = str(plot_residuals(result, args.plot)) if args.plot else None
    if args.json:
        dump_json(_identify_json(result, files, written, plotted), out)
        return 0
    print(result.summary(), file=out)
    if files:
        print("", file=out)
        for name, path in files.items():
            print(f"wrote the fitted robot file of {name}: {path}", file=out)
    elif written:
        print(f"\nwrote the fitted robot file {written}", file=out)
    if plotted:
        print(f"wrote the residual plot {plotted}", file=out)
    return 0


def _parameters(args):
    """``(parameters, bounds, initial)`` of :func:`pkmstiff.identify.identify` from --param,
    --linear, --bound and --initial (the last three name a parameter as it was given to --param,
    or by one of its paths)."""
    from ..errors import ModelError
    from ..identify.parameters import as_parameter

    params = [as_parameter(spec) for spec in args.param]
    names = {}
    for i, par in enumerate(params):
        for key in (par.label, *par.paths):
            names.setdefault(key, i)

    def which(key, option):
        if key not in names:
            raise ModelError(f"{option} {key}: not a parameter; give it as one of the --param "
                             f"values ({', '.join(p.label for p in params)})", key=key)
        return names[key]

    for key in args.linear:
        i = which(key, "--linear")
        params[i] = dataclasses.replace(params[i], log=False)
    bounds = {}
    for key, lo, hi in args.bound:
        i = which(key, "--bound")
        try:
            bounds[params[i].label] = (_bound(lo), _bound(hi))
        except argparse.ArgumentTypeError as exc:
            raise ModelError(f"--bound {key}: {exc}", key=key) from None
    initial = {}
    for key, value in args.initial:
        i = which(key, "--initial")
        try:
            initial[params[i].label] = finite(value)
        except argparse.ArgumentTypeError as exc:
            raise ModelError(f"--initial {key}: {exc}", key=key) from None
    return params, bounds, initial


def _targets(args) -> dict:
    """``{name: (robot file, measurements file)}`` of the --target options, refused with ROBOT
    MEASUREMENTS too, with a name that is not a plain file name, or with a name given twice."""
    from ..errors import ModelError

    if args.robot is not None or args.measurements is not None:
        raise ModelError("give either ROBOT MEASUREMENTS or --target NAME ROBOT MEASUREMENTS "
                         "(for each robot), not both")
    names = [name for name, _, _ in args.target]
    for name in names:
        if not name.strip() or Path(name).name != name or name in (".", ".."):
            raise ModelError(f"--target {name!r}: a robot's name must be usable as a file "
                             "name (no folders)", key=name)
    if len(set(names)) != len(names):
        dup = next(n for n in names if names.count(n) > 1)
        raise ModelError(f"--target {dup}: two robots are both named {dup!r}; each robot "
                         "needs its own name", key=dup)
    return {name: (robot, meas) for name, robot, meas in args.target}


def _write_fitted(args, result):
    """``(files, written)``: the fitted robot files written for -o (a folder receiving NAME.yaml
    per robot of a joint fit: ``files`` {name: path}; one robot: ``written`` its path), and
    what -o named (None without -o)."""
    from ..errors import ModelError

    if not (args.output and len(result.targets) > 1):
        return {}, (str(result.write(args.output)) if args.output else None)
    folder = Path(args.output)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ModelError(f"cannot create the output folder: {exc.strerror or exc}",
                         file=str(folder)) from None
    files = {t.name: str(t.write(folder / f"{t.name}.yaml")) for t in result.targets}
    return files, str(folder)


def _identify_json(result, files, written, plotted) -> dict:
    """The ``--json`` document of ``identify``: the robot(s), the fit, the written files."""
    if len(result.targets) > 1:
        return {"robots": [{"name": t.name, "robot": t.robot.name, "file": t.source,
                            "units": dict(t.robot.units), "output": files.get(t.name)}
                           for t in result.targets],
                **result.to_dict(), "output": written, "plot": plotted}
    return {"robot": result.robot.name, "units": dict(result.robot.units),
            **result.to_dict(), "output": written, "plot": plotted}


def _check_outputs(args) -> None:
    """Fail before fitting if -o or --plot cannot be written (a directory, a missing folder)."""
    if getattr(args, "output", None) and not (args.target and len(args.target) > 1):
        check_output(args.output, "the fitted robot file")
    if args.plot:
        check_output(args.plot, "the residual plot")


def run_fit_actuator(args, out) -> int:
    """Run ``pkmstiff fit-actuator``: the regression's report (text or JSON) on ``out`` and the
    residual plot (--plot); exit status 0."""
    from ..identify import fit_actuator_stiffness, plot_residuals, read_load_csv

    _check_outputs(args)
    loads, deflections = read_load_csv(args.data, load_column=args.load_column,
                                       deflection_column=args.deflection_column)
    fit = fit_actuator_stiffness(loads, deflections, intercept=not args.no_intercept,
                                 confidence=args.confidence)
    plotted = str(plot_residuals(fit, args.plot)) if args.plot else None
    if args.json:
        dump_json({**fit.to_dict(), "plot": plotted}, out)
    else:
        print(fit.summary(), file=out)
        if plotted:
            print(f"wrote the residual plot {plotted}", file=out)
    return 0
