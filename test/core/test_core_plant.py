"""The exact plant: constraint residual, multiplier, RK4 vs scipy, bad input."""
import math

import numpy as np
import pytest

from affine_nh_core.boat import BoatOnRiver, ParabolicStream
from affine_nh_core.errors import InvalidInputError, SimulationDivergedError
from affine_nh_core.plant import ConstrainedPlant
from affine_nh_core.wheeled_robot import WheeledMobileRobot


def _plant(method="rk4", model=None, dt=1e-3):
    return ConstrainedPlant(model or BoatOnRiver(), [-1.0, 0.0, 0.5], [0.5, 0.5], [0.5, 0.5], dt, method=method)


def test_initial_state_and_velocity_are_admissible():
    p = _plant()
    s = p.state
    assert s.t == 0.0
    assert np.allclose(s.q_dot, BoatOnRiver().S(s.q) @ s.z_dot + BoatOnRiver().eta(s.q))
    assert abs(s.constraint_residual[0]) < 1e-15
    assert s.multiplier.shape == (1,)


def test_open_loop_residual_and_rk4_against_scipy():
    tau = lambda t: [math.sin(2 * t), 0.3 * math.cos(t)]  # noqa: E731
    rk, sp = _plant("rk4"), _plant("scipy")
    worst = 0.0
    for k in range(300):
        t = k * 0.01
        rk.advance(tau(t), 0.01)
        sp.advance(tau(t), 0.01)
        worst = max(worst, abs(rk.state.constraint_residual[0]), abs(sp.state.constraint_residual[0]))
    assert worst < 1e-12
    assert np.allclose(rk.state.q, sp.state.q, atol=1e-9)
    assert np.allclose(rk.state.z_dot, sp.state.z_dot, atol=1e-9)
    assert rk.state.t == pytest.approx(3.0)


def test_multiplier_satisfies_the_full_equation_of_motion():
    """J lambda = M q'' + V q' + G - B tau with q'' from differentiating the simulated q'."""
    model = BoatOnRiver(stream=ParabolicStream(1.5, 10.0))
    p = ConstrainedPlant(model, [0.0, 4.0, 0.7], [0.0, 0.7], [1.0, 0.3], 1e-4)
    tau = [0.8, -0.2]
    h = 1e-4
    p.advance(tau, 0.5)
    qd0 = p.state.q_dot
    p.advance(tau, h)
    s = p.state
    p.advance(tau, h)
    q_ddot = (p.state.q_dot - qd0) / (2 * h)
    lam = s.multiplier
    resid = model.M(s.q) @ q_ddot - model.B(s.q) @ np.asarray(tau) - model.J(s.q) @ lam
    assert np.max(np.abs(resid)) < 1e-6


def test_multiplier_uses_the_held_tau():
    p = _plant()
    assert p.state.multiplier[0] == pytest.approx(BoatOnRiver().multiplier([-1.0, 0.0, 0.5], [0.5, 0.5], [0, 0], [0, 0])[0])
    p.advance([2.0, 0.0], 0.001)
    s = p.state
    model = BoatOnRiver()
    _, z_ddot = model.reduced_rhs(s.q.tolist(), s.z_dot.tolist(), [2.0, 0.0])
    assert s.multiplier[0] == pytest.approx(model.multiplier(s.q.tolist(), s.z_dot.tolist(), z_ddot, [2.0, 0.0])[0])


def test_substeps_divide_duration():
    p = _plant(dt=1e-3)
    assert p._substeps(1e-3) == 1 and p._substeps(5e-3) == 5 and p._substeps(2.5e-3) == 3
    q = _plant(dt=5e-4)
    for _ in range(10):
        p.advance([0.3, 0.1], 1e-3)
        q.advance([0.3, 0.1], 1e-3)
    assert np.allclose(p.state.q, q.state.q, atol=1e-10)


@pytest.mark.parametrize("tau, name", [([float("nan"), 0.0], "tau"), ([1.0], "tau"), ([1.0, float("inf")], "tau")])
def test_bad_tau_rejected_state_kept(tau, name):
    p = _plant()
    before = p.state
    with pytest.raises(InvalidInputError) as err:
        p.advance(tau, 1e-3)
    assert str(err.value).startswith(name)
    assert p.state is before


def test_bad_duration_and_initial_state():
    p = _plant()
    with pytest.raises(InvalidInputError, match="duration"):
        p.advance([0.0, 0.0], 0.0)
    with pytest.raises(InvalidInputError, match="q0"):
        ConstrainedPlant(BoatOnRiver(), [0.0, 0.0], [0.5, 0.5], [0.5, 0.5], 1e-3)
    with pytest.raises(InvalidInputError, match="z_dot0"):
        ConstrainedPlant(BoatOnRiver(), [0.0, 0.0, 0.5], [0.5, 0.5], [0.5, math.nan], 1e-3)
    with pytest.raises(InvalidInputError, match="integrator_dt"):
        ConstrainedPlant(BoatOnRiver(), [0.0, 0.0, 0.5], [0.5, 0.5], [0.5, 0.5], -1.0)
    with pytest.raises(InvalidInputError, match="method"):
        ConstrainedPlant(BoatOnRiver(), [0.0, 0.0, 0.5], [0.5, 0.5], [0.5, 0.5], 1e-3, method="euler")


def test_divergence_is_reported_and_not_committed():
    p = _plant()
    before = p.state
    with pytest.raises(SimulationDivergedError, match="non-finite"):
        p.advance([1e308, 1e308], 1.0)
    assert p.state is before


def test_reset_and_wheeled_robot_rolls_without_slip():
    p = ConstrainedPlant(WheeledMobileRobot(), [0.0, 0.0, 0.0], [0.0, 0.0], [1.0, 0.5], 1e-3)
    for _ in range(2000):
        p.advance([0.0, 0.0], 1e-3)
    s = p.state
    # no torque: constant speed on a circle of radius v / omega = 2 m around (0, 2)
    assert np.allclose(s.z_dot, [1.0, 0.5], atol=1e-12)
    assert math.hypot(s.q[0], s.q[1] - 2.0) == pytest.approx(2.0, abs=1e-9)
    assert abs(s.constraint_residual[0]) < 1e-12
    # lateral (centripetal) constraint force: lambda = -(m + m0) theta' s' = -(10 + 1) 0.5 1.0
    assert s.multiplier[0] == pytest.approx(-5.5, rel=1e-12)
    p.reset([1.0, 2.0, 0.3], [0.0, 0.3], [0.0, 0.0])
    assert p.state.t == 0.0 and np.allclose(p.state.q, [1.0, 2.0, 0.3])


@pytest.mark.parametrize("model", [BoatOnRiver(), WheeledMobileRobot()])
def test_initial_z_heading_must_equal_q_heading(model):
    # z2 = theta for both models (z_from_q): a plant started with z0[1] != q0[2] would make the controller
    # track a heading that is not the vehicle's
    with pytest.raises(InvalidInputError, match=r"z0\[1\].*q0\[2\]"):
        ConstrainedPlant(model, [0.0, 0.0, 0.5], [0.5, 0.7], [0.5, 0.5], 1e-3)
    p = ConstrainedPlant(model, [0.0, 0.0, 0.5], [0.5, 0.5], [0.5, 0.5], 1e-3)
    before = p.state
    with pytest.raises(InvalidInputError, match=r"z0\[1\]"):
        p.reset([0.0, 0.0, 0.2], [0.0, 0.3], [0.0, 0.0])
    assert p.state is before and p.t == 0.0


def test_a_non_finite_multiplier_is_divergence_not_a_published_output():
    # q, z, z' finite but lambda = (m + m0) theta' s' + ... overflows: the plant must not commit (and so
    # publish) an infinite multiplier
    with pytest.raises(InvalidInputError, match="multiplier"):
        ConstrainedPlant(BoatOnRiver(), [0.0, 0.0, 0.5], [0.0, 0.5], [1e200, 1e200], 1e-3)
    p = ConstrainedPlant(BoatOnRiver(), [0.0, 0.0, 0.5], [0.0, 0.5], [1e154, 1e154], 1e-3)
    assert np.all(np.isfinite(p.state.multiplier))
    before = p.state
    with pytest.raises(SimulationDivergedError, match="multiplier"):
        p.advance([0.0, 1e158], 1e-3)
    assert p.state is before
