"""Helpers of the station tests: headless Debian Chromium through Playwright, and a screenshot tool.

The browser is the system's (``/usr/bin/chromium``, Debian's ``chromium``
package; ``.ci/run`` installs it), never one downloaded by Playwright.
Each launch gets a fresh profile folder.

Run as a script to look at the page during a simulated trial::

    python tests/station/browser_rig.py display.png [--at SECONDS]
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

CHROMIUM = os.environ.get("SHAD_CHROMIUM", "/usr/bin/chromium")
CHROMIUM_FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]


def browser_missing() -> str | None:
    """Why the browser tests cannot run here (None when they can)."""
    if not (Path(CHROMIUM).is_file() and os.access(CHROMIUM, os.X_OK)):
        return f"no Chromium at {CHROMIUM} (install Debian's chromium package, as .ci/run does)"
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        return "the playwright package is not installed (dev extra)"
    return None


@contextmanager
def chromium_page(width: int = 900, height: int = 700) -> Iterator[Any]:
    """A Playwright page in headless system Chromium with a fresh profile."""
    from playwright.sync_api import sync_playwright

    profile = tempfile.mkdtemp(prefix="shad-chromium-")
    try:
        with sync_playwright() as pw:
            ctx = pw.chromium.launch_persistent_context(
                profile,
                executable_path=CHROMIUM,
                headless=True,
                args=CHROMIUM_FLAGS,
                viewport={"width": width, "height": height},
            )
            try:
                yield ctx.pages[0] if ctx.pages else ctx.new_page()
            finally:
                ctx.close()
    finally:
        shutil.rmtree(profile, ignore_errors=True)


def screenshot(url: str, png: str | os.PathLike[str], wait_s: float = 1.0, width: int = 900, height: int = 700) -> Path:
    """Load ``url``, wait ``wait_s`` s for frames, write a PNG of the page; returns its path."""
    out = Path(png)
    with chromium_page(width, height) as page:
        page.goto(url)
        page.wait_for_function("window.shadDisplay && window.shadDisplay.frames > 0", timeout=15000)
        time.sleep(wait_s)
        tmp = out.with_name(out.name + ".part")
        page.screenshot(path=str(tmp), type="png")
        os.replace(tmp, out)  # never a half-written PNG
    return out


def main(argv: list[str] | None = None) -> int:
    """Screenshot the display during a simulated trial (the paper's procedure)."""
    p = argparse.ArgumentParser(description=main.__doc__)
    p.add_argument("png", help="PNG file to write")
    p.add_argument("--at", type=float, default=7.0, help="seconds into the replay (default 7: the move up)")
    args = p.parse_args(argv)
    reason = browser_missing()
    if reason:
        print(f"browser_rig: {reason}", file=sys.stderr)
        return 2
    from shad_diagrams.factories import admittance_loop
    from shad_station.display import DisplayServer
    from shad_station.feed import FrameHub, SimulatedTrialFeed

    hub = FrameHub()
    with SimulatedTrialFeed(hub, loop=admittance_loop, lead_in=0.0), DisplayServer(hub) as server:
        print(screenshot(server.url, args.png, wait_s=args.at))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
