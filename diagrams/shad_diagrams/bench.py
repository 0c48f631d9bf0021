"""``python -m shad_diagrams.bench``: :mod:`shad_hw.bench` with the live admittance controllers.

The hardware package measures what it is given; this entry point gives it the
registry's live controllers (with and without null-space avoidance).
"""

from __future__ import annotations

import sys
from collections.abc import Sequence

from shad_hw import bench

from .controllers import admittance_controller

__all__ = ["main"]


def main(argv: Sequence[str] | None = None) -> int:
    """Print the figures of :func:`shad_hw.bench.main` for the live admittance controllers.

    Parameters
    ----------
    argv : sequence of str, optional
        The arguments of :func:`shad_hw.bench.main` (default: ``sys.argv[1:]``).

    Returns
    -------
    int
        The exit status, 0.
    """
    return bench.main(
        argv,
        controllers={
            "controller, avoidance": lambda: admittance_controller(avoidance=True),
            "controller, no avoidance": lambda: admittance_controller(avoidance=False),
        },
    )


if __name__ == "__main__":
    sys.exit(main())
