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


def _header_line(path: Path) -> str:
    """The first comment line of a config file that is not Hydra's package directive."""
    for line in path.read_text().splitlines():
        text = line.strip()
        if not text.startswith("#"):
            break
        text = text.lstrip("#").strip()
        if text and not text.startswith("@package"):
            return text if len(text) <= HEADER_WIDTH else text[: HEADER_WIDTH - 3].rsplit(" ", 1)[0] + " ..."
    return ""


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
    out += ["", "keys (key=value; conf/train.yaml):", *_keys(train_yaml), "", "examples:"]
    out += [f"  {line}" for line in EXAMPLES]
    out += [
        "",
        "more: --hydra-help (Hydra's page), --cfg job (the composed config), docs/configuration.md;",
        'tab completion: eval "$(dqnrepro-train -sc install=bash)"',
    ]
    return "\n".join(out)
