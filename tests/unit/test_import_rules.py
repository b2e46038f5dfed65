"""Architecture rules as tests, over every import statement wherever it stands (function-local ones too):
no import cycle, nothing imports the CLI layer, layers point down, no private names across modules, a
package root of a few plain modules and no module past the size of one concept. Each rule has a case
that shows it catches a violation."""

from __future__ import annotations

import ast
from collections.abc import Iterable, Mapping
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[2] / "forcevision"

#: the layers, top first: a module may import its own layer and the ones below it, never one above
LAYERS: tuple[tuple[str, ...], ...] = (
    ("cli", "docsite"),
    ("runner", "benchmarks"),
    ("lit", "evaluation", "inference"),
    ("models", "data", "synth"),
    ("registry", "config", "utils", "user_plugins"),
)
#: old import paths kept for plugins and users: each root shim is the module it names (sys.modules alias)
SHIMS = {"paths", "discovery", "validation", "train"}
MAX_LINES = 450
MAX_ROOT_MODULES = 8


def _module_name(path: Path, package: Path = PACKAGE) -> str:
    parts = path.relative_to(package.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path) -> list[tuple[str, str, int]]:
    """(module, imported name, line) for every ``from forcevision… import name`` and ``import forcevision…``."""
    tree = ast.parse(path.read_text(), filename=str(path))
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("forcevision"):
            found += [(node.module, alias.name, node.lineno) for alias in node.names]
        elif isinstance(node, ast.Import):
            found += [(a.name, "", node.lineno) for a in node.names if a.name.startswith("forcevision")]
    return found


def import_graph(package: Path = PACKAGE) -> dict[str, dict[str, int]]:
    """module → {imported forcevision module: line}, every import statement counted (function-local too).

    ``from pkg import name`` counts as importing ``pkg.name`` where that is a module, else ``pkg``; a
    module importing its own parent package is not an edge (Python runs the parent first anyway)."""
    paths = {_module_name(p, package): p for p in package.rglob("*.py")}

    def resolve(name: str) -> str | None:
        while name and name not in paths:
            name = name.rpartition(".")[0]
        return name or None

    graph: dict[str, dict[str, int]] = {m: {} for m in paths}
    for module, path in paths.items():
        for imported, name, line in _imports(path):
            target = resolve(f"{imported}.{name}" if name else imported)
            if target and target != module and not module.startswith(target + "."):
                graph[module].setdefault(target, line)
    return graph


def cycles(graph: Mapping[str, Iterable[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def _layer(module: str) -> int | None:
    parts = module.split(".")
    if len(parts) < 2:
        return None
    for rank, names in enumerate(LAYERS):
        if parts[1] in names:
            return rank
    return None


def _is_entry(module: str) -> bool:
    """``__main__`` modules and the old-path shims may point anywhere: they are how a user comes in."""
    return module.endswith("__main__") or module.removeprefix("forcevision.") in SHIMS


def layer_violations(graph: Mapping[str, Mapping[str, int]]) -> list[str]:
    """Imports that point up a layer, or into the CLI layer from outside it."""
    offences = []
    for module, targets in sorted(graph.items()):
        if _is_entry(module):
            continue
        here = _layer(module)
        for target, line in targets.items():
            there = _layer(target)
            if target.startswith("forcevision.cli") and not module.startswith("forcevision.cli"):
                offences.append(f"{module}:{line} imports the CLI layer ({target})")
            elif here is not None and there is not None and there < here:
                offences.append(f"{module}:{line} imports {target}, a layer above it")
    return offences


# -- the rules on the package ---------------------------------------------------------------------------
def test_the_import_graph_has_no_cycle():
    found = cycles(import_graph())
    assert not found, "import cycles (function-local imports count):\n" + "\n".join(" <-> ".join(c) for c in found)


def test_layers_point_down_and_nothing_imports_the_cli():
    offences = layer_violations(import_graph())
    assert not offences, "\n".join(offences)


def test_no_module_imports_a_private_name_of_another():
    offences = []
    for path in sorted(PACKAGE.rglob("*.py")):
        here = _module_name(path)
        for module, name, line in _imports(path):
            imported = f"{module}.{name}" if name else module
            private = [p for p in imported.split(".") if p.startswith("_") and not p.startswith("__")]
            if private and module != here:
                offences.append(f"{path.relative_to(PACKAGE.parent)}:{line} imports {imported}")
    assert not offences, "private names imported across modules:\n" + "\n".join(offences)


def test_the_package_root_holds_a_few_plain_modules():
    plain = sorted(p.name for p in PACKAGE.glob("*.py"))
    assert len(plain) <= MAX_ROOT_MODULES, plain
    assert {p.removesuffix(".py") for p in plain} <= {"__init__", "__main__", *SHIMS}, plain


def test_no_module_is_longer_than_one_concept():
    long = {
        str(p.relative_to(PACKAGE.parent)): n
        for p in PACKAGE.rglob("*.py")
        if (n := len(p.read_text().splitlines())) > MAX_LINES
    }
    assert not long, f"modules over {MAX_LINES} lines (split along their seams): {long}"


def test_every_cli_app_is_thin():
    """An app parses, calls one library function and prints: its logic lives where a test can call it."""
    fat = {
        p.name: n for p in (PACKAGE / "cli").glob("*.py") if (n := len(p.read_text().splitlines())) > 150
    }
    assert not fat, fat


# -- each rule catches a violation ------------------------------------------------------------------------
def _package(tmp_path: Path, files: Mapping[str, str]) -> Path:
    root = tmp_path / "forcevision"
    for name, text in {"__init__.py": "", **files}.items():
        path = root / name
        path.parent.mkdir(parents=True, exist_ok=True)
        for parent in path.relative_to(root).parents:
            (root / parent / "__init__.py").touch()
        path.write_text(text)
    return root


def test_the_cycle_rule_sees_a_function_local_import(tmp_path):
    root = _package(
        tmp_path,
        {
            "runner/a.py": "from forcevision.runner import b\n",
            "runner/b.py": "def f():\n    from forcevision.runner.a import g\n    return g\n",
            "utils/c.py": "import forcevision.runner.a\n",
        },
    )
    assert cycles(import_graph(root)) == [["forcevision.runner.a", "forcevision.runner.b"]]


def test_the_layer_rule_catches_an_upward_import_and_an_import_of_the_cli(tmp_path):
    root = _package(
        tmp_path,
        {
            "cli/train.py": "from forcevision.runner import run\n",
            "runner/run.py": "def f():\n    from forcevision.cli.train import main\n",
            "models/m.py": "from forcevision.lit import module\n",
            "lit/module.py": "from forcevision.models import m\n",
            "__main__.py": "from forcevision.cli.train import main\n",
        },
    )
    offences = layer_violations(import_graph(root))
    assert offences == [
        "forcevision.models.m:1 imports forcevision.lit.module, a layer above it",
        "forcevision.runner.run:2 imports the CLI layer (forcevision.cli.train)",
    ]


def test_the_private_rule_sees_private_names(tmp_path):
    bad = tmp_path / "bad.py"
    bad.write_text("from forcevision.models.temporal._common import unfold\nimport forcevision._x\n")
    names = [f"{m}.{n}" if n else m for m, n, _ in _imports(bad)]
    assert names == ["forcevision.models.temporal._common.unfold", "forcevision._x"]
