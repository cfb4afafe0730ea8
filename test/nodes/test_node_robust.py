"""Robust options in the nodes (issue 11): controller_node changes phi, delta, sigma and theta_hat_max at
run time (validated, atomic, the reason names the key), reports saturated / adaptation_frozen in
ControllerStatus; plant_node runs the real loop (delay, vehicle limit and lag, noise) like the offline loop."""
from __future__ import annotations

import math
import time

import numpy as np
import pytest

pytest.importorskip("rclpy")
pytest.importorskip("affine_nh_msgs.msg")

from affine_nh_core.closed_loop import run_closed_loop  # noqa: E402
from affine_nh_core.config import build_controller, build_reference, load_config  # noqa: E402
from affine_nh_core.controller import RobustOptions  # noqa: E402
from affine_nh_msgs.msg import ConstrainedState, ControlInput, ControllerStatus, Reference  # noqa: E402
from nodes_probe import NS, Probe  # noqa: E402
from rcl_interfaces.msg import Parameter as ParameterMsg  # noqa: E402
from rcl_interfaces.msg import ParameterType, ParameterValue  # noqa: E402
from rcl_interfaces.srv import SetParameters, SetParametersAtomically  # noqa: E402
from test_node_suite import ns_of, stamp_from_ns, state_msg  # noqa: E402

pytestmark = pytest.mark.ros

CONTROL, STATUS, STATE, REFERENCE = (f"{NS}/{name}" for name in ("control_input", "controller_status", "state",
                                                                  "reference"))


def _param(name: str, value) -> ParameterMsg:
    if isinstance(value, list):
        return ParameterMsg(name=name, value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE_ARRAY,
                                                            double_array_value=value))
    return ParameterMsg(name=name, value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=value))


def test_robust_options_change_at_run_time_validated_and_atomic(ros_process):
    """Lock-step controller fed by the test: tau equals an offline controller given the same option changes."""
    config = load_config(overrides={"controller.tau_limit": [0.1, 0.3]})
    offline = build_controller(config)
    reference = build_reference(config)
    rate = config.run.control_rate_hz
    node = f"{NS}/controller_node"
    with Probe() as probe:
        probe.record(CONTROL, ControlInput)
        probe.record(STATUS, ControllerStatus)
        ros_process("affine_nh_controller", "controller_node", "--ros-args", "-p", "mode:=lockstep",
                    "-p", "controller.tau_limit:=[0.1, 0.3]")
        q, q_dot, z_dot = [-1.0, 0.0, 0.5], [0.5 * math.sin(0.5), 0.5 * math.cos(0.5), 0.5], [0.5, 0.5]
        state_pub = probe.publisher(ConstrainedState, STATE)
        ref_pub = probe.publisher(Reference, REFERENCE)
        probe.wait_for_subscriber(STATE)
        probe.wait_for_publisher(CONTROL)
        time.sleep(1.0)
        k = 0

        def step(n_steps: int) -> ControllerStatus:
            nonlocal k
            for _ in range(n_steps):
                t_ns = round(k * 1e9 / rate)
                z = [0.5 + 0.01 * k, 0.5]
                sample = reference.sample(k / rate)
                ref = Reference()
                stamp_from_ns(t_ns, ref.header.stamp)
                ref.z_d, ref.z_d_dot = list(sample.z_d), list(sample.z_d_dot)
                ref.z_d_ddot, ref.z_d_dddot = list(sample.z_d_ddot), list(sample.z_d_dddot)
                ref.multiplier_d = list(sample.multiplier_d)
                before = probe.count(STATUS)
                ref_pub.publish(ref)
                state_pub.publish(state_msg(q, q_dot, z, z_dot, t_ns))
                probe.wait_for(lambda: probe.count(STATUS) > before, 10.0, f"status for t_{k}")
                status = probe.messages(STATUS)[-1]
                assert ns_of(status.state_stamp) == t_ns
                want = offline.update(q, q_dot, z, z_dot, [0.0], sample)
                assert np.max(np.abs(np.array(status.tau) - want.tau)) <= 1e-12, (k, list(status.tau), want.tau)
                assert (status.saturated, status.adaptation_frozen) == (want.saturated, want.adaptation_frozen)
                k += 1
            return status

        status = step(3)
        assert status.saturated                                   # tau1 needs 0.25 N here
        # rejected, naming the key; nothing changes
        for params, key in (([_param("controller.boundary_layer", [-0.1])], "controller.boundary_layer"),
                            ([_param("controller.theta_hat_max", 0.5)], "controller.theta_hat_max"),
                            ([_param("controller.boundary_layer", [0.1, 0.2, 0.3])], "controller.boundary_layer")):
            res = probe.call(SetParameters, f"{node}/set_parameters", SetParameters.Request(parameters=params))
            assert not res.results[0].successful and key in res.results[0].reason, res.results[0].reason
        res = probe.call(SetParametersAtomically, f"{node}/set_parameters_atomically",
                         SetParametersAtomically.Request(parameters=[_param("controller.boundary_layer", [0.2]),
                                                                     _param("controller.leakage", 1e9)]))
        assert not res.result.successful and "controller.leakage" in res.result.reason
        step(3)
        # accepted together, applied at once from the next period on
        res = probe.call(SetParametersAtomically, f"{node}/set_parameters_atomically",
                         SetParametersAtomically.Request(parameters=[
                             _param("controller.boundary_layer", [0.2]), _param("controller.adaptation_dead_zone", 10.0),
                             _param("controller.theta_hat_max", 4.0), _param("controller.leakage", 0.5)]))
        assert res.result.successful, res.result.reason
        offline.set_options(RobustOptions((0.2,), 10.0, 4.0, 0.5, (0.1, 0.3)))
        status = step(3)
        assert status.adaptation_frozen and status.theta_hat == probe.messages(STATUS)[-2].theta_hat
        # tau_limit is the vehicle's: fixed for a run
        res = probe.call(SetParameters, f"{node}/set_parameters",
                         SetParameters.Request(parameters=[_param("controller.tau_limit", [5.0, 5.0])]))
        assert not res.results[0].successful


def test_lockstep_real_loop_equals_the_offline_loop(ros_process):
    """plant_node with run.actuation_delay, plant.tau_limit, plant.actuator_time_constant and seeded
    measurement noise, the controller with the vessel's robust options: tau equals the offline loop of the
    same configuration (2 s at 50 Hz)."""
    sets = {"run.control_rate_hz": 50.0, "run.duration": 2.0, "run.actuation_delay": 0.013,
            "plant.tau_limit": [4.0, 0.8], "plant.actuator_time_constant": 0.02,
            "controller.boundary_layer": [0.3], "controller.adaptation_dead_zone": 0.03,
            "controller.tau_limit": [10.0, 3.0], "run.measurement_noise": [0.001], "run.seed": 2}
    config = load_config(overrides=sets)
    offline = run_closed_loop(config)
    args = ["--ros-args", "-p", "mode:=lockstep"]
    for key, value in sets.items():
        args += ["-p", f"{key}:={value}"]
    with Probe() as probe:
        probe.record(CONTROL, ControlInput)
        ros_process("affine_nh_controller", "controller_node", *args)
        ros_process("affine_nh_controller", "trajectory_node", *args)
        probe.wait_for_publisher(CONTROL)
        probe.wait_for_publisher(REFERENCE)
        time.sleep(1.0)
        plant = ros_process("affine_nh_sim", "plant_node", *args)
        assert plant.wait(timeout=120) == 0, plant.describe()
        probe.wait_for(lambda: probe.count(CONTROL) >= config.samples, 10.0, "the last commands")
        tau = {round(ns_of(m.state_stamp) * 1e-9 * 50.0): np.array(m.tau) for m in probe.messages(CONTROL)}
    assert sorted(tau) == list(range(config.samples))
    got = np.array([tau[k] for k in range(config.samples)])
    assert np.max(np.abs(got - offline.tau)) <= 1e-9
