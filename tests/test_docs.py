"""Executable documentation: every example of README.md and docs/*.md runs here, as written.

Each document runs in its own fresh working folder (a temporary folder holding a copy of
``examples/``, so that relative paths read as in the repository and the files the examples write
land there, not in the repository), its examples in the order they appear:

* ```` ```python ```` blocks run one after another in one fresh namespace (a session that starts
  empty: a block imports what it uses, or an earlier block of the same document does), statement
  by statement. Output is checked where the document shows it:

  - a statement whose last line ends with the comment ``# -> EXPECTED``: ``EXPECTED`` is what it
    prints, or for a bare expression what ``print(value)`` shows;
  - a ```` ```text ```` block right after a python block (nothing but blank lines between): the
    whole standard output of that block.

* ```` ```bash ```` / ```` ```sh ```` blocks: every command line (``\\`` continuations joined,
  ``&&`` chains split, shell comments dropped) runs as a subprocess with a timeout (``TIMEOUT``):
  ``pkmstiff ARGS`` as ``python -c "...pkmstiff.cli.main()" ARGS`` (the installed script's entry
  point), ``python ARGS``, both with this interpreter. The exit status must be 0, or ``N`` where
  the line ends with the comment ``# exit status N``.
* ```` ```console ```` blocks: lines ``$ COMMAND`` (the same rules), each followed by what it
  prints up to the next ``$`` line, compared with its standard output followed by its standard
  error; JSON shown there is compared with the printed JSON (``json_differs``).
* a block with ``file=NAME`` after its kind (```` ```yaml file=hinge.yaml ````) is written to
  ``NAME`` for the examples after it; YAML blocks must parse, and complete robot files
  (``format: pkmstiff/1``) must load. Other blocks (json schemas, formulas, synopses) are text;
  a shell-looking line in one (``$ ...``, or ``pkmstiff ...`` without a placeholder in CAPITALS) is
  an error: tag its block.

Comparing output (``matches``): whitespace runs are equal whatever their length (spacing around
brackets and separators is free); ``...`` stands for any text (lines, or part of a line: timings,
paths, what a document leaves out); every other character must be there, except numbers. **A
number is checked to the digits it is shown with**: |printed - shown| at most half a unit of its
last shown digit (plus 1e-9 relative), so ``2.78`` matches ``2.7815`` and ``2.780`` but not
``2.79``, and an integer (a count) must be equal; a zero written ``0`` (``0.``, ``-0``) means zero:
at most 1e-9 of the largest number shown beside it (round-off such as 1e-20 next to 2.78). This
is deterministic across CPUs, BLAS builds and both backends only because the documents show
computed numbers at a precision well above their round-off: at most 4-6 significant digits (the
library computes to about 1e-12, the command line prints 4), never a full-precision repr.

Left out, each by an explicit rule below with its reason (``SKIP_COMMANDS``, ``SKIP_PYTHON``;
reported as skipped tests): installing packages, the test suite itself, a Dask scheduler at a
network address, servers that run until stopped, and runs too long for CI (15 s or more; the test
suite computes the same elsewhere). A rule that no longer matches an example fails. Files that an
example reads but a reader brings along (a mesh, a CAD part) are made by ``FIXTURES``; a command
that must see a small machine runs under ``MEMORY_LIMITS``.
"""

from __future__ import annotations

import ast
import contextlib
import io
import json
import os
import re
import shlex
import shutil
import subprocess
import sys
import textwrap
import time
import traceback
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCUMENTS = ["README.md", *sorted(f"docs/{p.name}" for p in (ROOT / "docs").glob("*.md"))]
SHELL = {"bash", "sh", "shell", "console"}
KNOWN_LANGUAGES = SHELL | {"python", "yaml", "json", "text", ""}
#: per command (a subprocess); the longest documented command that runs takes 10-20 s
TIMEOUT = 240
#: the command line program, run by this interpreter (the installed script's entry point)
CLI = "import sys; sys.argv[0] = 'pkmstiff'; from pkmstiff.cli import main; sys.exit(main())"

#: commands not run: (pattern searched in the command, reason)
SKIP_COMMANDS = [
    (r"^pip install\b", "installs packages: CI installs the package with its test extras first "
                        "(.ci/run), and the tests run against that installation"),
    (r"^pytest\b", "runs this test suite"),
    (r"--scheduler tcp://", "needs a Dask scheduler running at that address"),
    (r"^dask (scheduler|worker)\b", "starts a Dask server that runs until it is stopped"),
    (r"^pkmstiff paper --identify --(per-robot|free-offset)\b",
     "fits of 13-18 s each on 2 cores (they would add a quarter to this file's time); the joint "
     "fit (pkmstiff paper --identify) runs here and in tests/test_paper.py"),
    (r"^pkmstiff link-fea bar --length 300 --width 15 --height 10 --E 70000 --nu 0.33 "
     r"--output leg.json$",
     "the default mesh of this bar is 79,000 DOFs, about 15 s on 2 cores; the same FEA runs in "
     "the Python example of docs/fea.md (Bar(300, 15, 10) at the default size)"),
]
#: commands run under an address-space limit (ulimit -v): (pattern, bytes, reason)
MEMORY_LIMITS = [
    (r"^pkmstiff link-fea cylinder --length 300 --diameter 20 --E 70000 --nu 0.33 --size 5 "
     r"--refine 2$", 8 << 30,
     "docs/fea.md shows it refused on a machine with 7.6 GB free; with 8 GiB of address space it "
     "is refused (before meshing, in a second) on any machine, as shown"),
]
#: python blocks not run: (pattern searched in the block, reason)
SKIP_PYTHON = [
    (r'out="/data/cube\.npz"', "a 10^7-point map: 7.1 GB written to /data and about 15 min on 2 "
                               "cores; tests/test_maps_stream.py streams small maps the same way"),
]
#: documents taking 15 s or more (FEA, fits, Dask workers): pytest -m "not slow" leaves them out
SLOW = {"docs/fea.md", "docs/sweep.md", "docs/validation.md"}
#: optional dependencies (the test extra) that a document's examples need
REQUIRES = {"docs/fea.md": ["skfem", "gmsh"], "docs/maps.md": ["matplotlib"],
            "docs/report.md": ["matplotlib"], "docs/gravity.md": ["matplotlib"], "docs/identification.md": ["matplotlib"],
            "docs/sweep.md": ["dask.distributed"]}


# -- reading the documents -------------------------------------------------------------------------

@dataclass
class Block:
    """A fenced code block: ``line`` is the document line of its first content line."""

    doc: str
    lang: str
    attrs: dict
    text: str
    line: int
    fence: int   # line of the opening fence
    end: int     # line of the closing fence


def read_blocks(doc: str) -> list[Block]:
    """The fenced code blocks of a document, in order (an unclosed block is an error)."""
    lines = (ROOT / doc).read_text(encoding="utf-8").splitlines()
    blocks, i = [], 0
    while i < len(lines):
        m = re.match(r"^( *)```(.*)$", lines[i])
        if not m:
            i += 1
            continue
        indent, info = len(m[1]), m[2].split()
        j, body = i + 1, []
        while j < len(lines) and not re.match(r"^ *```\s*$", lines[j]):
            assert not lines[j].lstrip().startswith("```"), (
                f"{doc}:{j + 1}: a fence with text after it does not close the block of line "
                f"{i + 1}")
            body.append(lines[j][indent:] if not lines[j][:indent].strip() else lines[j])
            j += 1
        assert j < len(lines), f"{doc}:{i + 1}: code block never closed"
        attrs = dict(a.split("=", 1) for a in info[1:] if "=" in a)
        blocks.append(Block(doc, info[0] if info else "", attrs, "\n".join(body) + "\n",
                            i + 2, i + 1, j + 1))
        i = j + 1
    return blocks


@dataclass
class Command:
    """A shell command of a document, with what it is documented to print and return."""

    doc: str
    line: int
    text: str
    expected: str | None = None
    status: int = 0


@dataclass
class PythonBlock:
    block: Block
    expected: str | None = None


def _logical_lines(text: str, first: int):
    """(line number, text) of the lines of a shell block, ``\\`` continuations joined."""
    pending, start = "", None
    for k, raw in enumerate(text.splitlines()):
        if start is None:
            start = first + k
        if raw.rstrip().endswith("\\"):
            pending += raw.rstrip()[:-1] + " "
            continue
        yield start, pending + raw
        pending, start = "", None
    if pending:
        yield start, pending


def _commands_of_line(doc: str, line: int, text: str, expected: str | None = None) -> list[Command]:
    status = re.search(r"#\s*exit status (\d+)\s*$", text)
    words = shlex.split(text, comments=True)
    if not words:
        return []
    parts = " ".join(shlex.quote(w) if w != "&&" else w for w in words).split(" && ")
    commands = [Command(doc, line, part) for part in parts]
    commands[-1].expected = expected
    commands[-1].status = int(status[1]) if status else 0
    return commands


def commands_of(block: Block) -> list[Command]:
    """The commands of a shell block; in a console block each with the output shown after it."""
    if block.lang != "console":
        return [c for n, text in _logical_lines(block.text, block.line)
                for c in _commands_of_line(block.doc, n, text)]
    commands, current, output = [], None, []
    for n, text in _logical_lines(block.text, block.line):
        if text.startswith("$ "):
            if current:
                commands += _commands_of_line(block.doc, *current, "\n".join(output))
            current, output = (n, text[2:]), []
        else:
            assert current, f"{block.doc}:{n}: console block output before any '$ ' command"
            output.append(text)
    if current:
        commands += _commands_of_line(block.doc, *current, "\n".join(output))
    return commands


def examples_of(doc: str) -> list:
    """The document's runnable examples in order: PythonBlock, Command and Block (a yaml block)."""
    blocks = read_blocks(doc)
    lines = (ROOT / doc).read_text(encoding="utf-8").splitlines()
    items = []
    for k, block in enumerate(blocks):
        assert block.lang in KNOWN_LANGUAGES, f"{doc}:{block.fence}: a {block.lang!r} block?"
        if block.lang == "python":
            nxt = blocks[k + 1] if k + 1 < len(blocks) else None
            between = lines[block.end:nxt.fence - 1] if nxt else ["x"]
            follows = nxt is not None and nxt.lang == "text" and not any(s.strip() for s in between)
            items.append(PythonBlock(block, nxt.text if follows else None))
        elif block.lang in SHELL:
            items += commands_of(block)
        elif block.lang == "yaml" or "file" in block.attrs:
            items.append(block)
        else:
            for n, text in enumerate(block.text.splitlines(), block.line):
                shell_like = text.startswith("$ ") or (
                    text.startswith("pkmstiff ") and not re.search(r"\b[A-Z][A-Z0-9_]+\b", text))
                assert not shell_like, (f"{doc}:{n}: a command in a {block.lang or 'plain'} block "
                                        "is never run: tag the block bash or console")
    return items


def skip_reason(item) -> str | None:
    if isinstance(item, Command):
        rules, text = SKIP_COMMANDS, item.text
    elif isinstance(item, PythonBlock):
        rules, text = SKIP_PYTHON, item.block.text
    else:
        return None
    for pattern, reason in rules:
        if re.search(pattern, text):
            return reason
    return None


# -- comparing output ------------------------------------------------------------------------------

NUMBER = r"[-+]?(?:\d{1,3}(?:,\d{3})+(?:\.\d*)?|\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
_TOKEN = re.compile(rf"(?P<num>{NUMBER})|(?P<ws>\s+)|(?P<punct>[\[\](),;:=])|(?P<other>.)", re.S)
_ELLIPSIS = re.compile(r"(\s*)(?:\.\.\.|…)(\s*)")


def _shown_tolerance(shown: str, scale: float) -> float:
    """How far a value may be from the number ``shown``: half a unit of its last digit; a zero
    without decimals is zero (round-off: 1e-9 of the largest number ``scale`` shown beside it)."""
    mantissa, _, exponent = shown.replace(",", "").lower().partition("e")
    decimals = mantissa.partition(".")[2]
    value = float(shown.replace(",", ""))
    if value == 0 and not decimals:
        return 1e-9 * scale
    unit = 10.0 ** (int(exponent or 0) - len(decimals))
    return 0.5 * unit * (1 + 1e-9) + 1e-9 * abs(value)


@dataclass
class _Piece:
    """A ``...``-free piece of expected output: its regex and its numbers as shown."""

    regex: re.Pattern
    numbers: list
    boundary_before: bool   # '... piece': starts a word of the output
    boundary_after: bool    # 'piece ...': ends one


def _piece(text: str, before: bool, after: bool) -> _Piece:
    tokens = [(m.lastgroup, m.group()) for m in _TOKEN.finditer(text)]
    pattern, numbers = [], []
    for k, (kind, value) in enumerate(tokens):
        if kind == "num":
            pattern.append(f"({NUMBER})")
            numbers.append(value)
        elif kind == "ws":
            near_punct = any(0 <= j < len(tokens) and tokens[j][0] == "punct"
                             for j in (k - 1, k + 1))
            pattern.append(r"\s*" if near_punct else r"\s+")
        elif kind == "punct":               # brackets and separators: spacing is free
            pattern.append(r"\s*" + re.escape(value) + r"\s*")
        else:
            pattern.append(re.escape(value))
    return _Piece(re.compile("".join(pattern), re.S), numbers, before, after)


def _numbers_agree(shown: list, actual: tuple) -> bool:
    values = [float(s.replace(",", "")) for s in shown]
    scale = max((abs(v) for v in values), default=0.0) or 1.0
    return all(abs(float(a.replace(",", "")) - v) <= _shown_tolerance(s, scale)
               for s, v, a in zip(shown, values, actual))


def matches(expected: str, actual: str) -> bool:
    """Whether ``actual`` output is what a document shows as ``expected`` (the module's rules)."""
    expected, actual = expected.strip(), actual.strip()
    parts = _ELLIPSIS.split(expected)   # text, ws, ws, text, ws, ws, text ...
    texts = parts[0::3]
    pieces = []
    for k, text in enumerate(texts):
        before = k > 0 and bool(parts[3 * k - 1])
        after = k < len(texts) - 1 and bool(parts[3 * k + 1])
        pieces.append(_piece(text, before, after) if text else None)

    def fits(piece, m) -> bool:
        start, end = m.span()
        # a piece's pattern may begin or end with optional spacing: a boundary is on either side
        if piece.boundary_before and start > 0 and not (actual[start - 1].isspace()
                                                        or actual[start:start + 1].isspace()):
            return False
        if piece.boundary_after and end < len(actual) and not (actual[end].isspace()
                                                               or actual[end - 1].isspace()):
            return False
        return _numbers_agree(piece.numbers, m.groups())

    def from_here(k: int, pos: int) -> bool:
        piece, last = pieces[k], k == len(pieces) - 1
        if piece is None:                     # empty text between two '...' or at an end
            return True if last else from_here(k + 1, pos)
        starts = [pos] if k == 0 else range(pos, len(actual) + 1)
        regex = re.compile(piece.regex.pattern + r"\Z", re.S) if last else piece.regex
        for start in starts:
            m = regex.match(actual, start)
            if m and fits(piece, m) and (last or from_here(k + 1, m.end())):
                return True
        return False

    return from_here(0, 0)


class _Shown(str):
    """A number of a document's JSON, as written."""


def _numbers_in(value):
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        yield abs(value)
    elif isinstance(value, list):
        for item in value:
            yield from _numbers_in(item)


def json_differs(shown, actual, where="", scale=None) -> str | None:
    """Where a document's JSON differs from printed JSON, or None. Numbers as in ``matches`` (a
    zero relative to the largest number of the enclosing top-level array, e.g. its 6x6 matrix);
    a string containing ``...`` stands for any value; an array of objects may be shown shortened
    to its first items (a document abbreviates); objects have the same keys."""
    if isinstance(shown, _Shown):
        ok = isinstance(actual, (int, float)) and not isinstance(actual, bool) and abs(
            actual - float(shown)) <= _shown_tolerance(shown, scale or 1.0)
        return None if ok else f"{where}: shown {shown}, printed {actual!r}"
    if isinstance(shown, str) and "..." in shown:
        return None
    if isinstance(shown, dict):
        if not isinstance(actual, dict) or set(shown) != set(actual):
            return f"{where}: shown the keys {sorted(shown)}, printed {actual!r:.200}"
        for key in shown:
            d = json_differs(shown[key], actual[key], f"{where}.{key}")
            if d:
                return d
        return None
    if isinstance(shown, list):
        if not isinstance(actual, list):
            return f"{where}: shown a list, printed {actual!r:.200}"
        scale = scale or max(_numbers_in(actual), default=1.0) or 1.0
        shortened = shown and all(isinstance(x, dict) for x in shown) and len(shown) < len(actual)
        if len(shown) != len(actual) and not shortened:
            return f"{where}: shown {len(shown)} items, printed {len(actual)}"
        for k, (a, b) in enumerate(zip(shown, actual)):
            d = json_differs(a, b, f"{where}[{k}]", scale)
            if d:
                return d
        return None
    return None if shown == actual and type(shown) is type(actual) else \
        f"{where}: shown {shown!r}, printed {actual!r}"


def _as_shown_json(text: str):
    """A document's JSON output with its numbers as written, or None if it is not JSON."""
    if not text.lstrip().startswith(("{", "[")):
        return None
    try:
        return json.loads(text, parse_float=_Shown, parse_int=_Shown)
    except ValueError:
        return None


# -- running -------------------------------------------------------------------------------------

class _Tee(io.TextIOBase):
    def __init__(self, *streams):
        self.streams = streams

    def write(self, text):
        for stream in self.streams:
            stream.write(text)
        return len(text)


_ARROW = re.compile(r"#\s*->\s?(.*)$")


def run_python(item: PythonBlock, namespace: dict) -> list[str]:
    """Run a python block statement by statement; the failures (an exception stops the block)."""
    block = item.block
    tree = ast.parse(block.text, filename=block.doc)
    ast.increment_lineno(tree, block.line - 1)
    source = block.text.splitlines()
    failures, everything = [], io.StringIO()
    ends = {stmt.end_lineno for stmt in tree.body}
    for n, text in enumerate(source, block.line):
        if _ARROW.search(text) and n not in ends:
            failures.append(f"{block.doc}:{n}: a '# ->' comment ends a statement's last line only")
    for stmt in tree.body:
        arrow = _ARROW.search(source[stmt.end_lineno - block.line])
        printed, value = io.StringIO(), None
        try:
            with contextlib.redirect_stdout(_Tee(printed, everything)):
                if arrow and isinstance(stmt, ast.Expr):
                    code = compile(ast.Expression(stmt.value), block.doc, "eval")
                    value = eval(code, namespace)  # noqa: S307 - the documents' own examples
                else:
                    code = compile(ast.Module([stmt], []), block.doc, "exec")
                    exec(code, namespace)  # noqa: S102 - the documents' own examples
        except Exception as exc:  # noqa: BLE001 - reported as the document's failure
            trace = traceback.format_exception(type(exc), exc, exc.__traceback__.tb_next)
            failures.append(f"{block.doc}:{stmt.lineno}: the python example raised\n"
                            + "".join(trace[-20:]))
            raise _Stop(failures) from None
        shown = printed.getvalue() + ("" if value is None else f"{value}\n")  # a value: as print
        if arrow and not matches(arrow[1], shown):
            failures.append(f"{block.doc}:{stmt.end_lineno}: shows  {arrow[1].strip()}\n"
                            f"    but it prints  {shown.strip()}")
    if item.expected is not None and not matches(item.expected, everything.getvalue()):
        failures.append(f"{block.doc}:{block.line}: the block prints other than the text block "
                        f"after it:\n--- shown\n{item.expected}--- printed\n"
                        f"{everything.getvalue()}")
    return failures


class _Stop(Exception):
    def __init__(self, failures):
        super().__init__("python example failed")
        self.failures = failures


def run_command(command: Command, workdir: Path) -> list[str]:
    """Run one documented command; the failures (exit status, output)."""
    words = shlex.split(command.text)
    program, args = words[0], words[1:]
    if program == "pkmstiff":
        argv = [sys.executable, "-c", CLI, *args]
    elif program == "python":
        argv = [sys.executable, *args]
    else:
        return [f"{command.doc}:{command.line}: no rule runs `{command.text}`: add one (or a skip "
                "rule with its reason) to tests/test_docs.py"]
    limits = [limit for pattern, limit, _ in MEMORY_LIMITS if re.search(pattern, command.text)]

    def limit_memory():
        import resource

        resource.setrlimit(resource.RLIMIT_AS, (limits[0], limits[0]))

    start, cpu = time.perf_counter(), _children_cpu()
    try:
        done = subprocess.run(argv, cwd=workdir, capture_output=True, text=True, timeout=TIMEOUT,
                              stdin=subprocess.DEVNULL, check=False,
                              preexec_fn=limit_memory if limits else None)  # noqa: PLW1509
    except subprocess.TimeoutExpired:
        return [f"{command.doc}:{command.line}: `{command.text}` ran longer than {TIMEOUT} s"]
    DURATIONS.append((time.perf_counter() - start, _children_cpu() - cpu,
                      f"{command.doc}:{command.line}: {command.text[:90]}"))
    failures = []
    if done.returncode != command.status:
        failures.append(f"{command.doc}:{command.line}: `{command.text}` exited with status "
                        f"{done.returncode}, documented {command.status}\n"
                        f"stderr: {done.stderr[-3000:]}")
    shown_json = _as_shown_json(command.expected or "")
    if shown_json is not None:
        try:
            difference = json_differs(shown_json, json.loads(done.stdout))
        except ValueError as exc:
            difference = f"the output is not JSON ({exc}): {done.stdout[:300]}"
        if difference:
            failures.append(f"{command.doc}:{command.line}: `{command.text}` prints other JSON "
                            f"than shown: {difference}")
    elif command.expected is not None and not matches(command.expected, done.stdout + done.stderr):
        failures.append(f"{command.doc}:{command.line}: `{command.text}` prints other than shown:\n"
                        f"--- shown\n{command.expected}\n--- printed\n{done.stdout}{done.stderr}")
    return failures


def check_yaml(block: Block, workdir: Path) -> list[str]:
    """A block ``file=NAME`` is written to NAME; a YAML block parses; a complete robot file
    (``format: pkmstiff/1``) loads."""
    import yaml

    if block.lang != "yaml":
        (workdir / block.attrs["file"]).write_text(block.text, encoding="utf-8")
        return []
    try:
        data = yaml.safe_load(block.text)
    except yaml.YAMLError as exc:
        return [f"{block.doc}:{block.line}: the YAML block does not parse: {exc}"]
    name = block.attrs.get("file")
    if name:
        (workdir / name).write_text(block.text, encoding="utf-8")
    if isinstance(data, dict) and data.get("format") == "pkmstiff/1":
        import pkmstiff

        path = workdir / (name or "doc_robot.yaml")
        path.write_text(block.text, encoding="utf-8")
        try:
            pkmstiff.load(path)
        except Exception as exc:  # noqa: BLE001
            return [f"{block.doc}:{block.line}: the robot file of the block does not load: {exc}"]
    return []


#: (wall s, CPU s, what) of every command run (printed with PKMSTIFF_DOCS_TIMES=1)
DURATIONS: list = []


def _children_cpu() -> float:
    import resource

    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def _make_leg_msh(folder: Path):
    """leg.msh for docs/fea.md: a d 20 x 300 cylinder along x, quadratic tetrahedra at size 10,
    physical surfaces 'root' (x = 0) and 'tip' (x = 300) and a physical volume."""
    _gmsh(folder, """
        v = occ.addCylinder(0, 0, 0, 300, 0, 0, 10)
        occ.synchronize()
        faces = gmsh.model.getBoundary([(3, v)], oriented=False)
        def at(x):
            return [t for d, t in faces
                    if abs(gmsh.model.occ.getCenterOfMass(2, t)[0] - x) < 1e-6]
        gmsh.model.addPhysicalGroup(2, at(0.0), name="root")
        gmsh.model.addPhysicalGroup(2, at(300.0), name="tip")
        gmsh.model.addPhysicalGroup(3, [v], name="leg")
        gmsh.option.setNumber("Mesh.MeshSizeMax", 10.0)
        gmsh.model.mesh.generate(3)
        gmsh.model.mesh.setOrder(2)
        gmsh.write("leg.msh")
    """)


def _make_leg_step(folder: Path):
    """leg.step for docs/fea.md: an L-bracket of section 30 x 30, 200 mm along x, then up to
    z = 150 (its fixed face x = min, its interface z = max, the reference (200, 0, 150))."""
    _gmsh(folder, """
        a = occ.addBox(0, -15, -15, 215, 30, 30)
        b = occ.addBox(185, -15, -15, 30, 30, 165)
        occ.fuse([(3, a)], [(3, b)])
        occ.synchronize()
        gmsh.write("leg.step")
    """)


def _gmsh(folder: Path, body: str):
    """Run a gmsh script (``occ`` = gmsh.model.occ) in a subprocess: gmsh is process-wide."""
    script = ("import gmsh\ngmsh.initialize(['-noenv'])\n"
              "gmsh.option.setNumber('General.Terminal', 0)\nocc = gmsh.model.occ\n"
              + textwrap.dedent(body) + "gmsh.finalize()\n")
    subprocess.run([sys.executable, "-c", script], cwd=folder, check=True, timeout=120,
                   capture_output=True)


#: files an example reads that the document does not make (a reader's own mesh or CAD part)
FIXTURES = {"docs/fea.md": [_make_leg_msh, _make_leg_step]}


def run_document(doc: str, workdir: Path) -> list[str]:
    """Run every example of a document in ``workdir`` (but those a rule skips); the failures."""
    import pkmstiff

    shutil.copytree(ROOT / "examples", workdir / "examples")
    for make in FIXTURES.get(doc, ()):
        make(workdir)
    failures, namespace, stopped = [], {"__name__": "__main__"}, None
    cwd = os.getcwd()
    os.chdir(workdir)
    # The python blocks run on one backend whatever this process did before: under "auto" they
    # would run on the kernels once an earlier test loaded them, where a reader's fresh process
    # runs such small examples on numpy (the automatic choice); round-off of the other backend
    # would then change printed digits (an identification's evaluation count). The commands run
    # in fresh processes, under the automatic choice, as a reader runs them.
    block_backend = os.environ.get("PKMSTIFF_BACKEND", "numpy")
    pkmstiff.set_backend(block_backend)
    try:
        for item in examples_of(doc):
            if skip_reason(item):
                continue
            if isinstance(item, PythonBlock):
                start, cpu = time.perf_counter(), time.process_time()
                if stopped:
                    failures.append(f"{doc}:{item.block.line}: not run: the python example "
                                    f"of {stopped} failed")
                    continue
                try:
                    failures += run_python(item, namespace)
                except _Stop as stop:
                    failures += stop.failures
                    stopped = f"line {item.block.line}"
                DURATIONS.append((time.perf_counter() - start, time.process_time() - cpu,
                                  f"{doc}:{item.block.line}: python block"))
            elif isinstance(item, Command):
                failures += run_command(item, workdir)
            else:
                failures += check_yaml(item, workdir)
    finally:
        os.chdir(cwd)
        pkmstiff.set_backend(os.environ.get("PKMSTIFF_BACKEND", "auto"))  # a block may switch it
    return failures


# -- the tests -----------------------------------------------------------------------------------

def _skipped_examples():
    """The reason of every example a rule leaves out (id: where, what), one skipped test each."""
    out = []
    for doc in DOCUMENTS:
        try:
            items = examples_of(doc)
        except AssertionError:       # a malformed document: its own test reports it
            continue
        for item in items:
            reason = skip_reason(item)
            if reason:
                line = item.line if isinstance(item, Command) else item.block.line
                what = item.text if isinstance(item, Command) else "python block"
                out.append(pytest.param(reason, id=f"{doc}:{line} {what[:60]}"))
    return out


@pytest.mark.parametrize("doc", [pytest.param(d, marks=pytest.mark.slow) if d in SLOW else d
                                 for d in DOCUMENTS])
def test_the_examples_of_the_document_run_as_written(doc, tmp_path):
    for module in REQUIRES.get(doc, ()):
        pytest.importorskip(module, reason=f"{doc} needs {module}: pip install '.[test]'")
    failures = run_document(doc, tmp_path)
    if os.environ.get("PKMSTIFF_DOCS_TIMES"):
        sys.stderr.write("".join(f"\n{s:7.2f} s wall {c:7.2f} s CPU  {what}"
                                 for s, c, what in DURATIONS if what.startswith(doc)) + "\n")
    assert not failures, f"{len(failures)} example(s) of {doc} fail:\n\n" + "\n\n".join(failures)


@pytest.mark.parametrize("reason", _skipped_examples())
def test_example_left_out_by_a_rule(reason):
    """The examples a rule leaves out, one skipped test each, with the rule's reason."""
    pytest.skip(reason)


def test_every_skip_rule_is_used():
    """A rule that no longer matches an example is stale: remove it."""
    items = [item for doc in DOCUMENTS for item in examples_of(doc)]
    for pattern, reason in SKIP_COMMANDS:
        assert any(isinstance(i, Command) and re.search(pattern, i.text) for i in items), pattern
    for pattern, reason in SKIP_PYTHON:
        assert any(isinstance(i, PythonBlock) and re.search(pattern, i.block.text)
                   for i in items), pattern
    for pattern, _, _ in MEMORY_LIMITS:
        assert any(isinstance(i, Command) and re.search(pattern, i.text) for i in items), pattern
    assert set(FIXTURES) | SLOW | set(REQUIRES) <= set(DOCUMENTS)


def test_every_document_has_examples_and_every_example_is_read():
    """Each document is found, and its blocks are of known kinds (examples_of asserts it)."""
    assert "README.md" in DOCUMENTS and "docs/user-guide.md" in DOCUMENTS
    for doc in DOCUMENTS:
        examples_of(doc)


def test_the_complete_robot_file_example_is_the_shipped_3puu():
    """docs/robot-file.md's complete example is examples/orthoglide_3puu.yaml (but its
    description), so the numbers it shows are the shipped model's."""
    import yaml

    block = next(b for b in read_blocks("docs/robot-file.md") if b.lang == "yaml")
    shown = yaml.safe_load(block.text)
    shipped = yaml.safe_load((ROOT / "examples/orthoglide_3puu.yaml").read_text(encoding="utf-8"))
    shown.pop("description"), shipped.pop("description")
    assert shown == shipped


#: docs/validation.md's tables (heading there) and the section of ``pkmstiff paper`` they show
VALIDATION_TABLES = {"Table 1: 3-PUU": "Table 1: 3-PUU", "Table 2: 3-PRPaR": "Table 2: 3-PRPaR",
                     "Change by loading": "Change by loading",
                     "Principal compliances": "Principal compliances",
                     "Table 3: wrenches": "Table 3: wrench"}
_CELL_NUMBER = re.compile(r"^([-+]?\d[\d,]*\.?\d*(?:e[-+]?\d+)?)\s*%?\s*[~*]?$")


def _row_key_and_numbers(cells):
    """(leading text cells, the cells after them: a number as shown, or None for text)."""
    k = next((i for i, c in enumerate(cells) if _CELL_NUMBER.match(c)), len(cells))
    return tuple(cells[:k]), [m[1] if (m := _CELL_NUMBER.match(c)) else None for c in cells[k:]]


def test_the_validation_tables_are_what_pkmstiff_paper_prints(tmp_path):
    """docs/validation.md, section 3, shows the tables of ``pkmstiff paper`` (both robots, both
    modes, the wrenches): every number of its rows is the printed one, to the digits shown."""
    # run in the repository (its examples/), as validation.md does: an installed, non-editable
    # pkmstiff finds the example robot files only there (CI installs it that way)
    done = subprocess.run([sys.executable, "-c", CLI, "paper"], cwd=ROOT, capture_output=True,
                          text=True, timeout=TIMEOUT, check=True)
    printed, section = {}, None
    for line in done.stdout.splitlines():
        title = next((t for t in VALIDATION_TABLES.values() if line.startswith(t)), None)
        if title or not line.strip():
            section = title
        elif section:
            printed[(section, *_row_key_and_numbers(line.split())[0])] = line.split()
    doc, section, checked = (ROOT / "docs/validation.md").read_text(encoding="utf-8"), None, 0
    for n, line in enumerate(doc.splitlines(), 1):
        if line.startswith("#"):
            section = next((VALIDATION_TABLES[h] for h in VALIDATION_TABLES if h in line), None)
        if not (section and line.startswith("|") and not line.startswith("|---")):
            continue
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        key, shown = _row_key_and_numbers(cells)
        if not any(shown):
            continue   # the header
        row = printed.get((section, *key))
        assert row, f"docs/validation.md:{n}: no row {key} in pkmstiff paper's {section!r} table"
        actual = [_CELL_NUMBER.match(c) for c in row[len(key):]]
        for value, m in zip(shown, actual):
            if value is not None:
                assert m and abs(float(m[1].replace(",", "")) - float(value.replace(",", ""))) <= \
                    _shown_tolerance(value, 1.0), \
                    f"docs/validation.md:{n}: shows {value}, pkmstiff paper prints {m and m[1]}"
                checked += 1
    assert checked > 200


@pytest.mark.parametrize("expected, actual, ok", [
    ("2.78", "2.7815", True), ("2.78", "2.780", True), ("2.78", "2.79", False),
    ("[0.000278 0.000278]", "[0.00027815 0.00027815]", True),
    ("[-168.8926] [0. 0.]", "[-168.89256] [ 1.2e-17 -3e-16]", True),
    ("[0 1.571]", "[2.22044605e-16 1.57079633e+00]", True),
    ("[0 1.571]", "[0.01 1.5708]", False),
    ("0.00", "0.004", True), ("0", "0.004", False),
    ("2221", "2221", True), ("2221", "2220", False), ("1,100,000 DOFs", "1,100,000 DOFs", True),
    ("a ... b", "a x y\nz b", True), ("... b", "a b", True), ("a ...", "a b", True),
    ("a b", "a b c", False), ("a ...", "b a", False),
    ("residual 689.2 (...)", "residual 689.2 (length units, after 54)", True),
    ("residual 689.2 (...)", "residual 688.5 (length units)", False),
    ("x  =  1", "x = 1", True), ("Q0 at (0, 0, 0)", "Q0 at (0, 0, 0)", True),
    ("a [0, 0]\n...\nc", "a [0, 0]\nb\nc", True), ("... 2.78", "12.78", False),
])
def test_output_comparison(expected, actual, ok):
    assert matches(expected, actual) is ok


def test_json_comparison():
    shown = _as_shown_json('{"k": [[3594.4, 0], [0, 2.079e-06]], "rank": 6, "c": null, '
                           '"chains": [{"name": "x"}], "s": "... as above ..."}')
    printed = {"k": [[3594.35, 1e-13], [1e-20, 2.0792e-06]], "rank": 6, "c": None,
               "chains": [{"name": "x"}, {"name": "y"}], "s": [[1.0]]}
    assert json_differs(shown, printed) is None
    for key, value in [("k", [[3594.5, 0], [0, 2.079e-06]]), ("rank", 5), ("c", 0),
                       ("k", [[3594.4, 1e-3], [0, 2.079e-06]]), ("chains", [{"name": "y"}])]:
        assert json_differs(shown, {**printed, key: value}) is not None, key
    assert json_differs(shown, {k: v for k, v in printed.items() if k != "c"}) is not None


def test_python_output_checks():
    """``# ->`` lines and a following text block are checked; an example's error is reported."""
    def run(text, expected=None):
        block = Block("doc.md", "python", {}, text, 10, 9, 10 + text.count("\n"))
        try:
            return run_python(PythonBlock(block, expected), {})
        except _Stop as stop:
            return stop.failures

    assert run("x = 2\nx + 1  # -> 3\nprint(x)  # -> 2\n", "2\n") == []
    assert "doc.md:11: shows  4" in run("x = 2\nx + 1  # -> 4\n")[0]
    assert "prints other than the text block" in run("print(1)\n", "2\n")[0]
    assert "doc.md:11: the python example raised" in run("x = 1\n1 / 0\n")[0]
    assert "ends a statement's last line" in run("f = max(1,  # -> 1\n        0)\n")[0]



def test_shell_blocks_are_read():
    console = Block("d.md", "console", {},
                    "$ pkmstiff a \\\n    --b 1   # exit status 2\nout 1\n...\n$ pkmstiff c\n", 5, 4, 11)
    assert [(c.line, c.text, c.status, c.expected) for c in commands_of(console)] == [
        (5, "pkmstiff a --b 1", 2, "out 1\n..."), (9, "pkmstiff c", 0, "")]
    bash = Block("d.md", "bash", {}, "pip install . && pkmstiff x 'a b'   # note\n\n# only\n", 3, 2, 7)
    assert [(c.line, c.text) for c in commands_of(bash)] == [(3, "pip install ."),
                                                            (3, "pkmstiff x 'a b'")]
