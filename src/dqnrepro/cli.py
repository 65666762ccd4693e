"""The console scripts: ``dqnrepro-train``, ``dqnrepro-evaluate``, ``dqnrepro-report``.

``dqnrepro-train`` is ``python -m dqnrepro.train`` (Hydra's command line, its multirun and its tab
completion: ``eval "$(dqnrepro-train -sc install=bash)"``), with MLflow's process started first as the
module does, and the ``--help`` of ``usage.py`` (read from the config files). Hydra's own page is
``--hydra-help``.
"""

from __future__ import annotations

import sys

from dqnrepro.usage import HELP_FLAGS, help_text


def _credentials_moved() -> None:
    """A store's password leaves the command line and the store URI before anything records them
    (``uris.credentials_to_environment``)."""
    import os

    from dqnrepro.uris import credentials_to_environment

    sys.argv[1:] = credentials_to_environment(sys.argv[1:], os.environ)


def train() -> None:
    """``dqnrepro-train``: ``--help`` from the config files, otherwise ``python -m dqnrepro.train``."""
    _credentials_moved()
    argv = sys.argv[1:]
    if HELP_FLAGS & set(argv):
        print(help_text(argv))
        return
    from dqnrepro import fast

    if not {"-m", "--multirun"} & set(argv) and not fast.off_in(argv) and not _hydra_only(argv):
        from dqnrepro.fast import tracker_process  # as python -m dqnrepro.train does: MLflow's import

        tracker_process.prestart()  # runs in its own process while this one imports torch
    import gc

    from dqnrepro.hydra_errors import run_main
    from dqnrepro.train import main

    try:
        run_main(main)
    finally:
        gc.freeze()


def _hydra_only(argv: list[str]) -> bool:
    """Hydra answers these itself (completion, its help, the config): no job, no MLflow process."""
    return any(a in ("--hydra-help", "-sc", "--shell-completion", "--cfg", "-c", "--info") for a in argv)


def evaluate() -> None:
    _credentials_moved()
    from dqnrepro.evaluate import main

    sys.exit(main())


def report() -> None:
    _credentials_moved()
    from analysis.report import main

    sys.exit(main())
