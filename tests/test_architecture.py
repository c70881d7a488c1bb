"""The package's layering (docs/architecture.md): built from the source, checked on every run.

Every import of a pkmstiff module by another, at the top of a module or inside a function (only
``if TYPE_CHECKING:`` blocks are left out: they never run), must go down the declared layer order or
stay inside one layer, and the module graph must have no cycle. A module of more than
:data:`MAX_MODULE_LINES` lines fails too.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "src" / "pkmstiff"

#: the layers, lowest first: a module may import its own layer's modules and those of the layers
#: before it (names are module paths below ``pkmstiff``; a package name covers its modules)
LAYERS = (
    ("errors",),
    ("_util",),
    ("_numerics",),
    ("transforms",),
    ("robotpack",),  # the robot-level kernels' arguments, built by model.RobotModel.kernel_pack
    ("model",),
    ("kinematics", "gravity"),  # gravity: the dead loads' generalized forces, beside kinematics
    ("_backends",),
    ("posture", "direct", "preload"),  # direct: postures from joint values; preload: the
                                       # assembled equilibrium of preloaded springs
    ("stiffness",),
    ("loaded",),
    ("compensation",),
    ("robot",),
    ("links",),
    ("robotfile",),
    ("robotdict",),
    ("",),  # the package root, pkmstiff/__init__.py: the public names
    ("maps",),
    ("plots",),
    ("identify",),
    ("sweep",),
    ("report",),
    ("paper",),
    ("cli",),
)
MAX_MODULE_LINES = 900


def _modules() -> dict:
    """module name (dotted, below pkmstiff; "" for the root) -> path."""
    found = {}
    for path in PACKAGE.rglob("*.py"):
        parts = list(path.relative_to(PACKAGE).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        found[".".join(parts)] = path
    return found


MODULES = _modules()


def _type_checking_nodes(tree) -> set:
    skip = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            skip.update(id(n) for n in ast.walk(node))
    return skip


def _absolute(module: str, is_package: bool, node: ast.ImportFrom) -> str | None:
    """The pkmstiff-relative name an ImportFrom refers to, or None outside pkmstiff."""
    if node.level == 0:
        name = node.module or ""
        if name != "pkmstiff" and not name.startswith("pkmstiff."):
            return None
        return name[len("pkmstiff."):] if "." in name else ""
    base = module.split(".") if module else []
    if not is_package:
        base = base[:-1]
    base = base[:len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def imports_of(module: str) -> set:
    """The pkmstiff modules that ``module`` imports (top-level and in functions)."""
    path = MODULES[module]
    tree = ast.parse(path.read_text(encoding="utf-8"))
    skip = _type_checking_nodes(tree)
    out = set()
    for node in ast.walk(tree):
        if id(node) in skip:
            continue
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name == "pkmstiff" or alias.name.startswith("pkmstiff."):
                    out.add(alias.name[len("pkmstiff."):] if "." in alias.name else "")
        elif isinstance(node, ast.ImportFrom):
            target = _absolute(module, path.name == "__init__.py", node)
            if target is None:
                continue
            for alias in node.names:
                sub = f"{target}.{alias.name}" if target else alias.name
                out.add(sub if sub in MODULES else target)
    out.discard(module)
    return out


GRAPH = {m: imports_of(m) for m in MODULES}


def layer_of(module: str) -> int:
    best, index = -1, None
    for i, names in enumerate(LAYERS):
        for name in names:
            if name == "" and module == "":
                return i
            if name and (module == name or module.startswith(name + ".")) and len(name) > best:
                best, index = len(name), i
    if index is None:
        raise AssertionError(f"module pkmstiff.{module} is in no layer of LAYERS: add it "
                             "(and to docs/architecture.md)")
    return index


def _show(module: str) -> str:
    return f"pkmstiff.{module}" if module else "pkmstiff"


def test_every_module_is_in_a_layer():
    for module in MODULES:
        layer_of(module)


def test_no_import_goes_up_the_layers():
    upward = [f"{_show(m)} (layer {LAYERS[layer_of(m)][0] or 'root'}) imports {_show(t)} "
              f"(layer {LAYERS[layer_of(t)][0] or 'root'})"
              for m, targets in GRAPH.items() for t in sorted(targets)
              if t in MODULES and layer_of(t) > layer_of(m)]
    assert not upward, "imports up the layer order:\n" + "\n".join(upward)


def find_cycle(graph: dict):
    """One cycle of ``graph`` (a list of nodes, first == last), or None."""
    colour, stack = {}, []

    def visit(node):
        colour[node] = 1
        stack.append(node)
        for nxt in sorted(graph.get(node, ())):
            if colour.get(nxt) == 1:
                return stack[stack.index(nxt):] + [nxt]
            if nxt not in colour:
                found = visit(nxt)
                if found:
                    return found
        stack.pop()
        colour[node] = 2
        return None

    for node in sorted(graph):
        if node not in colour:
            found = visit(node)
            if found:
                return found
    return None


def test_no_import_cycle():
    cycle = find_cycle({m: {t for t in ts if t in MODULES} for m, ts in GRAPH.items()})
    assert cycle is None, "import cycle: " + " -> ".join(_show(m) for m in cycle)


def test_the_checks_catch_what_they_should():
    # the cycle finder and the layer lookup on known cases, so that a passing suite means something
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": set(), "c": {"a", "b"}}) is None
    assert layer_of("errors") < layer_of("_util.checks") < layer_of("model") < layer_of("cli")
    assert "errors" in GRAPH["model"]  # function-level and top-level imports are both seen
    with pytest.raises(AssertionError, match="in no layer"):
        layer_of("not_a_layer")


def test_nothing_imports_the_cli():
    users = [_show(m) for m, ts in GRAPH.items() if not (m == "cli" or m.startswith("cli."))
             and any(t == "cli" or t.startswith("cli.") for t in ts)]
    assert not users, f"the CLI is the top: {', '.join(users)} import it"


@pytest.mark.parametrize("module", sorted(MODULES), ids=_show)
def test_module_size(module):
    n = len(MODULES[module].read_text(encoding="utf-8").splitlines())
    assert n <= MAX_MODULE_LINES, f"{_show(module)} has {n} lines (more than {MAX_MODULE_LINES})"


def test_architecture_document_lists_the_layers_in_order():
    text = (ROOT / "docs" / "architecture.md").read_text(encoding="utf-8")
    block = re.search(r"```text\n(.*?)```", text, re.S).group(1)
    named = [line.split()[0].rstrip("/") for line in block.splitlines() if line.strip()]
    expected = [names[0] or "__init__.py" for names in LAYERS]
    order = [n.removesuffix(".py") for n in named]
    assert [e.removesuffix(".py") for e in expected] == [o for o in order
                                                         if o in {x.removesuffix(".py")
                                                                  for x in expected}]
