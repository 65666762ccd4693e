"""Which collector learns from a config's store, known before anything is built.

Interface:
- ``collector_of(target)``: the collector class (``collectors.Collector``) that the class the replay group
  builds declares (its ``collector``), found through the registry like every ``_target_``: the choice is
  the store's type, never the option's name. A store class that declares none is refused by name.

The config's checks (``smoke=true``'s settings, the keys each collector reads or refuses) and the
pilot ask it; the build reads the same attribute of the built store.
"""

from __future__ import annotations

from typing import Any

from dqnrepro import registry
from dqnrepro.errors import ConfigError


def collector_of(target: Any) -> Any:
    """The collector of the store that ``target`` (the value of ``replay._target_``) names."""
    store = registry.lookup(target, "replay", "replay._target_")
    collector = getattr(store, "collector", None)
    if collector is None:
        raise ConfigError(
            f"replay._target_ ({target}) declares no collector: a store class names the collector that "
            "learns from it (collector = dqnrepro.collectors.ReplayCollector for a replay memory; "
            "docs/extending.md)"
        )
    return collector
