"""``python -m lusee``: the ``lusee`` command line."""

from __future__ import annotations

import sys

from lusee.cli import main

if __name__ == "__main__":
    sys.exit(main())
