"""A tool's ``--help``, written from its own config: the header comment (usage first), the config groups
its defaults list composes, and every option with its default and comment.

Hydra fills ``hydra.help.template: ${forcevision.help:<tool>}`` through the resolver registered here.
"""

from __future__ import annotations

import re

from omegaconf import OmegaConf

from forcevision.utils.paths import config_dir

__all__ = [
    "HELP_RESOLVER",
    "group_options",
    "groups_text",
    "header",
    "help_text",
    "options_text",
    "register_help_resolver",
    "usage",
]

#: the resolver a tool's ``hydra.help.template`` names: ``${forcevision.help:<tool>}``
HELP_RESOLVER = "forcevision.help"
#: top-level keys of a tool's config that are Hydra's, not the tool's options
_HYDRA_KEYS = ("defaults", "hydra")
_TOP_KEY = re.compile(r"^([A-Za-z_][\w-]*)\s*:")
_FOOTER = (
    "Override any option with key=value (nested keys as a.b=value; ??? marks a required one).\n"
    "hydra.run.dir=DIR and other hydra.* keys are accepted; --cfg job prints the composed options;\n"
    "--hydra-help lists Hydra's own flags. Powered by Hydra (https://hydra.cc)."
)


def _config_text(name: str) -> str:
    """The text of ``conf/<name>.yaml`` (comments included); a clear error when it is missing."""
    path = config_dir() / f"{name}.yaml"
    if not path.is_file():
        raise FileNotFoundError(
            f"{path}: the config of 'forcevision {name}' is missing; reinstall the package"
        )
    return path.read_text()


def header(name: str) -> str:
    """The leading comment block of the tool's config (its usage line first), without the ``#``."""
    lines = []
    for line in _config_text(name).splitlines():
        if not line.startswith("#"):
            break
        lines.append(line[1:].removeprefix(" "))
    return "\n".join(lines)


def usage(name: str) -> str:
    """The usage lines at the top of the tool's header."""
    lines = header(name).splitlines()
    keep = [line for line in lines if line.lstrip().startswith(("usage:", "or:"))]
    return "\n".join(keep) + f"\n(python -m forcevision {name} --help lists every option)"


#: a defaults-list entry that merges a group option into the tool's top level, e.g. ``synthetic@_here_: x``
_HERE_ENTRY = re.compile(r"^\s*-\s*([\w/]+)@_here_\s*:\s*([\w-]+)")


def options_text(name: str) -> str:
    """The tool's options as written in its config: every key, default and comment, no Hydra sections;
    options merged from a config group (``- group@_here_: option`` in its defaults) come first."""
    body = _config_text(name).splitlines()
    merged = [m for m in (_HERE_ENTRY.match(line) for line in body) if m]
    included = [options_text(f"{m.group(1)}/{m.group(2)}") for m in merged]
    while body and body[0].startswith("#"):
        body.pop(0)  # the header
    kept, skipping = [*included], False
    for line in body:
        at_top = bool(line) and not line[0].isspace()
        if at_top:
            match = _TOP_KEY.match(line)
            skipping = bool(match) and match.group(1) in _HYDRA_KEYS
        if not skipping:
            kept.append(line)
    return "\n".join(kept).strip("\n")


#: a defaults-list entry that picks a group's option, e.g. ``- data: synthetic_liver``
_GROUP_ENTRY = re.compile(r"^\s*-\s*(?:override\s+/)?([\w/]+)\s*:\s*([\w/.-]+|null)\s*(?:#.*)?$")


def group_options(group: str) -> list[str]:
    """The options of a config group: the YAML files under ``conf/<group>/`` (sub-folders as ``a/b``)."""
    folder = config_dir() / group
    return sorted(str(p.relative_to(folder).with_suffix("")) for p in folder.rglob("*.yaml"))


def groups_text(name: str) -> str:
    """The config groups the tool's defaults list composes, each with its default and its options."""
    lines = []
    for line in _config_text(name).splitlines():
        match = _GROUP_ENTRY.match(line)
        if not match or match.group(1) in ("hydra", "_self_") or "@" in line:
            continue
        group, default = match.groups()
        options = group_options(group)
        top = [o for o in options if "/" not in o]
        nested = sorted({o.partition("/")[0] for o in options if "/" in o})
        more = "".join(f"|{sub}/…" for sub in nested)  # sub-groups (model/encoder) or folders (explore/)
        if options:
            lines.append(f"{group}={'|'.join(top)}{more}  (default: {default})")
    return "\n".join(lines)


def help_text(name: str) -> str:
    """``--help`` of a tool: its header, the groups it composes, its options (with comments) and how
    overrides work."""
    groups = groups_text(name)
    groups = f"\n\n== Config groups (group=option) ==\n{groups}" if groups else ""
    return (
        f"{header(name)}{groups}\n\n== Options (key: default  # meaning) ==\n{options_text(name)}"
        f"\n\n{_FOOTER}\n"
    )


def _help_template(name: str) -> str:
    """The help as a ``string.Template`` (what Hydra fills in): ``$`` escaped."""
    return help_text(name).replace("$", "$$")


def register_help_resolver() -> None:
    """Make ``${forcevision.help:<tool>}`` available before Hydra composes a tool's config."""
    if not OmegaConf.has_resolver(HELP_RESOLVER):
        OmegaConf.register_new_resolver(HELP_RESOLVER, _help_template)
