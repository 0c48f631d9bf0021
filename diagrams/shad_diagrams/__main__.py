"""``python -m shad_diagrams ...``: the ``shad-blocks`` command."""

import sys

from .cli import main

if __name__ == "__main__":
    sys.exit(main())
