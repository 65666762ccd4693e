"""Hydra's composition errors, said as dqnrepro says a configuration error: what is wrong, the nearest real
names ("did you mean"), and what to do, never Hydra's advice to add a misspelt key with ``+``.

    run_main(main)   runs a Hydra main with Hydra's errors handed over (``HYDRA_FULL_ERROR``) and says a
                     composition error in one line (exit 2); any other error is left as it is
    explain(err)     the line for one of Hydra's exceptions, or None when it is not a composition error

The names offered are the real ones: a node's own keys, a group's options as Hydra found them (an
installed plugin's included).
"""

from __future__ import annotations

import difflib
import os
import re
import sys
from collections.abc import Callable, Iterable
from typing import Any

HELP = "dqnrepro-train --help lists the presets, groups and keys"


def did_you_mean(name: str, choices: Iterable[str], prefix: str = "") -> str:
    """`` (did you mean a or b?)`` with the nearest of ``choices``, or "" when none is near."""
    close = difflib.get_close_matches(name, list(choices), n=3, cutoff=0.6)
    return f" (did you mean {' or '.join(prefix + c for c in close)}?)" if close else ""


def explain(err: BaseException) -> str | None:
    from hydra.errors import ConfigCompositionException, MissingConfigException, OverrideParseException

    if isinstance(err, MissingConfigException) and err.missing_cfg_file:
        group, _, option = str(err.missing_cfg_file).rpartition("/")
        options = list(err.options or [])
        what = "preset" if group == "experiment" else f"{group} option" if group else "config"
        return f"{group or 'config'}={option}: no such {what}{did_you_mean(option, options)}; {HELP}"
    if isinstance(err, ConfigCompositionException):
        found = re.match(r"Could not override '([^']+)'", str(err))
        cause = err.__cause__
        if found and cause is not None and "not in struct" in str(cause):
            key = found.group(1)
            parent = getattr(cause, "parent_node", None)
            keys = [str(k) for k in parent] if parent is not None else []
            section, _, leaf = key.rpartition(".")
            near = did_you_mean(leaf, keys, f"{section}." if section else "")
            return (
                f"{key}: no such key{' in ' + section if section else ''}{near}; a setting is changed, never "
                f"added, from the command line; {HELP}"
            )
    if isinstance(err, OverrideParseException | ConfigCompositionException):
        first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        return f"{first}; {HELP}"
    return None


def run_main(main: Callable[[], Any]) -> None:
    os.environ["HYDRA_FULL_ERROR"] = "1"  # Hydra raises its errors here instead of printing its advice
    try:
        main()
    except Exception as err:
        line = explain(err)
        if line is None:
            raise
        print(f"dqnrepro: configuration error: {line}", file=sys.stderr)
        sys.exit(2)
