"""Model identities (J^T S = 0, J^T eta = A, ranks, S', eta', closed forms vs matrices) for both models."""
import math

import numpy as np
import pytest

from affine_nh_core.boat import BoatOnRiver, LinearStream, ParabolicStream, UniformStream
from affine_nh_core.errors import InvalidInputError
from affine_nh_core.model import ConstrainedModel, check_model, condition_number_small
from affine_nh_core.wheeled_robot import WheeledMobileRobot

MODELS = {
    "boat_paper_linear": lambda: BoatOnRiver(),
    "boat_heading_linear": lambda: BoatOnRiver(input_matrix="heading", stream=LinearStream(0.7)),
    "boat_paper_uniform": lambda: BoatOnRiver(m=2.0, I=0.5, m0=0.3, I0=0.0, stream=UniformStream(1.5)),
    "boat_heading_parabolic": lambda: BoatOnRiver(input_matrix="heading", stream=ParabolicStream(2.0, 8.0)),
    "robot_differential": lambda: WheeledMobileRobot(),
    "robot_heading": lambda: WheeledMobileRobot(input_matrix="heading"),
}


@pytest.mark.parametrize("name", sorted(MODELS))
def test_model_identities_at_random_states(name):
    model = MODELS[name]()
    rng = np.random.default_rng(42)
    for _ in range(50):
        q = rng.uniform(-4.0, 4.0, size=3)
        q[1] = rng.uniform(0.3, 7.7)  # inside the parabolic river, where C is smooth
        q_dot = rng.normal(scale=2.0, size=3)
        report = check_model(model, q, q_dot, rng=rng)
        assert report.ok, report.message
        assert report.errors["J^T S = 0"] < 1e-12


def test_s1_is_left_inverse_and_admissible_velocity_satisfies_constraint():
    model = BoatOnRiver()
    q = np.array([0.3, -1.2, 0.9])
    S, S1 = model.S(q), model.S1(q)
    assert np.allclose(S1 @ S, np.eye(2), atol=1e-14)
    z_dot = np.array([0.7, -0.4])
    q_dot = S @ z_dot + model.eta(q)
    assert np.max(np.abs(model.J(q).T @ q_dot - model.A(q))) < 1e-14
    # the bridge recovers z' = S1 (q' - eta)
    assert np.allclose(S1 @ (q_dot - model.eta(q)), z_dot, atol=1e-14)


def test_paper_input_matrix_projection_is_diag_sin2theta_1():
    model = BoatOnRiver()
    for th in (0.1, 0.5, math.pi / 4, 1.2):
        q = np.array([0.0, 1.0, th])
        B1 = model.S(q).T @ model.B(q)
        assert np.allclose(B1, np.diag([math.sin(2 * th), 1.0]), atol=1e-14)
        assert condition_number_small(B1.tolist()) == pytest.approx(np.linalg.cond(B1), rel=1e-9)


class _BrokenBoat(BoatOnRiver):
    """eta violates J^T eta = A (off by a constant), S' is wrong."""

    def eta(self, q):
        return super().eta(q) + np.array([0.5, 0.0, 0.0])

    def S_dot(self, q, q_dot):
        return 2.0 * super().S_dot(q, q_dot)


def test_check_model_names_the_failing_identity():
    report = check_model(_BrokenBoat(), [0.0, 1.0, 0.4], [0.1, 0.2, 0.3])
    assert not report.ok
    assert "J^T eta = A" in report.message
    assert "S_dot" in report.message
    assert report.errors["J^T eta = A"] > 0.1


def test_check_model_reports_wrong_shapes():
    class Bad(BoatOnRiver):
        def S(self, q):
            return np.zeros((3, 3))

    report = check_model(Bad(), [0.0, 0.0, 0.3])
    assert not report.ok and "S has shape (3, 3)" in report.message


def test_generic_fallbacks_agree_with_closed_forms():
    """A model that writes only the matrices gets the same plant as the closed forms."""
    class MatrixOnlyBoat(BoatOnRiver):
        kinematics = ConstrainedModel.kinematics
        reduced_terms = ConstrainedModel.reduced_terms
        reduced_rhs = ConstrainedModel.reduced_rhs
        multiplier = ConstrainedModel.multiplier
        constraint_residual = ConstrainedModel.constraint_residual

    fast, slow = BoatOnRiver(), MatrixOnlyBoat()
    q, zd, tau = [0.2, 0.8, 0.6], [0.4, -0.3], [1.2, -0.7]
    a, b = fast.reduced_rhs(q, zd, tau), slow.reduced_rhs(q, zd, tau)
    assert np.allclose(a[0], b[0], atol=1e-14) and np.allclose(a[1], b[1], atol=1e-14)


def test_streams():
    assert LinearStream(2.0)(1.5) == 3.0
    assert UniformStream(0.7)(-100.0) == 0.7
    river = ParabolicStream(2.0, 10.0)
    assert river(5.0) == pytest.approx(2.0)
    assert river(0.0) == 0.0 and river(10.0) == 0.0 and river(-1.0) == 0.0 and river(11.0) == 0.0
    assert river.value_slope(2.5)[1] == pytest.approx(4 * 2.0 * (10 - 5.0) / 100)
    xs = np.array([-1.0, 2.5, 5.0, 12.0])
    vals, slopes = river.value_slope(xs, np)
    assert np.allclose(vals, [river(float(x)) for x in xs])


@pytest.mark.parametrize("kwargs, name", [({"m": 0.0}, "m"), ({"I": -1.0}, "I"), ({"m0": float("nan")}, "m0"),
                                          ({"input_matrix": "sideways"}, "input_matrix")])
def test_bad_model_parameters_are_named(kwargs, name):
    with pytest.raises(InvalidInputError, match=name):
        BoatOnRiver(**kwargs)


def test_no_ros_import_in_core():
    import pathlib
    import affine_nh_core
    src = pathlib.Path(affine_nh_core.__file__).parent
    for path in src.rglob("*.py"):
        text = path.read_text()
        for banned in ("import rclpy", "from rclpy", "import rosidl", "from rosbag2", "import rosbag2"):
            assert banned not in text, f"{path.name} contains {banned!r}"
