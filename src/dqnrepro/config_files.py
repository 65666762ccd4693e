"""Where the config files are, known without importing anything heavy (the console scripts' ``--help``
reads them in well under a second): ``conf/`` inside the package, shipped as package data; the
checkout's top-level ``conf/`` is a link to it."""

from pathlib import Path

CONF_DIR = Path(__file__).resolve().parent / "conf"
