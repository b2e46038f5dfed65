"""Architecture rules: no module imports another's private names; eval knows nothing of train; the
training entry point stays a thin shell over the pipeline."""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[2] / "forcevision"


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


def _module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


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


def test_the_rule_catches_a_private_import(tmp_path):
    bad = tmp_path / "bad.py"
    bad.write_text("from forcevision.models.temporal._common import unfold\nimport forcevision._x\n")
    names = [f"{m}.{n}" if n else m for m, n, _ in _imports(bad)]
    assert names == ["forcevision.models.temporal._common.unfold", "forcevision._x"]


def test_eval_imports_nothing_from_train():
    for other in ("eval.py",):
        modules = {module for module, _, _ in _imports(PACKAGE / other)}
        names = {f"{m}.{n}" for m, n, _ in _imports(PACKAGE / other)}
        assert "forcevision.train" not in modules and "forcevision.train" not in names, other


def test_train_is_a_thin_entry_over_the_pipeline():
    source = (PACKAGE / "train.py").read_text()
    assert len(source.splitlines()) <= 80
    modules = {module for module, _, _ in _imports(PACKAGE / "train.py")}
    assert modules <= {"forcevision", "forcevision.config", "forcevision.paths", "forcevision.pipeline"}
