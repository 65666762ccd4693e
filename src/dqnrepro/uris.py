"""Store URIs as the project shows and checks them: one parse of every store string into one value
(``parse_store`` -> ``Store``: what MLflow is given, what is shown, and the store's identity however it
is spelt), without their credentials (``without_credentials``: what is logged, saved and printed;
``credentials_removed`` from any text), whether MLflow can keep runs at one (``check_store_scheme``),
whose SQLite database a file is (``sqlite_tables``, ``check_sqlite_owner``), and how to ask one for runs
by a tag's value (``tag_filter``).

Every store string, from any source (``tracking_uri``, ``MLFLOW_TRACKING_URI``, ``--store``, ``STORE=``,
the Optuna sweeper's ``storage``, a checkpoint's recorded store), goes through ``parse_store``: an SQLite
store is its real file (relative to the folder the command runs in, links and ``//`` resolved), a server
its normalised address, and a query string or fragment is refused where the scheme gives it no meaning
here (SQLite, HTTP) rather than passed on to a driver that would read it.

Base layer beside ``errors``: no torch, no MLflow, so the tracker's own process imports it cheaply.
"""

from __future__ import annotations

import contextlib
import os
import re
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import urlsplit, urlunsplit

from dqnrepro.errors import ConfigError

SQLITE_PREFIX = "sqlite:///"
MLFLOW_TABLES = {"experiments", "runs", "alembic_version"}  # what every MLflow SQLite store holds
DEFAULT_PORTS = {"http": 80, "https": 443}


@dataclass(frozen=True)
class Store:
    """One store, parsed once. ``uri`` is what MLflow (or Optuna) is given: the canonical spelling, with
    credentials where they were given; ``shown`` the same without them (what is printed, logged, saved);
    ``identity`` one string per store however it was spelt (the SQLite file's real path, a server's
    scheme, host, port and path), never holding credentials; ``sqlite_file`` the real file, or None."""

    uri: str
    shown: str
    identity: str
    scheme: str
    sqlite_file: Path | None = None


def parse_store(text: str, key: str = "tracking_uri", cwd: Path | None = None) -> Store:
    """``text`` (the value of ``key``) as a ``Store``; refused, naming ``key``, where it is not one."""
    text = str(text).strip()
    shown = without_credentials(text)
    if not text:
        raise ConfigError(f"{key} is empty: give sqlite:///<file>, http(s)://<server> or a database URI")
    if "\x00" in text or any(ord(c) < 32 for c in text):
        raise ConfigError(f"{key} ({shown!r}) holds control characters; give the store's address alone")
    here = (cwd or Path.cwd()).resolve()
    if "://" not in text:  # a plain path: MLflow's file store
        folder = Path(os.path.realpath(here / text))
        return Store(folder.as_uri(), folder.as_uri(), f"file://{folder}", "file")
    check_store_scheme(text, key)
    scheme = text.split("://", 1)[0].lower()
    if scheme == "sqlite" or scheme.startswith("sqlite+"):
        return _sqlite_store(text, key, here)
    parts = urlsplit(text)
    if scheme in ("http", "https", "file") and (parts.query or parts.fragment or text.endswith(("?", "#"))):
        raise ConfigError(
            f"{key} ({shown!r}) has a query string or fragment, which a {scheme} store does not take here; "
            "give the address alone"
        )
    if scheme == "file":
        folder = Path(os.path.realpath(here / parts.path))
        return Store(folder.as_uri(), folder.as_uri(), f"file://{folder}", "file")
    host = (parts.hostname or "").lower()
    try:
        port = parts.port or DEFAULT_PORTS.get(scheme)
    except ValueError:
        raise ConfigError(f"{key} ({shown!r}): its port is not a number in 0-65535") from None
    if not host:
        raise ConfigError(f"{key} ({shown!r}) names no host; give {scheme}://<host>:<port>")
    path = re.sub(r"/+", "/", parts.path).rstrip("/")
    bracketed = f"[{host}]" if ":" in host else host  # an IPv6 address
    identity = f"{scheme}://{bracketed}:{port}{path}" + (f"?{parts.query}" if parts.query else "")
    address = f"{bracketed}:{parts.port}" if parts.port else bracketed  # a default port stays implied
    netloc = parts.netloc.rpartition("@")[0] + "@" + address if "@" in parts.netloc else address
    uri = urlunsplit((scheme, netloc, path, parts.query, ""))
    return Store(uri, without_credentials(uri), identity, scheme)


def _sqlite_store(text: str, key: str, here: Path) -> Store:
    shown = without_credentials(text)
    head, _, rest = text.partition("://")
    if not rest.startswith("/") or rest == "/":
        raise ConfigError(
            f"{key} ({shown!r}): an SQLite store is sqlite:///<file> (a path after the third slash; "
            "sqlite:////<absolute path>), not an in-memory database or a host"
        )
    if "?" in rest or "#" in rest:
        raise ConfigError(
            f"{key} ({shown!r}) has a query string or fragment ('?' or '#'), which SQLite's driver would "
            "read as options, not as part of the file's name: give the file alone (and rename a file "
            "whose name holds '?' or '#')"
        )
    path = Path(rest[1:])
    real = Path(os.path.realpath(here / path))  # links, '..' and '//' resolved: the file itself
    if real.is_dir():
        raise ConfigError(f"{key} ({shown!r}) is a folder ({real}); give the database file inside it")
    uri = f"{head}:///{real}"
    return Store(uri, uri, f"sqlite://{real}", "sqlite", real)


def sqlite_tables(path: Path, timeout: float = 0.0) -> set[str] | None:
    """The tables of the SQLite database ``path``, read-only (None: no file, or an empty one); OSError
    where it is not an SQLite database or cannot be read ("... locked" while another process writes it:
    ``timeout`` seconds of SQLite's own wait first)."""
    import sqlite3

    if not path.is_file() or path.stat().st_size == 0:
        return None
    with open(path, "rb") as f:
        header = f.read(16)
    if header != b"SQLite format 3\x00":
        raise OSError(f"{path} is not an SQLite database (it starts with {header[:8]!r})")
    try:
        read_only = f"{path.as_uri()}?mode=ro"
        with contextlib.closing(sqlite3.connect(read_only, uri=True, timeout=timeout)) as con:
            return {row[0] for row in con.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
    except sqlite3.Error as err:
        raise OSError(f"{path} cannot be read as an SQLite database ({err})") from None


def check_sqlite_owner(path: Path, own_tables: set[str], key: str, owner: str) -> None:
    """An SQLite file that holds tables and none of ``owner``'s (``own_tables``) is another application's
    database: refused, untouched, naming ``key`` (MLflow or Optuna would write their schema into it)."""
    tables = sqlite_tables(path)
    if tables and not tables & own_tables:
        listed = ", ".join(sorted(tables)[:5]) + (" ..." if len(tables) > 5 else "")
        raise ConfigError(
            f"{key} ({path}) is an SQLite database of something else (its tables: {listed}), not an "
            f"{owner} store; it is left as it is: give a new file or an {owner} store's"
        )


def without_credentials(uri: str) -> str:
    """``uri`` without a user and password (``http://user:secret@host:port/...`` -> ``http://host:port/...``):
    what is logged, saved and printed of a store's address. MLflow's client alone gets the whole URI."""
    parts = urlsplit(uri)
    if "@" not in parts.netloc:
        return uri
    return urlunsplit(parts._replace(netloc=parts.netloc.rpartition("@")[2]))


CREDENTIAL_VARIABLES = ("MLFLOW_TRACKING_USERNAME", "MLFLOW_TRACKING_PASSWORD")  # MLflow's own route


def credentials_to_environment(argv: list[str], environ: dict[str, str] | os._Environ) -> list[str]:
    """Before anything reads the command line or the environment (Hydra writes both into .hydra/, MLflow
    prints its URI in every "View run at" line): a store URI's user and password, in a ``tracking_uri=``
    override or ``MLFLOW_TRACKING_URI``, move into MLflow's ``MLFLOW_TRACKING_USERNAME`` /
    ``MLFLOW_TRACKING_PASSWORD``, and the URI goes on without them. Returns the rewritten ``argv``; from
    here on no text of the job holds the password, so nothing can print, log or save it."""

    def moved(uri: str) -> str:
        parts = urlsplit(uri)
        if "@" not in parts.netloc:
            return uri
        user, _, password = parts.netloc.rpartition("@")[0].partition(":")
        from urllib.parse import unquote

        for name, value in zip(CREDENTIAL_VARIABLES, (unquote(user), unquote(password)), strict=True):
            if value:
                environ[name] = value
        return without_credentials(uri)

    out: list[str] = []
    for arg in argv:
        key, sep, value = arg.partition("=")
        if out and out[-1] in STORE_FLAGS:  # --store <uri>
            arg = moved(arg)
        elif sep and (key.lstrip("+~") == "tracking_uri" or key in STORE_FLAGS):
            quote = value[0] if value[:1] in ("'", '"') and value[-1:] == value[:1] and len(value) > 1 else ""
            inner = value[1:-1] if quote else value
            arg = f"{key}={quote}{moved(inner)}{quote}"
        out.append(arg)
    if environ.get("MLFLOW_TRACKING_URI"):  # last: the store it names wins over tracking_uri's
        environ["MLFLOW_TRACKING_URI"] = moved(environ["MLFLOW_TRACKING_URI"])
    return out


STORE_FLAGS = ("--store", "--tracking-uri")  # evaluate's, the report's, the ledger's, the import's


def credentials_removed(text: str) -> str:
    """Any URI's user and password taken out of a text (an error message that quotes the URL it asked)."""
    return re.sub(r"(\w[\w+.-]*://)[^/@\s]*@", r"\1", text)


# what MLflow can keep runs in, by URI scheme, and the module a database scheme needs (None: none)
STORE_SCHEMES = {"sqlite": None, "http": None, "https": None, "file": None, "databricks": None,
                 "postgresql": "psycopg2", "mysql": "pymysql", "mssql": "pyodbc"}  # fmt: skip


def check_store_scheme(uri: str, key: str = "tracking_uri") -> None:
    """A URI MLflow cannot keep runs in, or a database scheme whose driver is missing, named for what it
    is (without the URI's credentials), before anything tries to reach it."""
    if "://" not in uri:
        return  # a plain path: MLflow's file store
    scheme, _, driver = uri.split("://", 1)[0].lower().partition("+")
    shown = without_credentials(uri)
    if scheme not in STORE_SCHEMES:
        raise ConfigError(
            f"{key} ({shown!r}): {scheme}:// is not a store MLflow can keep runs in; give "
            "sqlite:///<file>, http(s)://<server> or a database URI (postgresql://, mysql://, mssql://)"
        )
    module = driver or STORE_SCHEMES[scheme]
    if module is not None:
        import importlib.util

        if importlib.util.find_spec(module) is None:
            raise ConfigError(
                f"{key} ({shown!r}): {scheme}:// needs its database driver, the Python module "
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
