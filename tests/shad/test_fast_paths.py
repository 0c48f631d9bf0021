"""The blocks' private fast paths against the public, checked functions.

The fast paths skip the argument validation and evaluate a batch (with
per-member settings) in one vectorised pass. D, y_a, e and the forward
kinematics use the public functions' arithmetic and must be bit-identical;
w_cmd and f use closed forms of the 2x2 pseudo-inverse and of the null-space
projector and must agree to 1e-12 (relative or absolute, whichever is larger).
"""

from __future__ import annotations

import re

import numpy as np
import pytest

import shad_blocks as sb
from shad_blocks.shad import ForwardKinematics, VelocityCommand, params
from shad_blocks.shad import avoidance as av
from shad_blocks.shad import kinematics as kin

TOL = 1e-12
A = np.array(kin.LINKS)


def assert_close(actual: np.ndarray, desired: np.ndarray, what: str) -> None:
    err = np.abs(actual - desired) / np.maximum(1.0, np.abs(desired))
    assert np.all(err <= TOL), f"{what}: largest difference {np.max(err):.3g}"


def random_inputs(rng: np.random.Generator, n: int) -> dict[str, np.ndarray]:
    """Random configurations (a few of them close to stretched/folded) and settings per member."""
    th = rng.uniform(-np.pi, np.pi, (n, 3))
    near = rng.random(n) < 0.15  # wrist and elbow nearly aligned: ill-conditioned Jacobians
    th[near, 1:] = rng.choice([0.0, np.pi], (near.sum(), 2)) + rng.normal(0.0, 1e-3, (near.sum(), 2))
    q = np.column_stack((rng.uniform(0.0, 2.0, n), th))
    return {
        "q": q,
        "X_d": kin.forward_kinematics(q) + rng.normal(0.0, 0.02, (n, 3)),
        "V_d": rng.normal(0.0, 0.05, (n, 3)),
        "Kp": rng.uniform(1.0, 10.0, (n, 3)),
        "U": np.where(rng.random((n, 3)) < 0.1, 0.0, rng.uniform(0.1, 2.0, (n, 3))) + [0.0, 0.0, 0.01],
        "avoid": rng.random(n) < 0.8,
        "gamma": rng.uniform(1.0, 5.0, n),
        "kg": rng.uniform(0.0, 6.0, n),
        "beta": rng.uniform(10.0, 80.0, n),
        "center": rng.uniform(-1.0, 1.5, (n, 2)),
        "radius": rng.uniform(0.05, 0.4, n),
        "link_width": rng.uniform(0.0, 0.1, n),
        "damping": rng.uniform(1e-3, 0.1, n),
        "min_manipulability": rng.uniform(0.0, 1e-3, n),
    }


@pytest.mark.parametrize("pinv", ["exact", "damped"])
@pytest.mark.parametrize("form", ["sum", "softmin"])
@pytest.mark.parametrize("mode", ["segment", "paper"])
def test_unchecked_velocity_command_equals_the_checked_functions(mode: str, form: str, pinv: str) -> None:
    rng = np.random.default_rng([7, len(mode), len(form), len(pinv)])
    n = 120
    v = random_inputs(rng, n)
    s = av._prepare_velocity_command(
        v["U"],
        avoid=v["avoid"],
        gamma=v["gamma"],
        kg=v["kg"],
        beta=v["beta"],
        center=v["center"],
        radius=v["radius"],
        link_width=v["link_width"],
        damping=v["damping"],
        min_manipulability=v["min_manipulability"],
        mode=mode,
        subtask_form=form,
        pinv_method=pinv,
        a=A,
    )
    w, f, D, ya, e, bad = av._velocity_command_unchecked(v["q"], v["X_d"], v["V_d"], v["Kp"], v["U"], s)
    bad = np.zeros(n, bool) if bad is None else np.broadcast_to(bad, (n,))
    # Only ill-conditioned members are left to the checked path.
    G = (lambda J: J @ np.swapaxes(J, -1, -2))(kin.jacobian(v["q"])[:, :2])
    if pinv == "damped":
        G = G + v["damping"][:, None, None] ** 2 * np.eye(2)
    ev = np.linalg.eigvalsh(G)
    kappa = ev[:, 1] / ev[:, 0]
    assert np.all(kappa[~bad] < av._KAPPA_MAX)
    assert np.all(kappa[bad] > 0.5 * av._KAPPA_MAX)
    assert 0 < bad.sum() < 0.3 * n
    for i in np.flatnonzero(~bad):
        ob = av.Obstacle(center=tuple(v["center"][i]), radius=v["radius"][i], link_width=v["link_width"][i])
        kw = {"mode": mode, "a": A}
        w0, f0 = av.velocity_command(
            v["q"][i],
            v["X_d"][i],
            v["V_d"][i],
            v["Kp"][i],
            obstacle=ob if v["avoid"][i] else None,
            gamma=v["gamma"][i],
            kg=v["kg"][i],
            weights=v["U"][i],
            subtask_form=form,
            beta=v["beta"][i],
            pinv_method=pinv,
            damping=v["damping"][i],
            min_manipulability=v["min_manipulability"][i],
            **kw,
        )
        assert_close(w[i], w0, f"w_cmd of member {i}")
        assert_close(f[i], f0, f"f of member {i}")
        np.testing.assert_array_equal(D[i], av.link_clearances(v["q"][i], ob, **kw))
        if form == "sum":
            ya0 = av.subtask(v["q"][i], ob, gamma=v["gamma"][i], weights=v["U"][i], **kw)[0]
        else:
            ya0 = av.soft_min_subtask(v["q"][i], ob, gamma=v["gamma"][i], beta=v["beta"][i], weights=v["U"][i], **kw)[0]
        assert ya[i] == ya0
        np.testing.assert_array_equal(e[i], v["X_d"][i] - kin.forward_kinematics(v["q"][i]))


def _block_and_consts(vc: VelocityCommand, params_: dict | None = None) -> tuple:
    d = sb.Diagram("fast", dt=1e-3)
    d.add("vc", vc)
    for port in ("x_d", "v_d", "q"):
        d.export_input(port, f"vc.{port}")
    cd = d.compile()
    ctx = cd.create_context(params_, None)
    return vc, ctx.consts[[e.path for e in cd.entries].index("vc")]


@pytest.mark.parametrize("pinv", ["exact", "damped"])
@pytest.mark.parametrize("form", ["sum", "softmin"])
def test_block_output_equals_its_checked_path(form: str, pinv: str) -> None:
    """Grouped float settings, ill-conditioned members merged in: every member within 1e-12."""
    rng = np.random.default_rng(11)
    n = 60
    v = random_inputs(rng, n)
    batch = {
        f"vc.{k}": sb.Batch(v[k])
        for k in ("gamma", "kg", "beta", "radius", "link_width", "damping", "Kp", "U", "center")
    }
    batch["vc.avoidance"] = sb.Batch(v["avoid"].astype(float))
    vc, c = _block_and_consts(VelocityCommand(subtask_form=form, pinv_method=pinv, min_manipulability=1e-4), batch)
    assert len(c.groups) == n
    u = (v["X_d"], v["V_d"], v["q"])
    fast = vc.output(0.0, None, u, c)
    checked = vc._checked(*u, c)
    for name, a, b in zip(("w_cmd", "f", "D", "ya", "e"), fast, checked):
        a = np.broadcast_to(a, b.shape)
        if name in ("w_cmd", "f"):
            assert_close(a, b, name)
        else:
            np.testing.assert_array_equal(a, b, err_msg=name)
    # Inputs with a batch axis of 1 against batched settings (e.g. a constant q at tick 0).
    for i in range(3):
        u = (v["X_d"][i : i + 1], v["V_d"][i : i + 1], v["q"][i : i + 1])
        for name, a, b in zip(("w_cmd", "f", "D", "ya", "e"), vc.output(0.0, None, u, c), vc._checked(*u, c)):
            assert a.shape[1:] == b.shape[1:] and a.shape[0] in (1, n)
            assert_close(np.broadcast_to(a, b.shape), b, name)
    vc, c = _block_and_consts(
        VelocityCommand(subtask_form=form, pinv_method=pinv), {"vc.Kp": sb.Batch(v["Kp"]), "vc.U": sb.Batch(v["U"])}
    )
    assert c.single is not None
    u = (v["X_d"][:1], v["V_d"][:1], v["q"][:1])
    # (the checked path cannot take q (1, 4) against weights (n, 3): compare with q broadcast)
    checked = vc._checked(v["X_d"][:1], v["V_d"][:1], np.repeat(v["q"][:1], n, axis=0), c)
    for name, a, b in zip(("w_cmd", "f", "D", "ya", "e"), vc.output(0.0, None, u, c), checked):
        assert_close(np.broadcast_to(a, b.shape), b, name)
    # One set of float settings (c.single), inputs with a batch axis of 1.
    vc, c = _block_and_consts(VelocityCommand(subtask_form=form, pinv_method=pinv))
    for i in range(10):
        u = (v["X_d"][i : i + 1], v["V_d"][i : i + 1], v["q"][i : i + 1])
        try:
            checked = vc._checked(*u, c)
        except kin.SingularConfigurationError as exc:
            with pytest.raises(kin.SingularConfigurationError, match=f"^{re.escape(str(exc))}$"):
                vc.output(0.0, None, u, c)
            continue
        for name, a, b in zip(("w_cmd", "f", "D", "ya", "e"), vc.output(0.0, None, u, c), checked):
            assert a.shape == b.shape
            assert_close(a, b, name)


def test_block_errors_are_those_of_the_checked_path() -> None:
    vc, c = _block_and_consts(VelocityCommand(), {"vc.gamma": sb.Batch([2.0, 3.0, 3.0])})
    good = np.array([params.TH_I] * 3)
    x_d, v_d = kin.forward_kinematics(good), np.zeros((3, 3))
    singular = good.copy()
    singular[2, 2:] = 0.0  # stretched arm, in the second member of the gamma = 3 group
    for args, exc in (
        ((x_d, v_d, singular), kin.SingularConfigurationError),
        ((x_d, v_d, np.where(good == good[0, 1], np.nan, good)), ValueError),
        ((x_d, np.full((3, 3), np.inf), good), ValueError),
        ((np.full((1, 3), np.nan), v_d, good), ValueError),
    ):
        with pytest.raises(exc) as checked:
            vc._checked(*args, c)
        with pytest.raises(exc) as fast:
            vc.output(0.0, None, args, c)
        assert str(fast.value) == str(checked.value)
    assert "at batch index (1,)" in str(
        pytest.raises(kin.SingularConfigurationError, vc.output, 0.0, None, (x_d, v_d, singular), c).value
    )


def test_soft_min_without_weights_still_raises() -> None:
    vc, c = _block_and_consts(VelocityCommand(subtask_form="softmin"), {"vc.U": sb.Batch([[1.0, 1.0, 1.0], [0.0] * 3])})
    q = np.array([params.TH_I] * 2)
    with pytest.raises(ValueError, match="at least one entry > 0"):
        vc.output(0.0, None, (kin.forward_kinematics(q), np.zeros((2, 3)), q), c)


def test_forward_kinematics_fast_path_is_bit_identical() -> None:
    rng = np.random.default_rng(5)
    for shape in ((1, 4), (80, 4), (4,), (6, 5, 4)):
        q = rng.uniform(-7.0, 7.0, shape)
        np.testing.assert_array_equal(kin._forward_kinematics_unchecked(q, A), kin.forward_kinematics(q, A))
    fk = ForwardKinematics()
    q = rng.uniform(-3.0, 3.0, (7, 4))
    np.testing.assert_array_equal(fk.output(0.0, None, (q,), A)[0], kin.forward_kinematics(q))
    q[3, 2] = np.inf
    with pytest.raises(ValueError, match="q contains non-finite values"):
        fk.output(0.0, None, (q,), A)


def test_vectorised_batch_members_equal_their_single_runs() -> None:
    """Obstacle, soft-min and damping settings per member: one pass, bit-identical to the single runs."""
    d = sb.Diagram("loop", dt=1e-3)
    d.add("vc", VelocityCommand(subtask_form="softmin", pinv_method="damped"))
    d.add("plant", sb.shad.IdealKinematicPlant(q0=params.TH_I))
    d.add("vd", sb.Constant([0.02, -0.01, 0.0]))
    x0 = kin.forward_kinematics(np.array(params.TH_I))
    d.connect("vd", "vc.v_d")
    d.connect("plant.q", "vc.q")
    d.connect("vc.w_cmd", "plant.w_cmd")
    d.export_input("x_d", "vc.x_d")
    batch = {
        "vc.radius": sb.Batch([0.275, 0.3, 0.2]),
        "vc.link_width": sb.Batch([0.09, 0.0, 0.05]),
        "vc.beta": sb.Batch([50.0, 20.0, 80.0]),
        "vc.damping": sb.Batch([1e-3, 1e-2, 5e-2]),
        "vc.center": sb.Batch([(0.75, 0.0), (0.8, 0.1), (0.7, -0.1)]),
    }
    ref = {"x_d": lambda t: x0 + np.array([0.02, -0.01, 0.0]) * np.asarray(t)[..., None]}
    res = d.simulate(t_end=0.2, inputs=ref, params=batch)
    for m in range(3):
        single = d.simulate(t_end=0.2, inputs=ref, params={k: b.values[m] for k, b in batch.items()})
        for port in ("vc.w_cmd", "vc.f", "vc.D", "vc.ya", "plant.q"):
            assert np.array_equal(res[port][m], single[port]), (m, port)
