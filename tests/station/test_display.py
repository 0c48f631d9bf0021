"""Functional tests of the operator display: frames against the logs, trial clock, event-stream rate."""

from __future__ import annotations

import time

import numpy as np
import pytest
from shad_hw.telemetry import Column, TelemetryWriter, read_log
from shad_station.display import DisplayServer
from shad_station.feed import FrameHub, ReplayFeed, TelemetryFeed, Trial, trials_from_meta
from station_rig import fake_live_run, http_get, read_events, synthetic_log, synthetic_path

from shad_blocks.shad import params as P
from shad_blocks.shad.human import TrialProcedure
from shad_blocks.shad.kinematics import forward_kinematics

PROC = TrialProcedure(hold=1.0, move=2.0)  # 7 s: hold 0-1, move up 1-3, hold 3-4, move down 4-6, hold 6-7
TRIAL_START = 0.5


def independent_inside(x: float, y: float, centres: list[tuple[float, float]], diameter: float) -> int:
    d = [np.hypot(x - cx, y - cy) for cx, cy in centres]
    i = int(np.argmin(d))
    return i if d[i] < diameter / 2 else -1


@pytest.fixture(scope="module")
def log_dir(tmp_path_factory):
    return synthetic_log(tmp_path_factory.mktemp("replay"), seconds=8.0)


def test_replayed_log_frames_match_the_logged_positions(log_dir) -> None:
    folder, t, xy = log_dir
    feed = ReplayFeed(FrameHub(), folder, trials=[Trial(TRIAL_START, PROC, 1.3, "T1")])
    assert feed.duration == pytest.approx(8.0)
    for tq in np.linspace(0.0, 8.0, 401):
        f = feed.frame_at(float(tq))
        k = int(np.floor(tq / 1e-3 + 1e-9))  # sample and hold: the last sample at or before tq
        assert (f.x, f.y) == pytest.approx(tuple(synthetic_path(np.array([k * 1e-3]))[0]), abs=1e-12)
        assert (f.x, f.y) == (xy[k, 0], xy[k, 1])
    # the position moved the full 300 mm and back over the log
    xs = [feed.frame_at(float(s)).x for s in np.linspace(0, 8, 81)]
    assert max(xs) - min(xs) == pytest.approx(0.3, abs=1e-9)


def test_target_inside_flags_match_an_independent_computation(log_dir) -> None:
    folder, t, xy = log_dir
    feed = ReplayFeed(FrameHub(), folder, trials=[Trial(TRIAL_START, PROC, 1.3, "T1")])
    seen = set()
    for tq in np.linspace(0.0, 8.0, 801):
        f = feed.frame_at(float(tq))
        centres = [(1.3, 0.0), (1.6, 0.0)]
        assert np.allclose(f.targets, centres, rtol=0, atol=1e-12)
        assert f.target_diameter == 0.06
        assert f.inside == independent_inside(f.x, f.y, centres, 0.06)
        seen.add(f.inside)
    assert seen == {-1, 0, 1}  # the path visits both targets and the space between


def test_timer_runs_during_the_trial_and_resets_after_it(log_dir) -> None:
    folder, _, _ = log_dir
    feed = ReplayFeed(FrameHub(), folder, trials=[Trial(TRIAL_START, PROC, 1.3, "T1")])
    expected = [("hold", 0, 1, 0), ("move up", 1, 3, 1), ("hold", 3, 4, 1), ("move down", 4, 6, 0), ("hold", 6, 7, 0)]
    for name, a, b, target in expected:
        for tau in np.linspace(a + 0.01, b - 0.01, 7):
            f = feed.frame_at(TRIAL_START + float(tau))
            assert f.timer_running and f.trial_id == "T1"
            assert f.timer_s == pytest.approx(tau, abs=1e-9)
            assert f.instruction == name and f.current_target == target
            assert f.time_left == pytest.approx(b - tau, abs=1e-9)
    for t_out in (0.0, 0.3, TRIAL_START + 7.0 + 0.01, 7.9):  # before the trial, and after it: stopped at 0
        f = feed.frame_at(t_out)
        assert not f.timer_running and f.timer_s == 0.0 and f.instruction == "" and f.trial_id == ""


def test_trials_from_a_log_header(tmp_path) -> None:
    meta = {"dt": 1e-3, "trial": {"id": "S01-3", "start_tick": 2000, "x_lower": 1.25, "procedure": {"hold": 2.0}}}
    (tr,) = trials_from_meta(meta)
    assert (tr.start, tr.x_lower, tr.trial_id, tr.procedure.hold, tr.procedure.move) == (2.0, 1.25, "S01-3", 2.0, 6.0)
    assert trials_from_meta({"dt": 1e-3}) == []
    with pytest.raises(ValueError, match="log header field 'trial' is malformed"):
        trials_from_meta({"trial": {"id": "x"}})


def test_replay_refuses_bad_sources(tmp_path) -> None:
    with pytest.raises(ValueError, match="replay source .* does not exist"):
        ReplayFeed(FrameHub(), tmp_path / "nope")
    with pytest.raises(ValueError, match="replay speed must be a positive number"):
        ReplayFeed(FrameHub(), synthetic_log(tmp_path / "a", seconds=0.1)[0], speed=0)


def test_telemetry_feed_follows_a_live_run(tmp_path) -> None:
    """A live admittance run on the fake card; the feed polls its ring buffer from outside the loop."""
    run = fake_live_run(tmp_path / "run", duration=1.5, real_time=False, force=(20.0, 0.0, 0.0))
    hub = FrameHub()
    feed = TelemetryFeed(hub, rate=200.0).attach(run.writer)
    assert feed.source == "q_enc"  # this controller logs no x_handle: forward kinematics of the encoders
    frames = []

    def grab(k: int, _run) -> None:  # the loop calls this each tick: only look, never wait
        f = hub.latest()
        if f is not None and (not frames or frames[-1].seq != f.seq):
            frames.append(f)
        if k % 20 == 0:
            # this run is not paced by a clock: let the feed thread have the interpreter now and then, as
            # the real-time loop's waits do (else a fast loop can finish before the feed polls twice)
            time.sleep(0.001)

    run.on_tick = grab
    feed.begin_trial(PROC, start_tick=200, x_lower=1.3, trial_id="live-1")
    with feed:
        run.run()
    log = read_log(tmp_path / "run")
    assert feed.error is None and feed.torn_reads == 0
    assert len(frames) >= 3
    q = log["q_enc"]
    ticks = log["tick"].astype(int)
    for f in frames:
        k = round(f.t / 1e-3)
        (i,) = np.flatnonzero(ticks == k)
        x_fk = forward_kinematics(np.asarray(P.TH_I) + q[i])
        assert (f.x, f.y) == pytest.approx((x_fk[0], x_fk[1]), abs=1e-12)
        assert f.timer_running == (k >= 200) and f.timer_s == pytest.approx(max(0.0, (k - 200) * 1e-3), abs=1e-9)
    # the 20 N sensor reading moved the handle along x (F_D - F_S: against the reading); the frames show it
    assert frames[0].x - frames[-1].x > 1e-3


def test_telemetry_feed_column_choice_and_torn_reads(tmp_path) -> None:
    wr = TelemetryWriter(
        tmp_path, [Column("tick"), Column("q_enc", (4,)), Column("backend.x_handle", (3,))], 1e-3, capacity=8
    )
    feed = TelemetryFeed(FrameHub(), wr)
    assert feed.source == "backend.x_handle"
    with pytest.raises(ValueError, match="position column 'diagram.x' is not logged"):
        TelemetryFeed(FrameHub(), wr, position="diagram.x")
    wr.put("tick", 0)
    wr.put("backend.x_handle", [1.31, 0.02, 0.0])
    wr.commit()
    assert feed.position_of(feed.read_latest()[1]) == (1.31, 0.02)
    assert feed.read_latest() is None  # nothing new

    class LappingRing:  # the loop goes round the whole ring while the feed copies a row
        def __init__(self, ring):
            self.ring = ring

        def __getitem__(self, i):
            wr.head += wr.capacity
            return self.ring[i]

    wr.commit()
    wr.ring = LappingRing(wr.ring)
    assert feed.read_latest() is None and feed.torn_reads == 1
    wr.ring = wr.ring.ring
    wr.close()


def test_event_stream_sends_at_least_30_frames_per_second(log_dir) -> None:
    folder, t, xy = log_dir
    hub = FrameHub()
    feed = ReplayFeed(hub, folder, trials=[Trial(TRIAL_START, PROC, 1.3, "T1")], rate=100.0)
    with feed, DisplayServer(hub, send_rate=50.0) as server:
        frames, took = read_events(server.port, 1.5)
        status, _, body = http_get(server.port, "/health")
    rate = len(frames) / took
    print(f"event stream: {len(frames)} frames in {took:.2f} s = {rate:.1f} frames/s (server sends <= 50/s)")
    assert rate >= 30.0
    assert status == 200 and b'"status": "ok"' in body
    seqs = [f["seq"] for f in frames]
    assert seqs == sorted(set(seqs))  # each frame once, in order
    for f in frames:  # every frame sent shows a logged position (sample and hold at its time)
        k = int(np.floor(f["t"] / 1e-3 + 1e-9))
        assert (f["x"], f["y"]) == (xy[k, 0], xy[k, 1])


def test_server_refuses_bad_settings() -> None:
    with pytest.raises(ValueError, match="send_rate must be in"):
        DisplayServer(FrameHub(), send_rate=10)
    with pytest.raises(TypeError, match="needs a FrameHub"):
        DisplayServer(object())  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="max_connections"):
        DisplayServer(FrameHub(), max_clients=8, max_connections=8)


def test_page_and_static_files_are_served() -> None:
    with DisplayServer(FrameHub()) as server:
        status, headers, page = http_get(server.port, "/")
        assert status == 200 and b'<canvas id="view"' in page and headers["content-type"].startswith("text/html")
        assert "script-src 'self'" in headers["content-security-policy"]
        status, headers, js = http_get(server.port, "/static/display.js?v=1")
        assert status == 200 and b'new EventSource("/events")' in js
        assert http_get(server.port, "/static/display.css")[0] == 200
        time.sleep(0.01)
