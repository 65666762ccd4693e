"""Store URIs as the project shows and checks them: without their credentials (``without_credentials``:
what is logged, saved and printed; ``credentials_removed`` from any text), whether MLflow can keep runs at
one (``check_store_scheme``), and how to ask one for runs by a tag's value (``tag_filter``).

Base layer beside ``errors``: no torch, no MLflow, so the tracker's own process imports it cheaply.
"""

from __future__ import annotations

import re

from dqnrepro.errors import ConfigError


def without_credentials(uri: str) -> str:
    """``uri`` without a user and password (``http://user:secret@host:port/...`` -> ``http://host:port/...``):
    what is logged, saved and printed of a store's address. MLflow's client alone gets the whole URI."""
    from urllib.parse import urlsplit, urlunsplit

    parts = urlsplit(uri)
    if "@" not in parts.netloc:
        return uri
    return urlunsplit(parts._replace(netloc=parts.netloc.rpartition("@")[2]))


def credentials_removed(text: str) -> str:
    """Any URI's user and password taken out of a text (an error message that quotes the URL it asked)."""
    return re.sub(r"(\w[\w+.-]*://)[^/@\s]*@", r"\1", text)


# what MLflow can keep runs in, by URI scheme, and the module a database scheme needs (None: none)
STORE_SCHEMES = {"sqlite": None, "http": None, "https": None, "file": None, "databricks": None,
                 "postgresql": "psycopg2", "mysql": "pymysql", "mssql": "pyodbc"}  # fmt: skip


def check_store_scheme(uri: str) -> None:
    """A URI MLflow cannot keep runs in, or a database scheme whose driver is missing, named for what it
    is (without the URI's credentials), before anything tries to reach it."""
    if "://" not in uri:
        return  # a plain path: MLflow's file store
    scheme, _, driver = uri.split("://", 1)[0].partition("+")
    shown = without_credentials(uri)
    if scheme not in STORE_SCHEMES:
        raise ConfigError(
            f"tracking_uri ({shown!r}): {scheme}:// is not a store MLflow can keep runs in; give "
            "sqlite:///<file>, http(s)://<server> or a database URI (postgresql://, mysql://, mssql://)"
        )
    module = driver or STORE_SCHEMES[scheme]
    if module is not None:
        import importlib.util

        if importlib.util.find_spec(module) is None:
            raise ConfigError(
                f"tracking_uri ({shown!r}): {scheme}:// needs its database driver, the Python module "
                f"{module!r}, which is not installed; install it into .venv, or use sqlite:///<file>"
            )


def tag_filter(key: str, value: str) -> str:
    """A search filter for runs whose tag ``key`` is ``value``, or a few more (check each run's tag):
    MLflow's filters quote with ' or " and cannot escape either, so a value holding both is matched by
    LIKE with those characters as wildcards."""
    if "'" not in value:
        return f"tags.{key} = '{value}'"
    if '"' not in value:
        return f'tags.{key} = "{value}"'
    pattern = value.replace("'", "_").replace('"', "_")
    return f"tags.{key} LIKE '{pattern}'"


LOCAL_UI = "http://127.0.0.1:5000"  # `make ui`'s address


def runs_view(tracking_uri: str, experiment_id: str, ui: str = LOCAL_UI) -> str:
    """The MLflow UI's address that lists an experiment's runs: MLflow 3 opens an experiment in its
    GenAI view (traces), with the runs behind a toggle. A server store is its own UI; a database is
    served by `make ui`."""
    base = (
        without_credentials(tracking_uri).rstrip("/")
        if tracking_uri.startswith(("http://", "https://"))
        else ui
    )
    return f"{base}/#/experiments/{experiment_id}/runs"
