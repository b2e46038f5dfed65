"""Property-based fuzzing of the config loader: command-line overrides and experiment YAML (issue 12, scope 7).

The path is the command line's: ``config.prepare_composition`` (discovery and the strict check of the
command-line keys), Hydra's compose of ``conf/train.yaml``, resolution of the interpolations, and the
strict key check of ``forcevision.config.keys``. The property: a generated override list or YAML file
composes, or fails with a documented error (Hydra's, OmegaConf's, a YAML parse error, or forcevision's
ConfigKeyError / CompositionError) whose message names the key at fault (or the YAML file). Examples are
derandomized and bounded (the first composition imports and discovers everything, about 10 s).
"""

from __future__ import annotations

import string
import tempfile
from pathlib import Path

import pytest
import yaml
from hydra.errors import HydraException, OverrideParseException
from hypothesis import assume, event, given
from hypothesis import strategies as st
from omegaconf import OmegaConf
from omegaconf.errors import OmegaConfBaseException

from tests.conftest import compose_train, fuzz


def documented() -> tuple[type[BaseException], ...]:
    """The errors the config path documents: Hydra's, OmegaConf's, PyYAML's and the ValueErrors that the
    entry points report (``hydra_app.REPORTED_ERRORS``; forcevision's ConfigKeyError and CompositionError
    are ValueErrors). Every one must name the key or file at fault, which the tests check."""
    errors: list[type[BaseException]] = [HydraException, OmegaConfBaseException, yaml.YAMLError, ValueError]
    try:
        from forcevision.config.components import keys as validation
    except ImportError:  # pragma: no cover - before strict configs
        return tuple(errors)
    errors += [
        getattr(validation, n) for n in ("ConfigKeyError", "CompositionError") if hasattr(validation, n)
    ]
    return tuple(errors)


def known_gap(exc: BaseException) -> bool:
    """A bare ValueError raised inside Hydra itself, which names neither the override nor the file.

    Found by this fuzzing: ``model=0`` ("Config group override must be a string or a list. Got int"), a
    defaults entry ``- 1`` ("Unsupported type in defaults : int"), a YAML starting ``# @`` ("Expected header
    format: KEY VALUE"). A fix belongs in the strict command-line check (forcevision.config.keys); until
    then they are accepted here, so the property stays strict for everything else, and the xfail tests at
    the end of this file pin them.
    """
    if type(exc) is not ValueError or exc.__traceback__ is None:
        return False
    tb = exc.__traceback__
    while tb.tb_next is not None:
        tb = tb.tb_next
    return "/hydra/" in tb.tb_frame.f_code.co_filename.replace("\\", "/")


def load(overrides: list[str], run: Path):
    """The command line's path: prepare (discover, check keys), compose, resolve, check keys strictly."""
    from forcevision.config.components import prepare_composition

    try:
        prepare_composition(overrides, "train")
    except TypeError:  # pragma: no cover - a prepare_composition without the key check
        prepare_composition(overrides)
    cfg = compose_train(overrides, run)
    plain = OmegaConf.to_container(cfg, resolve=False)
    plain.pop("hydra", None)
    OmegaConf.to_container(OmegaConf.create(plain), resolve=True)  # every interpolation resolves
    try:
        from forcevision.config.keys import check_keys
    except ImportError:  # pragma: no cover
        return cfg
    check_keys(cfg)
    return cfg


def key_of(override: str) -> str:
    return override.split("=", 1)[0].lstrip("+~").split("@", 1)[0]


REAL_KEYS = [
    "seed",
    "loss",
    "train_mode",
    "on_nan",
    "normalise_target",
    "extract.batch_size",
    "extract.precision",
    "finetune.epochs",
    "metrics.bin_width",
    "trainer.max_epochs",
    "callbacks.early_stopping.patience",
    "model.temporal.name",
    "optim.lr",
    "data.batch_size",
    "paths.output_dir",
]  # not plugins.dirs: discovery would import code from whatever folder a value names
GROUPS = ["model", "data", "trainer", "logger", "callbacks", "experiment", "debug", "protocol", "optim"]


@st.composite
def a_key(draw) -> str:
    kind = draw(st.sampled_from(["real", "real", "typo", "group", "random"]))
    if kind == "real":
        return draw(st.sampled_from(REAL_KEYS))
    if kind == "group":
        return draw(st.sampled_from(GROUPS))
    if kind == "typo":
        key = list(draw(st.sampled_from(REAL_KEYS)))
        i = draw(st.integers(0, len(key) - 1))
        key[i] = draw(st.sampled_from(string.ascii_lowercase + "._"))
        return "".join(key)
    parts = draw(
        st.lists(st.from_regex(r"[A-Za-z_][A-Za-z0-9_]{0,6}", fullmatch=True), min_size=1, max_size=3)
    )
    return ".".join(parts)


VALUE = st.one_of(
    st.integers(-(2**40), 2**40).map(str),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.sampled_from(
        [
            "null",
            "true",
            "false",
            "[]",
            "[1,2]",
            "{a: 1}",
            "'quoted'",
            "${seed}",
            "${nope}",
            "${seed",
            "a,b",
            "rpctcn",
            "liver",
            "nope",
            "",
            "=",
            "'",
            "\\",
            "${oc.env:FORCEVISION_FUZZ_UNSET}",
            "[",
            "{",
            "1e3",
        ]
    ),
    st.text(alphabet=string.ascii_letters + string.digits + " ,.:=[]{}()'\"$\\*@/-_", max_size=8),
)


@st.composite
def override(draw) -> str:
    prefix = draw(st.sampled_from(["", "", "", "+", "++", "~"]))
    key = draw(a_key())
    if prefix == "~" and draw(st.booleans()):
        return f"~{key}"
    return f"{prefix}{key}={draw(VALUE)}"


def names_the_culprit(msg: str, overrides: list[str]) -> bool:
    """The message names an override's key (or its first part), or quotes its value (say, the failed
    interpolation of ``model=${oc.env:X}``)."""
    keys = [key_of(o) for o in overrides]
    values = [o.split("=", 1)[1] for o in overrides if "=" in o]
    return any(k and (k in msg or k.split(".")[0] in msg) for k in keys) or any(
        len(v) >= 3 and v in msg for v in values
    )


@fuzz(30)
@given(overrides=st.lists(override(), min_size=1, max_size=3))
def test_overrides(tmp_path: Path, overrides: list[str]) -> None:
    # Hydra itself fails on an empty key ("=3") with a bare ValueError that names nothing (reported)
    assume(all(key_of(o) for o in overrides))
    try:
        load(overrides, tmp_path / "run")
    except Exception as exc:  # noqa: BLE001 - the property is about which exceptions come out
        event(f"{type(exc).__name__}")
        if known_gap(exc):
            return
        assert isinstance(exc, documented()), f"undocumented {type(exc).__name__} for {overrides}: {exc}"
        if not isinstance(exc, OverrideParseException):  # a grammar error quotes the text it stopped at
            assert names_the_culprit(str(exc), overrides), f"{overrides}: the error names no key: {exc}"
        return
    event("composed")


YAML_KEYS = [
    ["trainer", "max_epochs"],
    ["seed"],
    ["extract", "batch_size"],
    ["model", "temporal", "name"],
    ["trainer", "max_epohcs"],
    ["nope"],
    ["data", "batch_size"],
    ["loss"],
    ["callbacks", "nope", "x"],
]
YAML_VALUE = st.one_of(
    st.integers(-1000, 1000),
    st.floats(allow_nan=False),
    st.booleans(),
    st.none(),
    st.text(max_size=6),
    st.lists(st.integers(0, 9), max_size=3),
)


@st.composite
def experiment_yaml(draw) -> str:
    doc: dict = {}
    for path in draw(st.lists(st.sampled_from(YAML_KEYS), min_size=1, max_size=3)):
        node = doc
        for key in path[:-1]:
            node = node.setdefault(key, {}) if isinstance(node.get(key, {}), dict) else {}
        node[path[-1]] = draw(YAML_VALUE)
    if draw(st.integers(0, 3)) == 0:
        doc["defaults"] = draw(
            st.sampled_from([["_self_"], [{"override /model": "nope"}], "x", [1], [{"a": "b"}]])
        )
    text = "# @package _global_\n" + yaml.safe_dump(doc, sort_keys=False)
    for _ in range(draw(st.sampled_from([0, 0, 1, 2]))):  # break the YAML here and there
        at = draw(st.integers(0, len(text)))
        text = (
            text[:at]
            + draw(
                st.sampled_from(["\t", ":", " [", "{", "'", '"', "&a", "*b", "!!python/none", "- ", "\n  x"])
            )
            + text[at:]
        )
    if draw(st.integers(0, 5)) == 0:
        text = text[: draw(st.integers(0, len(text)))]
    return text


@fuzz(25)
@given(text=experiment_yaml())
def test_experiment_yaml(tmp_path: Path, text: str) -> None:
    with tempfile.TemporaryDirectory(dir=tmp_path) as tmp:
        path = Path(tmp) / "experiment" / "fuzz.yaml"
        path.parent.mkdir()
        path.write_text(text)
        overrides = ["experiment=fuzz", f"hydra.searchpath=[file://{tmp}]"]
        try:
            load(overrides, tmp_path / "run")
        except Exception as exc:  # noqa: BLE001
            event(f"{type(exc).__name__}: {str(exc)[:70]}")
            if known_gap(exc):
                return
            msg = str(exc)
            assert isinstance(exc, documented()), f"undocumented {type(exc).__name__}: {msg}\n{text}"
            if isinstance(exc, yaml.YAMLError):
                assert str(path) in msg and "line" in msg, msg
            else:
                keys = {k for p in YAML_KEYS for k in p}
                named = any(k in msg for k in keys) or "experiment/fuzz" in msg or str(path) in msg
                assert named, f"the error names neither a key nor the file: {msg}\n{text}"
            return
        event("composed")


def test_yaml_errors_name_file_and_line(tmp_path: Path) -> None:
    """A broken experiment YAML fails with its path and line (PyYAML's error, passed through by Hydra)."""
    (tmp_path / "experiment").mkdir()
    path = tmp_path / "experiment" / "fuzz.yaml"
    path.write_text("# @package _global_\ntrainer:\n  max_epochs: [1, 2\n")
    with pytest.raises(yaml.YAMLError, match=rf"{path}.*line 3"):
        load(["experiment=fuzz", f"hydra.searchpath=[file://{tmp_path}]"], tmp_path / "run")


@pytest.mark.xfail(strict=True, reason="Hydra: a bare ValueError without the override (known_gap)")
def test_group_override_with_a_number_names_the_override(tmp_path: Path) -> None:
    with pytest.raises(documented(), match="model"):
        load(["model=0"], tmp_path / "run")


@pytest.mark.xfail(strict=True, reason="Hydra: a bare ValueError without the file (known_gap)")
def test_truncated_package_header_names_the_file(tmp_path: Path) -> None:
    (tmp_path / "experiment").mkdir()
    path = tmp_path / "experiment" / "fuzz.yaml"
    path.write_text("# @")
    with pytest.raises(documented(), match="fuzz"):
        load(["experiment=fuzz", f"hydra.searchpath=[file://{tmp_path}]"], tmp_path / "run")


@pytest.mark.xfail(strict=True, reason="Hydra: a bare ValueError without the file (known_gap)")
def test_defaults_entry_of_wrong_type_names_the_file(tmp_path: Path) -> None:
    (tmp_path / "experiment").mkdir()
    (tmp_path / "experiment" / "fuzz.yaml").write_text("# @package _global_\ndefaults:\n- 1\n")
    with pytest.raises(documented(), match="fuzz"):
        load(["experiment=fuzz", f"hydra.searchpath=[file://{tmp_path}]"], tmp_path / "run")
