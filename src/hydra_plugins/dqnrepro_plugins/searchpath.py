"""The config search path gains every installed dqnrepro plugin's conf/ folder (``dqnrepro.plugins``)."""

from __future__ import annotations

from hydra.core.config_search_path import ConfigSearchPath
from hydra.plugins.search_path_plugin import SearchPathPlugin


class DqnreproPluginsSearchPath(SearchPathPlugin):
    def manipulate_search_path(self, search_path: ConfigSearchPath) -> None:
        from dqnrepro.plugins import found_conf_dirs  # checked before the job runs (check_before_hydra)

        for plugin in found_conf_dirs():
            search_path.append(
                provider=f"dqnrepro-plugin:{plugin.distribution}", path=f"file://{plugin.path}"
            )
