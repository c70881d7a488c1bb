"""The report page: :func:`build_report` (checks the arguments, computes the points and the
analyses) and the page's sections in order (header, models, tables, wrenches, comparison,
figures); :func:`write_report` writes it to a file."""

from __future__ import annotations

import datetime
from pathlib import Path

import numpy as np

from .._util.checks import positive_int, short_repr
from .._util.optional import require
from ..errors import InputError, MissingDependencyError, PkmstiffError
from .analysis import RobotAnalysis, analyze_points
from .figures import NO_MATPLOTLIB, _diagonal_bars_figure, _figure_html, _maps_html
from .markup import CSS, _e, _units
from .models import _summary_html
from .loads import DEFAULT, load_case, load_statement_html
from .points import PointChoice, _load_robot, choose_points
from .tables import (_compliance_table_html, _deflection_table_html, _ratio_table_html,
                     _wrench_table_html)

__all__ = ["build_report", "write_report", "check_output"]


def build_report(robots, *, points=None, displacement=DEFAULT, wrench=None, gravity=None,
                 rotation=None, maps=True, map_n=31, digits=3, title=None,
                 loaded_options=None) -> str:
    """The report as an HTML string.

    Parameters
    ----------
    robots : a Robot or robot file path, or a list of one or two
    points : characteristic points (see :func:`choose_points`), or a :class:`PointChoice` made
        before; default from the robots (the paper's Orthoglide points for a robot of its kind,
        else points of the workspace around the home pose)
    displacement : (6,) prescribed platform displacement of the loaded mode (length unit and rad,
        world frame); default the paper's (0.5, 0.5, 0.5, 0, 0, 0) unless ``wrench`` or
        ``gravity`` is given; None: none (no loaded mode without a wrench or gravity)
    wrench : (6,) external wrench (F, M) at the tool point (force unit, force unit x length unit;
        world frame): the loaded mode is then the direct problem, the deflection under it
    gravity : (3,) gravity acceleration (world frame, force unit per mass unit, e.g.
        ``[0, 0, -9.81]`` N/kg): the weights of the robots' masses, with the wrench (the direct
        problem; alone: the robot's own weight) or the displacement
    rotation : (3,) platform orientation of every point (rotation vector, rad, world frame);
        default the first robot's home orientation (0 for the Orthoglides)
    maps : include the workspace maps (the slowest part)
    map_n : grid points per side of the maps
    digits : significant digits of the printed compliances
    title : page title (default from the robot names)
    loaded_options : keyword arguments for :meth:`Robot.loaded` (e.g. ``method``, ``steps``)

    Raises
    ------
    InputError
        Not one or two robots, a displacement or wrench that is not six finite numbers, a
        gravity that is not three, a displacement together with a wrench, ``digits`` outside
        1-12, bad ``points`` (see :func:`choose_points`).
    """
    if not isinstance(robots, (list, tuple)):
        robots = [robots]
    if not 1 <= len(robots) <= 2:
        raise InputError(f"a report takes one or two robots, got {len(robots)}", argument="robots")
    robots = [_load_robot(r) for r in robots]
    load = load_case(displacement, wrench, gravity)
    digits = _digits(digits)
    choice = points if isinstance(points, PointChoice) else choose_points(robots, points, rotation)
    pts = choice.points
    analyses = [RobotAnalysis(r, analyze_points(r, pts, None, load=load, rotation=choice.rotation,
                                                loaded_options=loaded_options),
                              None if load is None else load.displacement, load=load,
                              rotation=choice.rotation) for r in robots]
    options = {"maps": maps, "map_n": int(map_n), "digits": digits}
    two = len(robots) == 2
    if title is None:
        title = (f"Stiffness comparison: {robots[0].name} vs {robots[1].name}" if two
                 else f"Stiffness report: {robots[0].name}")
    return _page(title, analyses, choice, options)


def _digits(value) -> int:
    """The significant digits of the printed compliances: an integer from 1 to 12."""
    try:
        return positive_int(value, "digits", maximum=12)
    except InputError:
        raise InputError(f"digits must be between 1 and 12, got {short_repr(value)}",
                         argument="digits") from None


def _page(title, analyses, choice, options) -> str:
    """The whole HTML document: every section of the report, the style sheet inline."""
    digits = options["digits"]
    body = [_header_html(title, analyses, choice)]
    body += _models_html(analyses)
    body += _tables_html(analyses, digits)
    if len(analyses) == 2:
        body += _comparison_html(*analyses, digits)
    body.append('<h2 id="figures">Figures</h2>')
    body.append(_figures_html(analyses, options))
    body.append("<footer>Generated by <code>pkmstiff report</code>. Self-contained page: no network "
                "access is needed to view it.</footer>")
    return ("<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n"
            "<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\n"
            f"<title>{_e(title)}</title>\n<style>{CSS}</style>\n</head>\n<body>\n<main>\n"
            + "\n".join(body) + "\n</main>\n</body>\n</html>\n")


def _header_html(title, analyses, choice) -> str:
    """Title, version, time of generation, the characteristic points (how they were chosen, the
    candidates dropped) and the table of contents."""
    from .. import __version__

    two = len(analyses) == 2
    toc = ['<a href="#models">Models</a>', '<a href="#tables">Compliance tables</a>']
    load = analyses[0].load
    if load is not None:
        toc.append('<a href="#deflections">Deflections under the load</a>' if load.direct
                   else '<a href="#wrenches">Loaded-mode wrenches</a>')
    if two:
        toc.append('<a href="#comparison">Comparison</a>')
    toc.append('<a href="#figures">Figures</a>')
    L0, _ = _units(analyses[0].robot)
    pt_text = "; ".join(f"{label} = ({', '.join(f'{v + 0.0:g}' for v in p)})"
                        for label, p in choice.points)
    rot = choice.rotation
    rot_text = ("rotation 0" if not np.any(rot)
                else f"rotation ({', '.join(f'{v:.6g}' for v in rot)}) rad")
    now = datetime.datetime.now().strftime("%Y-%m-%d %H:%M")
    how = "".join(f"<li>{_e(n)}</li>" for n in choice.notes)
    dropped = "".join(f'<li class="bad">dropped: {_e(d)}</li>' for d in choice.dropped)
    points_html = (f'<div id="points" class="points muted"><p>{_e(choice.summary)}'
                   f".</p>{f'<ul>{how}{dropped}</ul>' if how or dropped else ''}</div>")
    return (f'<header class="top"><h1>{_e(title)}</h1>'
            f'<p class="meta">pkmstiff {__version__} &middot; virtual joint method &middot; '
            f"generated {now} &middot; characteristic points {_e(pt_text)} {_e(L0)}, "
            f"{_e(rot_text)}</p>{points_html}"
            f'<nav class="toc">{"".join(toc)}</nav></header>')


def _models_html(analyses) -> list:
    """The models section: each robot's summary (side by side for two)."""
    two = len(analyses) == 2
    letters = "AB" if two else [""]
    body = ['<h2 id="models">Models</h2>', '<div class="cols">' if two else "<div>"]
    for rid, ra in enumerate(analyses):
        tag = f" ({letters[rid]})" if two else ""
        body.append(f"<section><h3>{_e(ra.robot.name)}{tag}</h3>{_summary_html(ra.robot, rid)}"
                    "</section>")
    body.append("</div>")
    if two and analyses[0].robot.units != analyses[1].robot.units:
        body.append('<p class="note">The two robot files use different units: compare with care.</p>')
    return body


def _tables_html(analyses, digits) -> list:
    """The compliance tables (one per robot) and the loaded mode's wrench table."""
    two = len(analyses) == 2
    letters = "AB" if two else [""]
    body = ['<h2 id="tables">Compliance tables</h2>',
            '<p class="muted">Translational (k<sub>tran</sub>) and rotational (k<sub>rot</sub>) '
            "3&times;3 blocks of the Cartesian compliance C = K<sup>-1</sup> at the tool point, "
            "world frame, scaled as in the paper's Tables 1-2. Hover a number for its unscaled "
            "value; entries below 1e-10 of their block's largest entry (round-off) print as 0.</p>"]
    for rid, ra in enumerate(analyses):
        n_tab = rid + 1
        tag = f" ({letters[rid]})" if two else ""
        body.append(f"<h3>Table {n_tab}: translational and rotational compliance of "
                    f"{_e(ra.robot.name)}{tag}</h3>")
        body.append(_compliance_table_html(ra, rid, digits))
    load = analyses[0].load
    if load is not None:
        body.insert(2, load_statement_html(analyses))
        n = len(analyses) + 1
        if load.direct:
            body.append(f'<h2 id="deflections">Table {n}: deflections under the load</h2>')
            body.append(_deflection_table_html(analyses, digits))
        else:
            body.append(f'<h2 id="wrenches">Table {n}: wrenches for the loaded mode</h2>')
            body.append(_wrench_table_html(analyses, digits))
    return body


def _comparison_html(a: RobotAnalysis, b: RobotAnalysis, digits) -> list:
    """The comparison section of two robots: the ratios of their mean diagonal compliances."""
    return ['<h2 id="comparison">Comparison</h2>',
            f"<p>A = {_e(a.robot.name)}, B = {_e(b.robot.name)}. Ratios of the mean diagonal "
            "compliance (A/B): a ratio above 1 means B is stiffer.</p>",
            _ratio_table_html(a, b, digits)]


def _figures_html(analyses, options) -> str:
    """The figures section: the diagonal compliances and (``options["maps"]``) the workspace maps;
    a note instead when matplotlib is missing."""
    try:
        require("matplotlib", "plot", "the report's figures")
    except MissingDependencyError:
        return NO_MATPLOTLIB
    parts = []
    if any(p.ok for ra in analyses for p in ra.points):
        names = " (A) and ".join(ra.robot.name for ra in analyses) + (" (B)" if len(analyses) > 1 else "")
        parts.append(_figure_html(_diagonal_bars_figure(analyses),
                                  f"Diagonal compliances at the characteristic points: {names}",
                                  "fig-diagonals"))
    if options.get("maps", True):
        parts.append(_maps_html(analyses, options))
    return "\n".join(parts)


def check_output(output) -> Path:
    """``output`` as a Path that the report can be written to (its directory exists, it is not a
    directory), else a PkmstiffError: checked before any work."""
    output = Path(output)
    if output.parent and not output.parent.exists():
        raise PkmstiffError(f"cannot write {output}: directory {output.parent} does not exist")
    if output.is_dir():
        raise PkmstiffError(f"cannot write {output}: it is a directory")
    return output


def write_report(output, robots, **options) -> Path:
    """Build the report (:func:`build_report` options) and write it to ``output``; returns the path."""
    output = check_output(output)
    text = build_report(robots, **options)
    try:
        output.write_text(text, encoding="utf-8")
    except OSError as exc:
        raise PkmstiffError(f"cannot write {output}: {exc.strerror or exc}") from None
    return output
