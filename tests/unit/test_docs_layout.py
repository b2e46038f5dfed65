"""The docs keep their shape: docs/architecture.md names only modules that exist, the README fits one screen
with its two tables, docs/results.md holds the current results only (the dated record is in docs/notes/), and
config comments say what an option does, not when or in which issue it changed. Each check has a case that
shows it catches a violation."""

from __future__ import annotations

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
README_MAX_LINES = 100
RESULTS_MAX_LINES = 250
#: dotted names in the docs that are not modules (the entry-point group plugins register under)
NOT_MODULES = {"forcevision.plugins"}

_FENCE = re.compile(r"^(```|~~~).*?^\1", re.S | re.M)
_CODE = re.compile(r"`([^`\n]+)`")
_PATH = re.compile(r"forcevision/(?:[A-Za-z_]\w*/)*[A-Za-z_]\w*\.py|forcevision/(?:[A-Za-z_]\w*/)+")
_DOTTED = re.compile(r"(?<![\w/.])forcevision(?:\.[A-Za-z_]\w*)+")


# -- (a) module names in docs/architecture.md --------------------------------------------------------------
def named_modules(markdown: str) -> tuple[set[str], set[str]]:
    """(paths, dotted names) of forcevision in the text's inline code spans (fenced blocks are skipped)."""
    paths: set[str] = set()
    dotted: set[str] = set()
    for span in _CODE.findall(_FENCE.sub("", markdown)):
        paths.update(_PATH.findall(span))
        dotted.update(name for name in _DOTTED.findall(_PATH.sub("", span)) if name not in NOT_MODULES)
    return paths, dotted


def _module_file(parts: list[str], root: Path) -> Path | None:
    base = root.joinpath(*parts)
    for candidate in (base.with_suffix(".py"), base / "__init__.py"):
        if candidate.is_file():
            return candidate
    return None


def _defines(body: list[ast.stmt], name: str) -> ast.AST | None:
    """The statement of ``body`` that binds ``name`` (a def, class, assignment or import), else None."""
    for node in body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)) and node.name == name:
            return node
        if isinstance(node, (ast.Assign, ast.AnnAssign)):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            if any(isinstance(t, ast.Name) and t.id == name for t in targets):
                return node
        if isinstance(node, (ast.Import, ast.ImportFrom)) and any(
            (a.asname or a.name.split(".")[0]) == name for a in node.names
        ):
            return node
        if isinstance(node, (ast.If, ast.Try)):  # guarded definitions (TYPE_CHECKING, optional imports)
            inner = [*node.body, *getattr(node, "orelse", []), *getattr(node, "finalbody", [])]
            for handler in getattr(node, "handlers", []):
                inner += handler.body
            if (found := _defines(inner, name)) is not None:
                return found
    return None


def missing_modules(paths: set[str], dotted: set[str], root: Path = ROOT) -> list[str]:
    """The names that do not resolve in the tree under ``root``.

    A path must be a file (``….py``) or a folder (``…/``). A dotted name is a module or package, or its longest
    module prefix defines the next part (a function, class, constant or import), and a part after a class must
    be defined in that class's body; parts after anything else are not followed.
    """
    missing = []
    for path in sorted(paths):
        target = root / path
        if not (target.is_dir() if path.endswith("/") else target.is_file()):
            missing.append(path)
    for name in sorted(dotted):
        parts = name.split(".")
        cut = max((i for i in range(1, len(parts) + 1) if _module_file(parts[:i], root)), default=0)
        if cut == 0:
            missing.append(name)
            continue
        if cut == len(parts):
            continue
        module = _module_file(parts[:cut], root)
        assert module is not None
        body: list[ast.stmt] | None = ast.parse(module.read_text()).body
        for part in parts[cut:]:
            if body is None:
                break
            node = _defines(body, part)
            if node is None:
                missing.append(name)
                break
            body = node.body if isinstance(node, ast.ClassDef) else None
    return missing


def test_architecture_names_only_modules_that_exist():
    paths, dotted = named_modules((ROOT / "docs" / "architecture.md").read_text())
    assert paths and dotted, "docs/architecture.md names no module"
    missing = missing_modules(paths, dotted)
    assert not missing, "docs/architecture.md names what the tree lacks:\n" + "\n".join(missing)


def test_a_missing_module_is_reported(tmp_path):
    package = tmp_path / "forcevision"
    (package / "runner").mkdir(parents=True)
    (package / "__init__.py").write_text("")
    (package / "runner" / "__init__.py").write_text("")
    (package / "runner" / "pipeline.py").write_text(
        "def run():\n    pass\n\nclass RunParts:\n    def part(self):\n        pass\n"
    )
    text = (
        "Runs are `forcevision/runner/pipeline.py` (`forcevision.runner.pipeline.run`,\n"
        "`forcevision.runner.pipeline.RunParts.part`) in `forcevision/runner/`; the group `forcevision.plugins`.\n"
        "Gone: `forcevision/reporting.py`, `forcevision/inference/`, `forcevision.metrics`,\n"
        "`forcevision.runner.report.write`, `forcevision.runner.pipeline.assemble`, `forcevision.runner.pipeline.RunParts.x`.\n"
        "```\nforcevision/in_a_fence.py\n```\n"
    )
    paths, dotted = named_modules(text)
    assert "forcevision/runner/pipeline.py" in paths and "forcevision.plugins" not in dotted
    assert "forcevision/in_a_fence.py" not in paths
    assert missing_modules(paths, dotted, tmp_path) == [
        "forcevision/inference/",
        "forcevision/reporting.py",
        "forcevision.metrics",
        "forcevision.runner.pipeline.RunParts.x",
        "forcevision.runner.pipeline.assemble",
        "forcevision.runner.report.write",
    ]


# -- (b) the README fits one screen, with its two tables --------------------------------------------------
def table_headers(markdown: str) -> list[list[str]]:
    """The header cells of every markdown table (a ``|`` row followed by a ``| --- |`` row)."""
    lines = markdown.splitlines()
    headers = []
    for row, rule in zip(lines, lines[1:], strict=False):
        if row.lstrip().startswith("|") and re.fullmatch(r"\s*\|(\s*:?-{3,}:?\s*\|)+\s*", rule):
            headers.append([c.strip().lower() for c in row.strip().strip("|").split("|")])
    return headers


def _has(cells: list[str], *words: str) -> bool:
    return all(any(word in cell for cell in cells) for word in words)


def readme_problems(text: str) -> list[str]:
    problems = []
    if (n := len(text.splitlines())) > README_MAX_LINES:
        problems.append(f"README.md has {n} lines, more than {README_MAX_LINES}")
    headers = table_headers(text)
    results = [h for h in headers if _has(h, "mae", "median", "seeds", "command") and "r" in h]
    if not results:
        problems.append("no results table (header with MAE, × median, r, seeds, command)")
    if not [h for h in headers if _has(h, "recording holds", "synthetic", "real sample", "command")]:
        problems.append(
            "no table 'what the recording holds → the composition to run' (header with 'recording holds', "
            "× median on synthetic and on the real sample, command)"
        )
    if "experiment=rpctcn_liver" not in text:
        problems.append("the paper's composition, experiment=rpctcn_liver, is not named")
    return problems


def test_readme_fits_one_screen_with_its_two_tables():
    problems = readme_problems((ROOT / "README.md").read_text())
    assert not problems, "\n".join(problems)


def test_the_readme_check_catches_a_long_readme_and_a_missing_table():
    good = (ROOT / "README.md").read_text()
    assert readme_problems(good) == []
    assert any("lines" in p for p in readme_problems(good + "\n" * README_MAX_LINES))
    no_tables = "\n".join(line for line in good.splitlines() if not line.startswith("|"))
    assert len(readme_problems(no_tables)) == 2


# -- (c) results.md holds the current results only -----------------------------------------------------------
def test_results_holds_the_current_results_only():
    lines = len((ROOT / "docs" / "results.md").read_text().splitlines())
    assert lines <= RESULTS_MAX_LINES, (
        f"docs/results.md has {lines} lines; move the dated record to docs/notes/"
    )
    notes = ROOT / "docs" / "notes"
    assert (notes / "index.md").is_file()
    index = (notes / "index.md").read_text()
    unlisted = [p.name for p in notes.glob("*.md") if p.name != "index.md" and f"]({p.name})" not in index]
    assert not unlisted, f"docs/notes/index.md does not list {unlisted}"


# -- (d) config comments carry no dates or issue numbers ------------------------------------------------------
_DATED = re.compile(r"\b(?:19|20)\d\d-\d\d-\d\d\b|\bissues?\s*#?\d+", re.I)


def dated_comments(text: str) -> list[tuple[int, str]]:
    """(line, comment) for comments with a date (2026-12-24) or an issue number: a line whose stripped text
    starts with ``#``, or the part of a line after `` #``."""
    found = []
    for number, line in enumerate(text.splitlines(), 1):
        stripped = line.strip()
        comment = stripped if stripped.startswith("#") else line.partition(" #")[2] if " #" in line else ""
        if comment and _DATED.search(comment):
            found.append((number, comment.strip()))
    return found


def test_config_comments_carry_no_dates_or_issue_numbers():
    offences = [
        f"{path.relative_to(ROOT)}:{number}: {comment}"
        for path in sorted((ROOT / "conf").rglob("*"))
        if path.is_file()
        for number, comment in dated_comments(path.read_text())
    ]
    assert not offences, "say what an option does; its history belongs in docs/notes/:\n" + "\n".join(
        offences
    )


def test_the_comment_check_reads_comments_only():
    text = (
        "# the default since 2026-12-24\n"
        "scale: mondrian   # chosen in issue 14\n"
        "tag: run-2026-12-24\n"
        "  # Issue #9: a press\n"
        "coverage: 0.9     # nominal share of frames inside\n"
    )
    assert [n for n, _ in dated_comments(text)] == [1, 2, 4]


def test_the_data_to_experiment_table_is_on_the_experiments_page_and_names_each_refusal_suggestion():
    """The README's "which experiment fits your data" table is repeated on the site's experiments page, and
    every composition a refusal suggests (BEST_FOR_DATA) is a row of it, so the two never disagree."""
    from forcevision.docsite.reference import experiments_reference, fits_your_data
    from forcevision.runner.composition import BEST_FOR_DATA

    table = "\n".join(fits_your_data(ROOT / "README.md"))
    assert (
        "| the recording holds | composition | × median, synthetic liver | × median, real sample |" in table
    )
    assert table in experiments_reference()
    for _, _, overrides in BEST_FOR_DATA:
        assert f"`python -m forcevision {overrides} data.root=<stores>`" in table, overrides
    assert fits_your_data(ROOT / "missing.md") == []
