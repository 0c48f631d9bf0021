"""res.plot: one axes per signal (or per layout group), y labels with the ports' declared units, legends."""

from __future__ import annotations

import math

import control
import matplotlib
import numpy as np
import pytest

import shad_blocks as sb

matplotlib.use("Agg")


def admittance(amplitude: float | sb.Batch = 10.0) -> sb.Diagram:
    d = sb.Diagram("admittance_1d", dt=1e-3)
    d.add("force", sb.Step(amplitude=amplitude, t_step=1.0, unit="N"))
    d.add("adm", sb.TransferFunction(control.tf([1.0], [100.0, 100.0])))
    d.add("pos", sb.Integrator())
    d.add("target", sb.Constant(np.array([0.5, 1.5]), unit="m"))
    d.connect("force", "adm")
    d.connect("adm", "pos")
    return d


@pytest.mark.parametrize("mode", ["python", "compiled"])
def test_one_axes_per_signal_with_units_and_the_plotted_data(mode: str) -> None:
    res = admittance().simulate(5.0, mode=mode)
    assert res.unit("force") == "N" and res.unit("target") == "m" and res.unit("pos") == ""
    axes = res.plot("force", "pos")
    assert len(axes) == 2
    assert [a.get_ylabel() for a in axes] == ["force [N]", "pos"]
    assert [a.get_xlabel() for a in axes] == ["", "t [s]"]  # shared time axis, labelled at the bottom
    assert axes[0].get_shared_x_axes().joined(axes[0], axes[1])
    (force,) = axes[0].get_lines()
    (pos,) = axes[1].get_lines()
    t = force.get_xdata()
    np.testing.assert_array_equal(t, res.t)
    np.testing.assert_array_equal(force.get_ydata(), np.where(t >= 1.0, 10.0, 0.0))
    # pos: 0.1 (t - 1 - (1 - e^-(t-1))) after the step, to the forward-Euler lag of dt/2
    late = t > 2.0
    analytic = 0.1 * (t[late] - 1 - (1 - np.exp(-(t[late] - 1))))
    np.testing.assert_allclose(pos.get_ydata()[late], analytic, rtol=2e-3)
    assert axes[0].get_legend() is None  # one line: the y label names it


def test_layout_groups_signals_and_mixed_units_go_to_the_legend() -> None:
    res = admittance().simulate(2.0)
    top, bottom = res.plot(layout=[["force", "target"], "target"])
    assert [ln.get_label() for ln in top.get_lines()] == ["force [N]", "target[0] [m]", "target[1] [m]"]
    assert top.get_ylabel() == "force, target"
    assert [t.get_text() for t in top.get_legend().get_texts()] == ["force [N]", "target[0] [m]", "target[1] [m]"]
    assert bottom.get_ylabel() == "target [m]"  # one unit: on the axis, elements in the legend
    assert [t.get_text() for t in bottom.get_legend().get_texts()] == ["target[0]", "target[1]"]
    for ln, value in zip(bottom.get_lines(), (0.5, 1.5)):
        np.testing.assert_array_equal(ln.get_ydata(), np.full(len(res.t), value))


def test_batched_members_and_a_given_axes() -> None:
    res = admittance(sb.Batch([10.0, 20.0, 30.0])).simulate(3.0)
    ax = res.plot("force", members=[0, 2])
    assert [ln.get_label() for ln in ax.get_lines()] == ["force (member 0)", "force (member 2)"]
    np.testing.assert_array_equal(ax.get_lines()[1].get_ydata(), np.where(res.t >= 1.0, 30.0, 0.0))
    import matplotlib.pyplot as plt

    _, given = plt.subplots()
    assert res.plot("force", "pos", ax=given, members=[1]) is given
    assert [ln.get_label() for ln in given.get_lines()] == ["force [N] (member 1)", "pos (member 1)"]
    assert math.isclose(given.get_lines()[0].get_ydata()[-1], 20.0)


def test_bad_arguments_name_what_is_wrong() -> None:
    res = admittance().simulate(0.5)
    with pytest.raises(ValueError, match=r"res.plot: give signal names or layout=, not both"):
        res.plot("pos", layout=["force"])
    with pytest.raises(ValueError, match=r"members= applies to batched results only"):
        res.plot("pos", members=[0])
    with pytest.raises(ValueError, match=r"nothing to plot"):
        res.plot(layout=[[]])
    with pytest.raises(KeyError, match=r"no logged signal 'psos'"):
        res.plot("psos")
    batched = admittance(sb.Batch([1.0, 2.0])).simulate(0.5)
    with pytest.raises(ValueError, match=r"members \[2\] out of range: the run has 2 members \(0..1\)"):
        batched.plot("pos", members=[2])
