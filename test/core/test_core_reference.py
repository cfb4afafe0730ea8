"""References: derivative consistency, user-defined references, desired_path against the closed form."""
import math

import numpy as np
import pytest

from affine_nh_core.boat import BoatOnRiver
from affine_nh_core.errors import InvalidInputError
from affine_nh_core.reference import (ConstantReference, FunctionReference, PaperSinusoid, QuinticPointToPoint,
                                      Sinusoid, check_reference, desired_path)

REFS = {
    "paper": PaperSinusoid(),
    "sinusoid": Sinusoid([0.5, 0.1], [0.3, 0.5], [1.3, 0.5], phase=[0.2, -0.4], slope=[0.5, 0.0]),
    "constant": ConstantReference([1.0, 0.3], multiplier_d=[2.0]),
    "quintic": QuinticPointToPoint([0.0, 0.2], [4.0, 1.0], 1.0, 6.0),
}


@pytest.mark.parametrize("name", sorted(REFS))
def test_builtin_references_have_consistent_derivatives(name):
    # grid off the quintic's breakpoints (its jerk jumps at t_start and t_end)
    check_reference(REFS[name], np.linspace(0.013, 7.987, 157))


def test_paper_sinusoid_values():
    s = PaperSinusoid().sample(0.7)
    assert np.allclose(s.z_d, [math.sqrt(2) * math.sin(0.7) + 2.0, math.pi / 4])
    assert np.allclose(s.z_d_dot, [math.sqrt(2) * math.cos(0.7), 0.0])
    assert np.allclose(s.z_d_dddot, [-math.sqrt(2) * math.cos(0.7), 0.0])
    assert np.allclose(s.multiplier_d, [5.0])


def test_quintic_is_rest_to_rest():
    ref = REFS["quintic"]
    zd, zd1, zd2, _, _ = ref.evaluate(np.array([0.0, 1.0, 3.5, 6.0, 9.0]))
    assert np.allclose(zd[0], [0.0, 0.2]) and np.allclose(zd[-1], [4.0, 1.0]) and np.allclose(zd[3], [4.0, 1.0])
    assert np.allclose(zd[2], [2.0, 0.6])
    assert np.allclose(zd1[[0, 1, 3, 4]], 0.0) and np.allclose(zd2[[0, 1, 3, 4]], 0.0)


def test_user_reference_with_wrong_derivative_is_rejected_naming_it():
    with pytest.raises(InvalidInputError, match="z_d_ddot"):
        FunctionReference(lambda t: [math.sin(t), 0.5], lambda t: [math.cos(t), 0.0],
                          lambda t: [math.sin(t), 0.0],  # sign error: should be -sin
                          lambda t: [-math.cos(t), 0.0], multiplier_d=[1.0])
    with pytest.raises(InvalidInputError, match="z_d_dot"):
        FunctionReference(lambda t: [t * t, 0.0], lambda t: [t, 0.0], lambda t: [2.0, 0.0])


def test_user_reference_consistent_and_nonfinite():
    ref = FunctionReference(lambda t: [t ** 3, 1.0], lambda t: [3 * t ** 2, 0.0], lambda t: [6 * t, 0.0],
                            lambda t: [6.0, 0.0], multiplier_d=[0.5])
    assert np.allclose(ref.sample(2.0).z_d, [8.0, 1.0])
    with pytest.raises(InvalidInputError, match="z_d"):
        FunctionReference(lambda t: [math.nan, 0.0], lambda t: [0.0, 0.0], lambda t: [0.0, 0.0])


def test_reference_parameters_validated():
    with pytest.raises(InvalidInputError, match="reference.amplitude"):
        Sinusoid([0.0, 0.0], [1.0], [1.0, 1.0])
    with pytest.raises(InvalidInputError, match="reference.t_end"):
        QuinticPointToPoint([0, 0], [1, 1], 2.0, 1.0)
    with pytest.raises(InvalidInputError, match="t"):
        PaperSinusoid().sample(float("inf"))


def test_desired_path_matches_closed_form_of_the_paper():
    """q_d = [sin t - cos t, sin t, pi/4] from q_d(0) = [-1, 0, pi/4] (Section 4)."""
    t = np.arange(0.0, 20.0, 1e-3)
    q_d = desired_path(BoatOnRiver(), PaperSinusoid(), [-1.0, 0.0, math.pi / 4], t)
    exact = np.column_stack([np.sin(t) - np.cos(t), np.sin(t), np.full_like(t, math.pi / 4)])
    assert np.max(np.abs(q_d - exact)) < 1e-9
    coarse = desired_path(BoatOnRiver(), PaperSinusoid(), [-1.0, 0.0, math.pi / 4], t[::100])
    assert np.max(np.abs(coarse - exact[::100])) < 1e-5


def test_user_reference_without_third_derivative_gives_a_finite_one():
    # no NaN in a ReferenceSample (a Reference message with NaN is rejected downstream): z_d''' is the
    # central difference of z_d''
    ref = FunctionReference(lambda t: [math.sin(t), 0.2], lambda t: [math.cos(t), 0.0], lambda t: [-math.sin(t), 0.0])
    s = ref.sample(0.7)
    assert np.all(np.isfinite(s.z_d_dddot))
    assert np.allclose(s.z_d_dddot, [-math.cos(0.7), 0.0], atol=1e-7)
