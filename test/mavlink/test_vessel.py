"""Unit tests of the ROS-free vehicle mathematics (affine_nh_core.vessel): frames, z recovery,
thrust allocation, thrust curve, limits, thruster lag, MANUAL_CONTROL mixing, link monitor."""

import math

import numpy as np
import pytest

from affine_nh_core.boat import BoatOnRiver
from affine_nh_core.errors import ConfigError, InvalidInputError
from affine_nh_core.vessel import (LinkMonitor, RiverFrame, ThrustCurve, ThrusterLag, ThrusterLimiter,
                                   TwinThrusterAllocation, VesselConfig, ZRecovery,
                                   commands_from_manual_control, constraint_residual,
                                   load_vessel_config, manual_control_from_commands,
                                   multiplier_estimate, unwrap_near, wrap_angle)

MODEL = BoatOnRiver(m=1.0, I=1.0, m0=0.1, I0=0.1)


@pytest.mark.parametrize("across", ["starboard", "port"])
@pytest.mark.parametrize("bearing", [0.0, 37.0, 90.0, -120.0, 180.0])
def test_velocity_through_water_points_along_the_reported_yaw(across, bearing):
    """The model moves through the water along (sin th, cos th) in (y, x): in NED that is (cos psi, sin psi)."""
    frame = RiverFrame(3.0, -2.0, bearing, across)
    rng = np.random.default_rng(3)
    for _ in range(20):
        q = np.array([rng.uniform(-5, 5), rng.uniform(-3, 3), rng.uniform(-4, 4)])
        z_dot = np.array([rng.uniform(0.1, 2.0), rng.uniform(-1, 1)])
        q_dot = MODEL.S(q) @ z_dot + MODEL.eta(q)
        north, east, yaw, v_north, v_east, yaw_rate = frame.river_to_ned(q, q_dot)
        stream_ned = frame.rotation.T @ np.array([MODEL.eta(q)[0], 0.0])
        water = np.array([v_north, v_east]) - stream_ned
        assert water @ np.array([math.cos(yaw), math.sin(yaw)]) == pytest.approx(z_dot[0], abs=1e-12)
        assert abs(water @ np.array([-math.sin(yaw), math.cos(yaw)])) < 1e-12   # no sideslip
        q_back, q_dot_back = frame.ned_to_river(north, east, yaw, v_north, v_east, yaw_rate)
        q_back[2] = unwrap_near(q_back[2], q[2])
        np.testing.assert_allclose(q_back, q, atol=1e-12)
        np.testing.assert_allclose(q_dot_back, q_dot, atol=1e-12)


def test_worked_example_of_the_documentation():
    """docs/vehicle-bridge.md: downstream due east, +x to starboard (south)."""
    frame = RiverFrame(0.0, 0.0, 90.0, "starboard")
    assert math.degrees(frame.yaw_from_theta(math.pi / 4)) == pytest.approx(135.0)
    assert math.degrees(frame.yaw_from_theta(math.pi / 2)) == pytest.approx(90.0)
    # 10 m east and 2 m south of the origin: 10 m downstream, 2 m across
    q, q_dot = frame.ned_to_river(-2.0, 10.0, math.radians(135.0), 0.0, 1.0, 0.1)
    np.testing.assert_allclose(q, [10.0, 2.0, math.pi / 4], atol=1e-12)
    np.testing.assert_allclose(q_dot, [1.0, 0.0, -0.1], atol=1e-12)   # theta' = -psi' (s = +1)
    port = RiverFrame(0.0, 0.0, 90.0, "port")
    q, q_dot = port.ned_to_river(2.0, 10.0, math.radians(45.0), 0.0, 0.0, 0.1)
    np.testing.assert_allclose(q, [10.0, 2.0, math.pi / 4], atol=1e-12)
    assert q_dot[2] == pytest.approx(0.1)


def test_frame_rejects_bad_values():
    with pytest.raises(ConfigError, match="vehicle.river.across"):
        RiverFrame(across="left-ish")
    with pytest.raises(InvalidInputError, match="non-finite"):
        RiverFrame().ned_to_river(float("nan"), 0, 0, 0, 0, 0)


def test_angles():
    assert wrap_angle(3 * math.pi) == pytest.approx(-math.pi)
    assert unwrap_near(-3.1, 3.1) == pytest.approx(2 * math.pi - 3.1)


def test_z_recovery_integrates_distance_and_reads_heading():
    """z1 by the trapezoid of z1' (exact for a linear z1'), z2 = theta read from q (z_from_q)."""
    recovery = ZRecovery(MODEL, [0.5, 0.5])
    dt = 0.02
    for k in range(101):
        t = k * dt
        z_dot = np.array([1.0 + 0.5 * t, 0.3])
        q = np.array([0.0, 0.2 * t, 0.5 + 0.3 * t])
        q_dot = MODEL.S(q) @ z_dot + MODEL.eta(q)
        z, z_dot_rec = recovery.update(t, q, q_dot)
        np.testing.assert_allclose(z_dot_rec, z_dot, atol=1e-12)
    assert z[0] == pytest.approx(0.5 + 2.0 + 0.25 * 2.0 ** 2, abs=1e-9)
    assert z[1] == pytest.approx(0.5 + 0.3 * 2.0)
    recovery.restart()                                 # after a gap: value kept, no integration across it
    z_after, _ = recovery.update(10.0, q, q_dot)
    assert z_after[0] == pytest.approx(z[0])
    with pytest.raises(InvalidInputError, match="older"):
        recovery.update(9.0, q, q_dot)


def test_residual_and_multiplier_estimate_match_the_plant_model():
    q = np.array([0.3, 0.7, 0.6])
    z_dot = np.array([0.8, -0.2])
    tau = np.array([1.5, -0.4])
    q_dot = MODEL.S(q) @ z_dot + MODEL.eta(q)
    assert np.max(np.abs(constraint_residual(MODEL, q, q_dot))) < 1e-12
    sideslip = q_dot + 0.1 * MODEL.J(q)[:, 0]          # a vessel that slides sideways violates the constraint
    assert constraint_residual(MODEL, q, sideslip)[0] == pytest.approx(0.1)
    estimate = multiplier_estimate(MODEL, q, z_dot, tau)
    _, z_ddot = MODEL.reduced_rhs(q, z_dot, tau)
    np.testing.assert_allclose(estimate, MODEL.multiplier(q, z_dot, z_ddot, tau))
    # and it satisfies eq. (1): M q'' - B tau = J lambda
    q_ddot = MODEL.S(q) @ z_ddot + MODEL.S_dot(q, q_dot) @ z_dot + MODEL.eta_dot(q, q_dot)
    np.testing.assert_allclose(MODEL.M(q) @ q_ddot - MODEL.B(q) @ tau, MODEL.J(q)[:, 0] * estimate[0], atol=1e-12)


@pytest.mark.parametrize("kind", ["linear", "quadratic"])
def test_thrust_curve_inverse(kind):
    curve = ThrustCurve(kind, 40.0, 20.0)
    u = np.linspace(-1, 1, 41)
    np.testing.assert_allclose(curve.command(curve.thrust(u)), u, atol=1e-12)
    assert curve.thrust(np.array([1.0, -1.0])).tolist() == [40.0, -20.0]
    assert curve.command(np.array([100.0, -100.0])).tolist() == [1.0, -1.0]   # clipped
    if kind == "quadratic":
        assert curve.thrust(np.array([0.5]))[0] == pytest.approx(10.0)


def test_allocation_round_trip_and_signs():
    allocation = TwinThrusterAllocation(0.4)
    thrusts = allocation.thrusts([10.0, 2.0])      # surge 10 N, 2 N m to starboard
    assert thrusts[0] > thrusts[1]                 # port pushes harder to turn to starboard
    np.testing.assert_allclose(thrusts, [7.5, 2.5])
    np.testing.assert_allclose(allocation.wrench(thrusts), [10.0, 2.0])
    frame = RiverFrame(across="starboard")          # theta' = -psi': a positive tau2 turns to port
    assert frame.body_wrench_from_tau([1.0, 1.0])[1] == -1.0
    assert RiverFrame(across="port").body_wrench_from_tau([1.0, 1.0])[1] == 1.0
    with pytest.raises(InvalidInputError):
        allocation.thrusts([float("inf"), 0.0])
    with pytest.raises(ConfigError, match="vehicle.half_beam"):
        TwinThrusterAllocation(0.0)


def test_limiter_saturation_and_rate_limit():
    limiter = ThrusterLimiter(50.0, 30.0, rate_limit=100.0)
    result = limiter.step([10.0, -5.0], dt=0.2)                  # within 20 N per step
    assert result.commanded.tolist() == [10.0, -5.0] and not result.saturated and not result.rate_limited
    result = limiter.step([80.0, -5.0], dt=0.2)
    assert result.saturated and result.rate_limited and result.commanded.tolist() == [30.0, -5.0]
    result = limiter.step([80.0, -80.0], dt=1.0)
    assert result.commanded.tolist() == [50.0, -30.0] and result.saturated and not result.rate_limited


def test_thruster_lag_is_first_order():
    lag = ThrusterLag(0.1)
    for _ in range(10):
        value = lag.step(np.array([10.0, -10.0]), 0.01)
    np.testing.assert_allclose(value, [10 * (1 - math.exp(-1.0)), -10 * (1 - math.exp(-1.0))])
    assert ThrusterLag(0.0).step(np.array([3.0, 4.0]), 0.01).tolist() == [3.0, 4.0]


def test_manual_control_mixing_round_trip():
    for u in ([1.0, 1.0], [1.0, -1.0], [0.3, -0.7], [0.0, 0.0], [-1.0, 0.25]):
        x, r = manual_control_from_commands(u)
        assert abs(x) + abs(r) <= 1000
        np.testing.assert_allclose(commands_from_manual_control(x, r), u, atol=1e-3)
    assert manual_control_from_commands([1.0, 0.0]) == (500, 500)   # port only: yaw to starboard


def test_link_monitor_states():
    monitor = LinkMonitor(heartbeat_timeout=1.0, telemetry_timeout=0.2)
    assert monitor.update(0.0) is None and not monitor.up
    assert monitor.reason(0.0) == "no heartbeat received yet"
    monitor.heartbeat(0.0)
    monitor.telemetry(0.05)
    assert monitor.update(0.1).startswith("link up") and monitor.up
    monitor.heartbeat(0.9)
    assert monitor.update(0.3).startswith("link lost: no telemetry") and not monitor.up
    monitor.telemetry(1.0)
    assert monitor.update(1.0).startswith("link up")
    assert monitor.update(2.0).startswith("link lost: no heartbeat")
    assert monitor.losses == 2


def test_vessel_config_keys_and_yaml(tmp_path):
    assert VesselConfig().to_flat_dict()["vehicle.half_beam"] == 0.3
    with pytest.raises(ConfigError, match="vehicle.beam"):
        VesselConfig.from_flat_dict({"vehicle.beam": 1.0})
    with pytest.raises(ConfigError, match="vehicle.max_forward_thrust"):
        VesselConfig.from_flat_dict({"vehicle.max_forward_thrust": -1.0})
    path = tmp_path / "v.yaml"
    path.write_text("vehicle:\n  half_beam: 0.3\n  across: port\n")
    config = load_vessel_config(str(path), {"vehicle.max_reverse_thrust": 10})
    assert (config.half_beam, config.across, config.max_reverse_thrust) == (0.3, "port", 10.0)
    path.write_text("vehicle: [1, 2\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_vessel_config(str(path))
    repo_default = load_vessel_config(str(__import__("pathlib").Path(__file__).parents[2] / "config" / "vehicle.yaml"))
    assert repo_default == VesselConfig()
