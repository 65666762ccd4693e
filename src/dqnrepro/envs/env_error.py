"""The error of an environment that cannot be used.

Interface: ``EnvError`` (a ``ConfigError``: unknown id, unsupported spaces, a missing optional package,
an env state that does not fit).
"""

from __future__ import annotations

from dqnrepro.errors import ConfigError


class EnvError(ConfigError):
    """An environment that cannot be used (unknown id, unsupported spaces)."""
