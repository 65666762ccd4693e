"""``python -m dqnrepro.tracking import <file>`` / ``serve --store ... --port ...`` (``command.main``)."""

from __future__ import annotations

import os
import sys

from dqnrepro.tracking.command import main

if __name__ == "__main__":
    from dqnrepro.uris import credentials_to_environment  # a store's password off the command line

    sys.argv[1:] = credentials_to_environment(sys.argv[1:], os.environ)
    main()
