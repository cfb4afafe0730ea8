"""The adaptive controller: mu(0) = 0, Remark 4 vs eq. (20), the S^T projection, bad input, singular S^T B."""
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from affine_nh_core.boat import BoatOnRiver
from affine_nh_core.controller import AdaptiveController, ControllerGains
from affine_nh_core.errors import ConfigError, InvalidInputError, SingularInputMatrixError
from affine_nh_core.reference import ConstantReference, PaperSinusoid, ReferenceSample

TS = 1e-3


def _nominal(input_matrix="paper"):
    return BoatOnRiver(m=1.0, I=1.0, m0=0.0, I0=0.0, input_matrix=input_matrix)


def _args(theta=0.6, x=0.3):
    q = [0.1, x, theta]
    z_dot = [0.4, -0.2]
    q_dot = [math.sin(theta) * 0.4 + x, math.cos(theta) * 0.4, -0.2]
    return q, q_dot, [0.5, theta], z_dot, [4.0]


def test_first_update_has_mu_zero_and_theta_hat0():
    ctrl = AdaptiveController(_nominal(), ControllerGains(theta_hat0=1.5), TS)
    ref = PaperSinusoid()
    out = ctrl.update(*_args(), ref.sample(0.0))
    assert np.all(out.mu == 0.0)
    assert out.theta_hat == 1.5
    out2 = ctrl.update(*_args(), ref.sample(TS))
    assert np.any(out2.mu != 0.0)
    ctrl.reset()
    out3 = ctrl.update(*_args(), ref.sample(0.0))
    assert np.all(out3.mu == 0.0) and out3.theta_hat == 1.5
    assert np.array_equal(out3.tau, out.tau)


def test_tau_is_the_st_projection_of_eq15_with_the_nominal_model():
    """At t = 0 (mu = 0): tau = (S^T B)^-1 S^T (M0 zdd_d + V0 zd_d + G0), M0 = M_nom S, ... by matrices."""
    nominal = _nominal()
    ctrl = AdaptiveController(nominal, ControllerGains(), TS)
    q, q_dot, z, z_dot, lam = _args()
    s = PaperSinusoid().sample(0.4)
    out = ctrl.update(q, q_dot, z, z_dot, lam, s)
    S, M = nominal.S(q), nominal.M(q)
    M0, V0 = M @ S, M @ nominal.S_dot(q, q_dot) + nominal.V(q, q_dot) @ S
    G0 = M @ nominal.eta_dot(q, q_dot) + nominal.V(q, q_dot) @ nominal.eta(q) + nominal.G(q)
    tau = np.linalg.solve(S.T @ nominal.B(q), S.T @ (M0 @ s.z_d_ddot + V0 @ s.z_d_dot + G0))
    assert np.allclose(out.tau, tau, atol=1e-12)
    # lambda_c = lambda_d - k_lambda e_lambda is reported, it does not enter tau
    assert np.allclose(out.multiplier_error, [4.0 - 5.0])
    assert np.allclose(out.multiplier_command, [5.0 - 2.0 * (4.0 - 5.0)])
    ctrl2 = AdaptiveController(nominal, ControllerGains(k_lambda=7.0), TS)
    assert np.array_equal(ctrl2.update(q, q_dot, z, z_dot, lam, s).tau, out.tau)


def _feed_error_signal(ctrl, e1_fun, e1_dot_fun, times):
    """Drive the controller with z = z_d - e1(t) for a constant z_d (so e1 is exactly e1_fun)."""
    z_d = np.array([0.0, 0.7])
    ref = ConstantReference(z_d, multiplier_d=[0.0])
    outs = []
    for t in times:
        e1, e1d = np.asarray(e1_fun(t)), np.asarray(e1_dot_fun(t))
        z, z_dot = z_d - e1, -e1d
        th = z[1]
        q = [0.0, 0.5, th]
        q_dot = [math.sin(th) * z_dot[0] + 0.5, math.cos(th) * z_dot[0], z_dot[1]]
        outs.append(ctrl.update(q, q_dot, z, z_dot, [0.0], ref.sample(t)))
    return outs


def test_remark4_closed_form_matches_fine_integration_of_eq20():
    gains = ControllerGains(alpha1=1.0, alpha2=2.0, ks=1.0, k_lambda=2.0, gamma=3.0, theta_hat0=0.7)
    a1, a2 = gains.alpha1, gains.alpha2
    e1 = lambda t: np.array([0.8 * np.exp(-0.2 * t) * np.cos(1.3 * t), 0.3 * np.sin(2.0 * t + 0.4)])  # noqa: E731
    e1d = lambda t: np.array([0.8 * np.exp(-0.2 * t) * (-0.2 * np.cos(1.3 * t) - 1.3 * np.sin(1.3 * t)),  # noqa: E731
                              0.6 * np.cos(2.0 * t + 0.4)])
    e1dd = lambda t: np.array([0.8 * np.exp(-0.2 * t) * ((0.04 - 1.69) * np.cos(1.3 * t) + 0.52 * np.sin(1.3 * t)),  # noqa: E731
                               -1.2 * np.sin(2.0 * t + 0.4)])
    e2 = lambda t: e1d(t) + a1 * e1(t)  # noqa: E731
    rho = lambda t: e1dd(t) + a1 * e1d(t) + a2 * e2(t)  # noqa: E731  rho = e2' + alpha2 e2, eq. (13)
    T = 6.0
    times = np.arange(0.0, T + 0.5 * TS, TS)
    ctrl = AdaptiveController(_nominal("heading"), gains, TS)
    outs = _feed_error_signal(ctrl, e1, e1d, times)
    # fine numerical integration of eq. (20): theta_hat' = sgn(e2)^T rho / gamma
    sol = solve_ivp(lambda t, y: [np.sign(e2(t)) @ rho(t) / gains.gamma], (0.0, T), [gains.theta_hat0],
                    t_eval=times[::500], rtol=1e-11, atol=1e-12, max_step=1e-3)
    got = np.array([o.theta_hat for o in outs])[::500]
    assert np.max(np.abs(got - sol.y[0])) < 2e-6  # measured 2.6e-7 (trapezoidal rule at Ts = 1 ms)
    assert got[-1] != pytest.approx(gains.theta_hat0, abs=0.1)  # the estimate moved: the test is not vacuous
    # mu follows eq. (19) discretised with the trapezoidal rule on the same samples
    e2s = np.array([o.e2 for o in outs])
    th = np.array([o.theta_hat for o in outs])
    integrand = (gains.ks + 1) * a2 * e2s + th[:, None] * np.sign(e2s)
    trap = np.concatenate([np.zeros((1, 2)), np.cumsum(0.5 * TS * (integrand[1:] + integrand[:-1]), axis=0)])
    mu = (gains.ks + 1) * (e2s - e2s[0]) + trap
    assert np.allclose(np.array([o.mu for o in outs]), mu, atol=1e-10)
    assert np.allclose(e2s, np.array([e2(t) for t in times]), atol=1e-12)


def _good(ctrl):
    return ctrl.update(*_args(), PaperSinusoid().sample(0.0))


@pytest.mark.parametrize("which, value, name", [
    (0, [0.1, float("nan"), 0.6], "q"),
    (1, [0.1, 0.2], "q_dot"),
    (2, [0.5, float("inf")], "z"),
    (3, [0.4, -0.2, 0.0], "z_dot"),
    (4, [float("nan")], "multiplier"),
])
def test_bad_state_input_raises_named_error_and_leaves_state(which, value, name):
    ctrl = AdaptiveController(_nominal(), ControllerGains(), TS)
    ref = PaperSinusoid()
    first = ctrl.update(*_args(), ref.sample(0.0))
    args = list(_args())
    args[which] = value
    with pytest.raises(InvalidInputError) as err:
        ctrl.update(*args, ref.sample(TS))
    assert str(err.value).startswith(name + ":")
    assert ctrl.step_count == 1
    # the next good update is the same as in an undisturbed controller
    twin = AdaptiveController(_nominal(), ControllerGains(), TS)
    twin.update(*_args(), ref.sample(0.0))
    assert np.array_equal(ctrl.update(*_args(), ref.sample(TS)).tau, twin.update(*_args(), ref.sample(TS)).tau)
    assert first.theta_hat == 1.0


def test_bad_reference_raises_named_error():
    ctrl = AdaptiveController(_nominal(), ControllerGains(), TS)
    good = PaperSinusoid().sample(0.0)
    bad = ReferenceSample(good.z_d, good.z_d_dot, np.array([np.nan, 0.0]), good.z_d_dddot, good.multiplier_d)
    with pytest.raises(InvalidInputError, match="reference z_d_ddot.*nan"):
        ctrl.update(*_args(), bad)
    bad = ReferenceSample(good.z_d, good.z_d_dot, good.z_d_ddot, good.z_d_dddot, np.array([5.0, 1.0]))
    with pytest.raises(InvalidInputError, match="reference multiplier_d"):
        ctrl.update(*_args(), bad)
    assert ctrl.step_count == 0


@pytest.mark.parametrize("theta", [0.0, 1e-3, -2e-3, math.pi / 2, math.pi / 2 + 1e-3])
def test_paper_b_near_singular_heading_raises_singularity_error(theta):
    ctrl = AdaptiveController(_nominal("paper"), ControllerGains(), TS)
    with pytest.raises(SingularInputMatrixError) as err:
        ctrl.update(*_args(theta=theta), PaperSinusoid().sample(0.0))
    msg = str(err.value)
    assert "q=[" in msg and "condition number" in msg
    assert err.value.condition_number > 100.0
    assert ctrl.step_count == 0
    # the heading-aligned B has no singularity there
    ok = AdaptiveController(_nominal("heading"), ControllerGains(), TS).update(*_args(theta=theta),
                                                                               PaperSinusoid().sample(0.0))
    assert np.all(np.isfinite(ok.tau))


def test_singularity_threshold_is_configurable():
    theta = 0.02  # cond = 1/sin(0.04) ~ 25
    strict = AdaptiveController(_nominal(), ControllerGains(), TS, singularity_condition_max=10.0)
    with pytest.raises(SingularInputMatrixError):
        strict.update(*_args(theta=theta), PaperSinusoid().sample(0.0))
    loose = AdaptiveController(_nominal(), ControllerGains(), TS, singularity_condition_max=100.0)
    assert loose.update(*_args(theta=theta), PaperSinusoid().sample(0.0)).condition_number == pytest.approx(
        1 / math.sin(0.04), rel=1e-9)


@pytest.mark.parametrize("key, value", [("alpha1", 0.5), ("alpha2", 1.0), ("ks", 0.0), ("gamma", 0.0),
                                        ("gamma", -1.0), ("k_lambda", -0.1), ("alpha1", float("nan")),
                                        ("theta_hat0", float("inf")), ("ks", "2"), ("gamma", True),
                                        ("alpha2", [3.0])])
def test_gain_validation_names_the_key(key, value):
    with pytest.raises(ConfigError) as err:
        ControllerGains(**{key: value}).validate()
    assert err.value.key == f"controller.{key}"
    assert str(err.value).startswith(f"controller.{key}:")


def test_set_gains_keeps_old_gains_on_error():
    ctrl = AdaptiveController(_nominal(), ControllerGains(), TS)
    with pytest.raises(ConfigError, match="controller.alpha2"):
        ctrl.set_gains(ControllerGains(alpha2=0.5))
    assert ctrl.gains == ControllerGains()
    ctrl.set_gains(ControllerGains(ks=3.0))
    assert ctrl.gains.ks == 3.0
