"""The supervisor on its own: stop sequence timing, latching, reset, configuration, kinematics."""

from __future__ import annotations

import numpy as np
import pytest
from shad_hw.safety import SafetyConfig, State, Supervisor, Trigger, ee_jacobian, ee_position

from shad_blocks.shad import kinematics as kin
from shad_blocks.shad import params as P


def _sup(**kw: object) -> Supervisor:
    return Supervisor(SafetyConfig(ramp_s=0.01, hold_s=0.003, post_s=0.002, **kw), dt=1e-3)


def test_stop_sequence_ticks() -> None:
    s = _sup()
    w = np.array([0.1, -0.2, 0.3, 0.4])
    for k in range(5):
        out, en = s.output(k, w)
        assert en and np.array_equal(out, w)
    assert s.trip(5, Trigger.FORCE, "test")
    outs, ens = [], []
    for k in range(5, 30):
        out, en = s.output(k, w * 100)  # whatever the diagram says now is ignored
        outs.append(out)
        ens.append(en)
        if s.finished(k):
            break
    outs = np.array(outs)
    np.testing.assert_allclose(outs[:10, 1], -0.2 * (1 - np.arange(1, 11) / 10))  # linear, 10 ticks
    assert s.zero_tick == 14 and np.all(outs[9:] == 0)
    assert ens[:13] == [True] * 13 and not any(ens[13:])  # 3 ticks held enabled, then disabled
    assert s.disable_tick == 18 and s.state == State.DISABLED
    assert k == 20  # 2 post ticks


def test_first_trigger_wins_and_later_ones_are_recorded() -> None:
    s = _sup()
    s.output(0, np.ones(4) * 0.01)
    s.trip(1, Trigger.STALE, "a")
    assert not s.trip(2, Trigger.FORCE, "b")
    assert not s.trip(3, Trigger.FORCE, "b again")
    assert s.trigger == Trigger.STALE and [(k, t) for k, t, _ in s.later] == [(2, Trigger.FORCE)]


def test_latched_until_an_explicit_reset_after_the_disable() -> None:
    s = _sup()
    s.trip(0, Trigger.SIGINT)
    s.output(0, np.zeros(4))
    with pytest.raises(RuntimeError, match="reset refused in state RAMP"):
        s.reset()
    k = 1
    while s.state != State.DISABLED:
        s.output(k, np.zeros(4))
        k += 1
    for k2 in range(k, k + 50):  # stays stopped whatever happens
        out, en = s.output(k2, np.ones(4))
        assert not en and not out.any()
    s.reset()
    assert s.running and s.trigger == Trigger.NONE
    out, en = s.output(100, np.ones(4) * 0.01)
    assert en and out.any()


def test_disabled_triggers_and_config_errors() -> None:
    s = _sup(disabled={"overrun"})
    for k in range(100):
        s.note_overrun(k, True)
    assert s.running
    with pytest.raises(ValueError, match=r"unknown triggers \['OVERRUNS'\]"):
        SafetyConfig(disabled={"OVERRUNS"})
    with pytest.raises(ValueError, match=r"\['SIGINT'\] cannot be disabled"):
        SafetyConfig(disabled={"SIGINT"})
    with pytest.raises(ValueError, match="ramp_s must be > 0"):
        SafetyConfig(ramp_s=0)


def test_overrun_window() -> None:
    s = _sup(max_overruns=3, overrun_window=100)
    for k in (0, 50, 99):
        s.note_overrun(k, True)
    s.note_overrun(150, True)  # tick 0 and 50 have left the window
    assert s.running
    s.note_overrun(160, True)
    s.note_overrun(170, True)
    assert s.trigger == Trigger.OVERRUN and s.trip_tick == 170


@pytest.mark.parametrize("q", [P.TH_I, (0.5, 0.3, -1.2, 2.0), (1.7, -2.5, 0.1, -0.4)])
def test_scalar_kinematics_match_the_library(q: tuple[float, ...]) -> None:
    np.testing.assert_allclose(ee_position(list(q), P.LINKS), kin.forward_kinematics(np.array(q)), atol=1e-14)
    np.testing.assert_allclose(np.array(ee_jacobian(list(q), P.LINKS)), kin.jacobian(np.array(q)), atol=1e-14)


def test_sample_checks_name_what_they_saw() -> None:
    s = _sup()
    s.check_sample(0, np.zeros(4), np.array([0.0, 200.0, 0.0]), np.zeros(3), False)
    assert s.trigger == Trigger.FORCE and "axis y = 200.0 N (limit 118.8 N)" in s.detail
    s = _sup()
    s.check_sample(0, np.array([0.0, np.nan, 0, 0]), np.zeros(3), np.zeros(3), False)
    assert s.trigger == Trigger.NAN
    s = _sup()
    s.check_sample(0, np.zeros(4), np.zeros(3), np.zeros(3), False)
    s.check_sample(1, np.array([0.0, 0.0, 0.05, 0.0]), np.zeros(3), np.zeros(3), False)
    assert s.trigger == Trigger.ENCODER_JUMP and "joint 2 moved 0.05" in s.detail
    s = _sup()
    s.check_command(0, np.array([0.0, 0.0, 0.0, 2.0]))
    assert s.trigger == Trigger.JOINT_SPEED and "commanded speed of joint 3" in s.detail
    s = _sup()
    s.check_command(0, np.zeros(4), D=np.array([0.3, 0.01, 0.2]))
    assert s.trigger == Trigger.CLEARANCE and "D_2 = 10.0 mm < 20 mm" in s.detail


NAN = float("nan")


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"ee_speed_max": NAN}, r"ee_speed_max must be > 0 and finite \(one number\), got nan"),
        ({"ee_speed_max": -0.1}, r"ee_speed_max must be > 0 and finite"),
        ({"ee_speed_max": float("inf")}, r"ee_speed_max must be > 0 and finite"),
        ({"q_max": NAN}, r"q_max must be finite \(one number, or one per joint: 4\), got nan"),
        ({"q_min": (0.0, NAN, 0.0, 0.0)}, r"q_min must be finite"),
        ({"th_i": NAN}, r"th_i must be finite"),
        ({"limit_margin": NAN}, r"limit_margin must be >= 0 and finite"),
        ({"limit_margin": -0.01}, r"limit_margin must be >= 0 and finite"),
        ({"force_max": (100.0, NAN, 100.0)}, r"force_max must be > 0 and finite \(one number, or one per axis: 3\)"),
        ({"force_max": (1.0, 2.0)}, r"force_max must be > 0 and finite .*got \(1.0, 2.0\)"),
        ({"force_max": 0.0}, r"force_max must be > 0 and finite"),
        ({"joint_speed_max": NAN}, r"joint_speed_max must be > 0 and finite"),
        ({"joint_speed_max": (0.25, -0.5, 0.8, 1.2)}, r"joint_speed_max must be > 0 and finite"),
        ({"jump_limit": NAN}, r"jump_limit must be > 0 and finite"),
        ({"clearance_min": NAN}, r"clearance_min must be >= 0 and finite"),
        ({"clearance_min": -0.02}, r"clearance_min must be >= 0 and finite"),
        ({"links": (0.5, 0.0, 0.3)}, r"links must be > 0 and finite"),
        ({"hold_s": NAN}, r"hold_s must be >= 0 and finite"),
        ({"post_s": -1.0}, r"post_s must be >= 0 and finite"),
        ({"ramp_s": float("inf")}, r"ramp_s must be > 0 and finite"),
        ({"ramp_s": "fast"}, r"ramp_s must be > 0 and finite .*got 'fast'"),
        ({"max_overruns": -1}, r"max_overruns must be an integer >= 0, got -1"),
        ({"max_overruns": 2.5}, r"max_overruns must be an integer >= 0, got 2.5"),
        ({"overrun_window": 0}, r"overrun_window must be an integer >= 1"),
        ({"stale_ticks": 0}, r"stale_ticks must be an integer >= 1"),
        ({"speed_window": 0}, r"speed_window must be an integer >= 1"),
        ({"limit_margin": 5.0}, r"q_min \+ limit_margin must be below q_max - limit_margin"),
    ],
)
def test_every_limit_is_validated_naming_it(kw: dict[str, object], match: str) -> None:
    with pytest.raises(ValueError, match=rf"SafetyConfig\.?.*{match}"):
        SafetyConfig(**kw)  # type: ignore[arg-type]


def test_valid_limits_are_kept_as_given() -> None:
    # zero margin and clearance, scalar limits broadcast per joint: accepted, and the checks use them
    s = _sup(limit_margin=0.0, clearance_min=0.0, joint_speed_max=0.3, max_overruns=0)
    np.testing.assert_array_equal(s.w_max, [0.3] * 4)
    np.testing.assert_array_equal(s.lo, P.JOINT_MIN)
    s.note_overrun(5, True)  # max_overruns=0: the first overrun trips
    assert s.trigger == Trigger.OVERRUN and s.trip_tick == 5


def test_a_nan_limit_no_longer_hides_a_fast_handle() -> None:
    # the case: a NaN ee_speed_max let a 68 mm/s handle run; a finite limit trips on the same command
    with pytest.raises(ValueError, match="ee_speed_max"):
        _sup(ee_speed_max=NAN)
    s = _sup(ee_speed_max=0.05)
    s.check_sample(0, np.zeros(4), np.zeros(3), np.zeros(3), False)
    s.check_command(0, np.array([0.068, 0.0, 0.0, 0.0]))  # s1 moves the handle along z at 68 mm/s
    assert s.trigger == Trigger.EE_SPEED and "commanded handle speed 68 mm/s > 50 mm/s" in s.detail


def test_the_overrun_trip_says_which_options_help() -> None:
    s = _sup(max_overruns=1, overrun_window=100)
    s.note_overrun(1, True)
    s.note_overrun(2, True)
    assert s.trigger == Trigger.OVERRUN
    assert "2 overruns in the last 100 ticks" in s.detail
    assert "--fifo --mlock --cpu N" in s.detail and "--max-overruns N" in s.detail
