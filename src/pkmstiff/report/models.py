"""The report's model summary of one robot: name, file, units, chains (grouped when equal) and
virtual springs (stiffness in the file's units)."""

from __future__ import annotations

import numpy as np

from .._util.yamlio import read_yaml
from ..errors import PkmstiffError
from .markup import _e, _units, format_number

__all__: list = []


def _robot_description(robot) -> str | None:
    """The robot file's ``description:`` (the Robot object does not keep it)."""
    src = getattr(robot, "source", None)
    if not src:
        return None
    try:
        data = read_yaml(src)  # the reader's limits (size, nesting, aliases) apply here too
    except PkmstiffError:  # informative only: the robot was read from it before
        return None
    d = data.get("description") if isinstance(data, dict) else None
    return " ".join(str(d).split()) if d else None


def _spring_text(chain, block, L, F) -> str:
    """A spring's stiffness as text: the value of a 1-dof spring, the diagonal of a 6x6 one."""
    K = np.asarray(block.stiffness, dtype=float)
    if K.shape == (1, 1):
        var = chain.variables[chain.theta[block.theta[0]]]
        unit = f"{F}/{L}" if var.prismatic else f"{F} {L}/rad"
        return f"{format_number(K[0, 0], 4)} {unit}"
    d = np.diag(K)
    tr = ", ".join(format_number(v, 3) for v in d[:3])
    rot = ", ".join(format_number(v, 3) for v in d[3:])
    coupled = np.abs(K - np.diag(d)).max() > 1e-9 * np.abs(K).max()
    text = f"diag T ({tr}) {F}/{L}; R ({rot}) {F} {L}/rad"
    if coupled:
        text += "; with coupling terms"
    if block.depends_on is not None:
        text += " (posture dependent; value at the initial posture)"
    return text


def _summary_html(robot, rid) -> str:
    """The model summary of ``robot`` (report letter index ``rid``): overview, chains, springs."""
    L, F = _units(robot)
    parts = [f'<section class="summary" id="model-{rid}">']
    desc = _robot_description(robot)
    src = getattr(robot, "source", None)
    parts.append('<table class="grid">')
    parts.append(f"<tr><th>Name</th><td>{_e(robot.name)}</td></tr>")
    if src:
        parts.append(f'<tr><th>File</th><td class="mono">{_e(src)}</td></tr>')
    parts.append(f"<tr><th>Units</th><td>length {_e(L)}, force {_e(F)}, angles rad</td></tr>")
    parts.append(f"<tr><th>Chains</th><td>{len(robot.chains)}</td></tr>")
    parts.append(f"<tr><th>Length scale</th><td>{robot.length_scale:.4g} {_e(L)}</td></tr>")
    parts.append("</table>")
    if desc:
        parts.append(f'<p class="desc muted">{_e(desc)}</p>')
    parts += _chains_rows(robot)
    parts += _springs_rows(robot, L, F)
    return "\n".join(parts)


def _chains_rows(robot) -> list:
    """The chains table (HTML lines): chains with the same elements and springs share a row."""
    parts = ['<table class="grid chains"><tr><th>Chains</th><th>Elements (base to tool)</th>'
             '<th class="num">actuated</th><th class="num">passive</th>'
             '<th class="num">spring vars</th><th>Springs</th></tr>']
    groups = {}  # chains with the same elements and springs share a row (e.g. the Orthoglide's)
    for c in robot.chains:
        key = (tuple((el.kind, el.label) for el in c.elements),
               tuple((b.name, b.kind, np.asarray(b.stiffness).tobytes()) for b in c.springs))
        groups.setdefault(key, []).append(c)
    for chains in groups.values():
        c = chains[0]
        elements = " &rarr; ".join(
            f"<span title=\"{_e(el.kind)}\">{_e(el.label)}</span>" for el in c.elements
            if el.kind not in ("fixed", "mass"))
        springs = ", ".join(f"{_e(b.name)} ({_e(b.kind)})" for b in c.springs)
        names = ", ".join(_e(ch.name) for ch in chains)
        parts.append(f"<tr><td>{names}</td><td>{elements}</td><td class=\"num\">{len(c.actuated)}"
                     f"</td><td class=\"num\">{len(c.passive)}</td><td class=\"num\">{len(c.theta)}</td>"
                     f"<td>{springs}</td></tr>")
    parts.append("</table>")
    return parts


def _springs_rows(robot, L, F) -> list:
    """The springs table (HTML lines), one row per distinct spring (same name, kind and stiffness
    in several chains), closing the summary's section."""
    seen = {}
    for c in robot.chains:
        for b in c.springs:
            key = (b.name, b.kind, np.asarray(b.stiffness).tobytes())
            if key in seen:
                seen[key][1].append(c.name)
            else:
                seen[key] = (_spring_text(c, b, L, F), [c.name], b)
    parts = ['<table class="grid springs"><tr><th>Spring</th><th>Kind</th><th>Size</th>'
             '<th>Stiffness</th><th>Chains</th></tr>']
    for (name, kind, _), (text, chains, b) in seen.items():
        k = len(b.theta)
        parts.append(f"<tr><td>{_e(name)}</td><td>{_e(kind)}</td><td>{k}-dof</td><td>{_e(text)}</td>"
                     f"<td>{_e(', '.join(chains))}</td></tr>")
    parts.append("</table></section>")
    return parts
