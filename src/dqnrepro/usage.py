"""The training command's ``--help``, read from the config files themselves: the presets with the first
line of their header, the component groups and their options (the default first), the public keys of
``conf/train.yaml`` with their values and comments, and examples. It imports nothing heavy (no torch,
Hydra or MLflow), so ``dqnrepro-train --help`` and ``python -m dqnrepro.train --help`` answer in well
under 2 s, and it cannot drift from the configs.
"""

from __future__ import annotations

import re
from pathlib import Path

from dqnrepro.config_files import CONF_DIR
from dqnrepro.plugins import found_conf_dirs

HELP_FLAGS = {"-h", "--help"}
HEADER_WIDTH = 80  # characters of a preset's first header line shown
EXAMPLES = (
    "dqnrepro-train +experiment=cartpole                      # the usage line's preset, until solved",
    "dqnrepro-train +experiment=rainbow_minatar smoke=true    # any preset in seconds: does it run",
    "dqnrepro-train +experiment=lunarlander plan=true num_seeds=10   # its cost first, nothing written",
    "dqnrepro-train -m +experiment=cartpole seed=0,10 num_seeds=10   # a sweep (Hydra multirun)",
    "dqnrepro-train +experiment=cartpole learner=qr optimizer=rmsprop agent.gamma=0.98",
    "dqnrepro-evaluate last --episodes 10 --video               # the newest trained job",
)


# a full stop that ends a sentence: not "et al.", "e.g.", "i.e.", "vs.", nor one inside parentheses
SENTENCE_END = re.compile(r"(?<!\bal)(?<!\be\.g)(?<!\bi\.e)(?<!\bvs)\.(?![^(]*\))(\s|$)")


def _header_line(path: Path) -> str:
    """The first sentence of a config file's header (its comment lines before the first key, Hydra's
    package directive left out), whole: cut at a word only past ``HEADER_WIDTH`` x 2 characters."""
    words: list[str] = []
    for line in path.read_text().splitlines():
        text = line.strip()
        if not text.startswith("#"):
            break
        text = text.lstrip("#").strip()
        if text.startswith("@package"):
            continue
        if not text:
            if words:
                break
            continue
        words += text.split()
        sentence = " ".join(words)
        end = SENTENCE_END.search(sentence)
        if end:
            return _cut(sentence[: end.start() + 1])
    return _cut(" ".join(words))


def _cut(text: str) -> str:
    limit = 2 * HEADER_WIDTH
    return text if len(text) <= limit else text[: limit - 4].rsplit(" ", 1)[0] + " ..."


def _defaults(train_yaml: str) -> dict[str, str]:
    """The default option of each group, from conf/train.yaml's defaults list."""
    return dict(re.findall(r"^  - (\w+): (\w+)", train_yaml, flags=re.MULTILINE))


def _keys(train_yaml: str) -> list[str]:
    """The public keys of conf/train.yaml, dotted, with their values and comments (Hydra's own section
    and the defaults list left out)."""
    lines, section = [], None
    body = train_yaml.split("\n_self_", 1)[-1] if "_self_" in train_yaml else train_yaml
    for line in body.splitlines():
        match = re.match(r"^(  )?([a-z_]+):\s*([^#]*?)\s*(#\s*(.*))?$", line)
        if not match:
            continue
        indent, key, value, _, comment = match.groups()
        if not indent:
            section = key if not value else None
            if section in ("hydra", "defaults"):
                continue
            if value:
                lines.append((key, value, comment or ""))
        elif section and section not in ("hydra", "defaults", "debug"):
            lines.append((f"{section}.{key}", value, comment or ""))
    width = max(len(f"{k}={v}") for k, v, _ in lines)
    return [f"  {f'{k}={v}':<{width}}  {c}".rstrip() for k, v, c in lines]


def _type_of(value: str) -> str:
    import yaml

    try:
        loaded = yaml.safe_load(value)
    except yaml.YAMLError:
        return "str"
    return {bool: "bool", int: "int", float: "float", type(None): "null", list: "list"}.get(
        type(loaded), "str"
    )


def option_keys(path: Path) -> list[tuple[str, str, str, str]]:
    """An option's own keys as (key, value, type, comment): its top-level scalars and lists (``_target_``
    and nested sections left out), each comment whole, its continuation lines joined."""
    keys: list[tuple[str, str, str, str]] = []
    for line in path.read_text().splitlines():
        match = re.match(r"^([a-z][a-z0-9_]*):\s*([^#]*?)\s*(?:#\s*(.*))?$", line)
        if match:
            key, value, comment = match.groups()
            if value and key not in ("defaults",):
                keys.append((key, value, _type_of(value), comment or ""))
            continue
        more = re.match(r"^\s+#\s*(.*)$", line)
        if more and keys and line.index("#") > 0 and keys[-1][3]:
            key, value, kind, comment = keys[-1]
            keys[-1] = (key, value, kind, f"{comment} {more.group(1)}")
    return keys


def _group_lines(folder: Path, options: list[str], extra: list[Path]) -> list[str]:
    """Each option of a group with its keys (``group.key=value  type  comment``)."""
    out = []
    for option in options:
        path = next(
            (
                c / folder.name / f"{option}.yaml"
                for c in (folder.parent, *extra)
                if (c / folder.name / f"{option}.yaml").is_file()
            ),
            None,
        )
        if path is None:
            continue
        out.append(f"  {folder.name}={option}: {_header_line(path)}".rstrip())
        rows = [(f"{folder.name}.{k}={v}", kind, c) for k, v, kind, c in option_keys(path)]
        width = max((len(r[0]) for r in rows), default=0)
        out += [f"    {k:<{width}}  {kind:<5}  {c}".rstrip() for k, kind, c in rows]
    return out


def help_topic(argv: list[str]) -> str | None:
    """``--help GROUP``: the word after the flag, when there is one."""
    for i, arg in enumerate(argv[:-1]):
        if arg in HELP_FLAGS and not argv[i + 1].startswith("-"):
            return argv[i + 1]
    return None


def group_help(group: str, conf: Path | None = None) -> str:
    """``dqnrepro-train --help GROUP``: every option of one group and each option's keys."""
    conf = conf or CONF_DIR
    extra = [p.path for p in found_conf_dirs()] if conf == CONF_DIR else []
    defaults = _defaults((conf / "train.yaml").read_text())
    if group not in defaults:
        groups = ", ".join(sorted(defaults))
        return f"dqnrepro-train --help {group}: not a component group (the groups: {groups})"
    options = sorted({f.stem for c in (conf, *extra) for f in (c / group).glob("*.yaml")})
    ordered = [defaults[group]] + [o for o in options if o != defaults[group]]
    head = f"{group} (default {defaults[group]}): {group}=OPTION, then {group}.KEY=VALUE for its keys"
    return "\n".join([head, *_group_lines(conf / group, ordered, extra)])


def train_help(conf: Path | None = None) -> str:
    """``dqnrepro-train --help``, from the config files as they are now (the installed plugins' conf
    folders too, found without importing plugin code)."""
    conf = conf or CONF_DIR
    extra = [p.path for p in found_conf_dirs()] if conf == CONF_DIR else []
    train_yaml = (conf / "train.yaml").read_text()
    out = [
        "dqnrepro-train: train a population of DQN agents, one MLflow run per agent (Hydra's command line)",
        "",
        "usage: dqnrepro-train +experiment=PRESET [group=option ...] [key=value ...] [-m: a sweep]",
        "",
    ]
    for group, how in (
        ("experiment", "presets (+experiment=NAME)"),
        ("ablation", "ablation variants (+ablation=NAME, with an ablation_* experiment)"),
        ("rainbow_ablation", "Rainbow ablation variants (+rainbow_ablation=NAME)"),
        ("hparams_search", "sweeps (-m ... +hparams_search=NAME)"),
    ):
        files = sorted(f for c in (conf, *extra) for f in (c / group).glob("*.yaml"))
        width = max(len(f.stem) for f in files)
        out += [f"{how}:"] + [f"  {f.stem:<{width}}  {_header_line(f)}" for f in files] + [""]
    defaults = _defaults(train_yaml)
    out.append("component groups (group=option; default first):")
    groups = [d for d in sorted(conf.iterdir()) if d.is_dir() and d.name in defaults]
    for folder in groups:
        options = sorted(f.stem for f in folder.glob("*.yaml"))
        first = defaults[folder.name]
        ordered = [first] + [o for o in options if o != first]
        plugged = sorted(f.stem for c in extra for f in (c / folder.name).glob("*.yaml"))
        shown = " | ".join(ordered) + (f"  (plugins: {' | '.join(plugged)})" if plugged else "")
        out.append(f"  {folder.name:<14} {shown}")
    out += ["", "each group's default and its keys (dqnrepro-train --help GROUP: every option's):"]
    for folder in groups:
        out += _group_lines(folder, [defaults[folder.name]], extra)
    out += ["", "keys (key=value; conf/train.yaml):", *_keys(train_yaml), "", "examples:"]
    out += [f"  {line}" for line in EXAMPLES]
    out += [
        "",
        "more: --hydra-help (Hydra's page), --cfg job (the composed config), docs/configuration.md;",
        'tab completion: eval "$(dqnrepro-train -sc install=bash)"',
    ]
    return "\n".join(out)


def help_text(argv: list[str]) -> str:
    """What ``--help`` prints: one group's page (``--help GROUP``) or the whole page."""
    topic = help_topic(argv)
    return group_help(topic) if topic else train_help()
