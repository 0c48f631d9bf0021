"""``python -m shad_hw live DIAGRAM ...`` (same as ``shad-blocks live``)."""

import sys

from .cli import main_live

if __name__ == "__main__":
    sys.exit(main_live())
