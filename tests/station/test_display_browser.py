"""The display in a real browser (headless Debian Chromium through Playwright) during simulated trials.

One recording serves the tests: two simulated trials (a short procedure) replayed at real time, the page
sampled every 50 ms, and the server stopped and restarted on the same port in the rest between them.
"""

from __future__ import annotations

import re
import time

import numpy as np
import pytest
from browser_rig import browser_missing, chromium_page, screenshot
from shad_diagrams.factories import admittance_loop
from shad_station.display import DisplayServer
from shad_station.feed import FrameHub, SimulatedTrialFeed

from shad_blocks.shad.human import TrialProcedure

pytestmark = [pytest.mark.slow, pytest.mark.skipif(browser_missing() is not None, reason=str(browser_missing()))]

PROC = TrialProcedure(hold=1.0, move=2.5)  # 8.5 s a trial
REST = 2.5
HANDLE_RGB, PINK_RGB, GREEN_RGB = (0, 100, 0), (255, 182, 217), (60, 180, 75)  # display.js COLOURS

SNAPSHOT = """() => {
  const s = window.shadDisplay;
  const out = {connection: s.connection, frames: s.frames, opens: s.opens, now: performance.now()};
  if (!s.frame || !s.marker) return out;
  out.frame = s.frame; out.view = s.view; out.marker = s.marker;
  out.timer = document.getElementById("timer").textContent;
  out.instruction = document.getElementById("instruction").textContent;
  out.coords = document.getElementById("coords").textContent;
  out.status = document.getElementById("status").textContent;
  out.marker_rgb = s.pixel(s.marker.px, s.marker.py).slice(0, 3);
  // a point just inside each target's edge, on the side away from the handle (never under the marker)
  out.target_rgb = s.targets.map(t => {
    let dx = t.px - s.marker.px, dy = t.py - s.marker.py, n = Math.hypot(dx, dy);
    if (n < 1) { dx = 1; dy = 0; n = 1; }
    return s.pixel(t.px + dx / n * (t.r_px - 4), t.py + dy / n * (t.r_px - 4)).slice(0, 3);
  });
  out.target_inside = s.targets.map(t => t.inside);
  return out;
}"""


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    hub = FrameHub()
    feed = SimulatedTrialFeed(
        hub, loop=admittance_loop, n_trials=2, procedure=PROC, M=100.0, B=200.0, rest=REST, lead_in=1.0, move_time=2.0
    )
    trial2 = feed.trials[1].start
    samples, restart = [], {}
    server = DisplayServer(hub).start()
    port = server.port
    with chromium_page() as page:
        feed.start()
        page.goto(server.url)
        page.wait_for_function("window.shadDisplay.frames > 0", timeout=20000)
        while not feed.finished.is_set():
            replay_t = feed.t[0] + (time.monotonic() - feed._t0_wall) * feed.speed
            if not restart and replay_t > trial2 - REST + 0.5:  # in the rest: stop the server, then restart it
                server.stop()
                restart["stopped_at"] = len(samples)
                t_down = time.monotonic()
                while time.monotonic() - t_down < 1.5:
                    samples.append(page.evaluate(SNAPSHOT))
                    time.sleep(0.05)
                server = DisplayServer(hub, port=port).start()
                restart["restarted_at"] = len(samples)
            samples.append(page.evaluate(SNAPSHOT))
            time.sleep(0.05)
        png = tmp_path_factory.mktemp("screens") / "display.png"
        page.screenshot(path=str(png), type="png")  # for a person to look at; not checked
    server.stop()
    feed.stop()
    return feed, samples, restart


def drawn(samples):
    return [s for s in samples if "frame" in s]


def test_marker_moves_with_the_logged_position(recording) -> None:
    feed, samples, _ = recording
    shown = drawn(samples)
    assert len(shown) > 200
    for s in shown:
        f, v, m = s["frame"], s["view"], s["marker"]
        x, y = feed.xy[feed.sample_index(f["t"])]  # the simulated trial's own numbers at the frame's time
        assert (f["x"], f["y"]) == (x, y)
        # the marker is where the page's mapping puts (x, y): +x up, +y left, centred between the targets
        px = v["width"] / 2 - (y - v["cy_m"]) * v["px_per_m"]
        py = v["height"] / 2 - (x - v["cx_m"]) * v["px_per_m"]
        assert (m["px"], m["py"]) == pytest.approx((px, py), abs=1e-6)
        assert tuple(s["marker_rgb"]) == HANDLE_RGB  # really drawn there, dark green
        assert s["coords"] == f"x {x * 1e3:.1f} mm   y {y * 1e3:.1f} mm".replace("-0.0 ", "0.0 ")
    # it travelled the 300 mm up and back on screen
    py = np.array([s["marker"]["py"] for s in shown])
    scale = shown[0]["view"]["px_per_m"]
    assert (py.max() - py.min()) / scale > 0.28


def test_target_turns_green_when_entered(recording) -> None:
    _, samples, _ = recording
    shown = drawn(samples)
    upper_green = lower_pink_during_hold_up = 0
    for s in shown:
        f = s["frame"]
        r = f["target_diameter"] / 2
        inside = [bool(np.hypot(f["x"] - c[0], f["y"] - c[1]) < r) for c in f["targets"]]
        assert s["target_inside"] == inside
        for i in (0, 1):
            assert tuple(s["target_rgb"][i]) == (GREEN_RGB if inside[i] else PINK_RGB)
        upper_green += inside[1]
        lower_pink_during_hold_up += (not inside[0]) and f["instruction"] == "hold" and f["current_target"] == 1
    assert upper_green >= 10 and lower_pink_during_hold_up >= 10  # the operator reached the upper target


def test_timer_runs_and_resets_for_the_next_trial(recording) -> None:
    feed, samples, _ = recording
    shown = drawn(samples)
    timer = np.array([float(re.fullmatch(r"(\d+\.\d) s", s["timer"]).group(1)) for s in shown])
    running = np.array([s["frame"]["timer_running"] for s in shown])
    t = np.array([s["frame"]["t"] for s in shown])
    for tr in feed.trials:
        inside = running & (t >= tr.start) & (t < tr.stop)
        assert inside.sum() > 50
        assert np.all(np.diff(timer[inside]) >= 0)  # runs forward
        assert timer[inside][0] < 0.5 and timer[inside][-1] > PROC.duration - 0.5
        np.testing.assert_allclose(timer[inside], np.round(t[inside] - tr.start, 1), atol=0.051)
    between = (t >= feed.trials[0].stop) & (t < feed.trials[1].start)
    assert between.sum() > 5 and np.all(timer[between] == 0.0) and not running[between].any()  # reset
    phases = [s["instruction"].split(" \u2014 ")[0] for s in shown if s["frame"]["timer_running"]]
    assert {"hold", "move up", "move down"} <= set(phases)


def test_page_recovers_after_the_server_restarts(recording) -> None:
    _, samples, restart = recording
    down = samples[restart["stopped_at"] : restart["restarted_at"]]
    assert any(s["connection"] == "reconnecting" and s.get("status") == "reconnecting\u2026" for s in down)
    after = samples[restart["restarted_at"] :]
    live_again = [s for s in after if s["connection"] == "live" and s["opens"] >= 2]
    assert live_again, "the page did not reconnect"
    assert live_again[-1]["frames"] > live_again[0]["frames"] + 20  # and frames flow again
    assert live_again[-1]["frame"]["t"] > down[-1]["frame"]["t"] + 1.0


def test_screenshot_helper_writes_a_png(tmp_path) -> None:
    hub = FrameHub()
    with (
        SimulatedTrialFeed(hub, loop=admittance_loop, procedure=PROC, lead_in=0.0, move_time=2.0),
        DisplayServer(hub) as server,
    ):
        png = screenshot(server.url, tmp_path / "page.png", wait_s=0.2)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and not (tmp_path / "page.png.part").exists()
