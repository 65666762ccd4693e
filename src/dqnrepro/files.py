"""Files a job writes: atomically (a kill mid-write keeps the old file), never through a planted link.

The lowest layer with ``config`` and ``errors``: no torch, no MLflow, so the tracker's own process can
save ``unsent.json`` without importing either.
"""

from __future__ import annotations

import os
import secrets
from collections.abc import Callable
from pathlib import Path
from typing import Any


def atomic_write(path: Path, write: Callable[[Path], Any], durable: bool = False) -> Path:
    """``write(tmp)`` into a fresh temporary file beside ``path``, then rename it over ``path``: a kill
    mid-write keeps the old file, and a symlink planted at ``path`` is replaced, never followed.
    ``durable``: fsync the file and its folder (checkpoints), so a crash of the machine keeps it too."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = _new_temporary(path)
    try:
        write(Path(tmp))
        if durable:
            with open(tmp, "rb") as f:
                os.fsync(f.fileno())
        os.replace(tmp, path)
        if durable:
            folder = os.open(path.parent, os.O_RDONLY)
            try:
                os.fsync(folder)
            finally:
                os.close(folder)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def _new_temporary(path: Path) -> str:
    """A new empty file beside ``path`` (O_EXCL: never an existing file or link), with the permissions
    the user's umask gives (tempfile.mkstemp's are 0600, which would hide a job's files from its group)."""
    while True:
        tmp = str(path.parent / f".{path.name}.{secrets.token_hex(6)}.tmp")
        try:
            os.close(os.open(tmp, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o666))
            return tmp
        except FileExistsError:
            continue


def atomic_write_text(path: Path, text: str) -> Path:
    return atomic_write(path, lambda tmp: tmp.write_text(text))
