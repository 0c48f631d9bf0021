"""Output files of the studies: written atomically (never a half-written file)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from shad_blocks.core.files import atomic_write


def write_json(path: Path, obj: Any) -> None:
    """Write ``obj`` as indented JSON to ``path`` via a temporary file and a rename."""

    def dump(f: Any) -> None:
        json.dump(obj, f, indent=2, default=float)
        f.write("\n")

    atomic_write(path, dump)
