"""The error every refused input raises; a module of its own so that anything may import it cheaply
(the MLflow process imports no torch)."""


class ConfigError(ValueError):
    """A configuration value that cannot work; the message says which key and what is allowed."""
