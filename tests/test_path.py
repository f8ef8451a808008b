import math

import numpy as np
import pytest

from postcrash.path import ReferencePath, wrap_angle

# A 10 m leg east, then a 90-degree left turn and 10 m north.
CORNER = ReferencePath(np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]]))


def test_straight_path_errors_are_y_and_psi_exactly():
    path = ReferencePath.straight()
    rng = np.random.default_rng(1)
    x = rng.uniform(-50.0, 500.0, 200)
    y = rng.uniform(-8.0, 8.0, 200)
    psi = rng.uniform(-3.0, 3.0, 200)
    lateral, heading = path.errors(x, y, psi)
    np.testing.assert_array_equal(lateral, y)
    np.testing.assert_array_equal(heading, psi)


def test_errors_keep_the_shape_of_the_input():
    path = ReferencePath.straight()
    lateral, heading = path.errors(np.zeros((3, 4)), np.ones((3, 4)), np.full((3, 4), 0.2))
    assert lateral.shape == heading.shape == (3, 4)
    lateral, heading = path.errors(1.0, -2.0, 0.1)
    assert lateral.shape == () and float(lateral) == -2.0 and float(heading) == 0.1


def test_left_of_travel_is_positive_heading_north():
    path = ReferencePath(np.array([[0.0, 0.0], [0.0, 10.0]]))
    lateral, heading = path.errors(np.array([-1.0, 2.0]), np.array([5.0, 5.0]),
                                   np.array([math.pi / 2, math.pi / 2 + 0.1]))
    np.testing.assert_array_equal(lateral, [1.0, -2.0])
    np.testing.assert_allclose(heading, [0.0, 0.1], atol=1e-15)


def test_straight_constructor_along_a_heading():
    path = ReferencePath.straight(x0=3.0, y0=-2.0, heading=math.pi / 2)
    lateral, heading = path.errors(np.array([2.0, 4.5]), np.array([40.0, -7.0]),
                                   np.array([math.pi / 2, 0.0]))
    np.testing.assert_allclose(lateral, [1.0, -1.5], rtol=1e-12)
    np.testing.assert_allclose(heading, [0.0, -math.pi / 2], atol=1e-15)


def test_straight_path_heading_west():
    path = ReferencePath(np.array([[0.0, 0.0], [-1.0, 0.0]]))
    lateral, heading = path.errors(np.array([-5.0]), np.array([2.0]), np.array([0.5]))
    assert lateral[0] == -2.0  # north is right of westward travel
    assert heading[0] == pytest.approx(0.5 - math.pi, rel=1e-12)


@pytest.mark.parametrize("x,y,psi,lateral,heading", [
    (5.0, 2.0, 0.1, 2.0, 0.1),                  # left of the first leg
    (5.0, -1.5, -0.2, -1.5, -0.2),              # right of the first leg
    (12.0, 5.0, math.pi / 2, -2.0, 0.0),         # right of the second leg
    (8.5, 6.0, 2.0, 1.5, 2.0 - math.pi / 2),    # left of the second leg, inside the turn
    (9.0, 3.0, 0.0, 1.0, -math.pi / 2),         # inside the turn: 1 m from the second leg
    (7.0, 1.0, 0.0, 1.0, 0.0),                  # inside the turn: 1 m from the first leg
])
def test_corner(x, y, psi, lateral, heading):
    e_y, e_psi = CORNER.errors(np.array([x]), np.array([y]), np.array([psi]))
    assert e_y[0] == pytest.approx(lateral, rel=1e-12)
    assert e_psi[0] == pytest.approx(heading, rel=1e-12, abs=1e-15)


@pytest.mark.parametrize("x,y", [(11.0, 0.0), (11.0, -1.0)])
def test_outside_the_corner_the_error_is_the_distance_to_the_corner(x, y):
    # The nearest point of the path is the corner (10, 0), on the right of travel, so the
    # lateral error is minus the distance to it. (11, 0) is 1 m from the path, not on it.
    e_y, _ = CORNER.errors(np.array([x]), np.array([y]), np.array([0.0]))
    assert e_y[0] == pytest.approx(-math.hypot(x - 10.0, y), rel=1e-12)


def test_lateral_error_is_continuous_around_the_corner():
    # Walking past the corner 1 m outside of it, |e_y| stays 1 m: the path is 1 m away.
    angles = np.linspace(-math.pi / 2, 0.0, 91)
    x = 10.0 + np.cos(angles)
    y = np.sin(angles)
    e_y, _ = CORNER.errors(x, y, np.zeros_like(x))
    np.testing.assert_allclose(e_y, -1.0, rtol=1e-12)


def test_beyond_both_ends_the_first_and_last_segments_extend():
    x = np.array([-5.0, -100.0, 13.0, 8.0])
    y = np.array([2.0, -3.0, 20.0, 60.0])
    psi = np.array([0.0, 0.3, math.pi / 2, 1.0])
    e_y, e_psi = CORNER.errors(x, y, psi)
    np.testing.assert_allclose(e_y, [2.0, -3.0, -3.0, 2.0], rtol=1e-12)
    np.testing.assert_allclose(e_psi, [0.0, 0.3, 0.0, 1.0 - math.pi / 2], rtol=1e-12, atol=1e-15)


def test_repeated_points_are_dropped():
    path = ReferencePath(np.array([[0.0, 0.0], [0.0, 0.0], [10.0, 0.0], [10.0, 0.0]]))
    e_y, e_psi = path.errors(np.array([5.0, 20.0]), np.array([1.0, -1.0]), np.array([0.2, 0.0]))
    np.testing.assert_array_equal(e_y, [1.0, -1.0])
    np.testing.assert_array_equal(e_psi, [0.2, 0.0])


@pytest.mark.parametrize("points", [np.zeros((1, 2)), np.zeros((3, 3)), np.ones((4, 2))])
def test_bad_paths_are_refused(points):
    with pytest.raises(ValueError):
        ReferencePath(points)


def test_heading_error_wraps():
    path = ReferencePath.straight()
    _, e_psi = path.errors(np.zeros(3), np.zeros(3), np.array([3 * math.pi / 2, -3.5, 7.0]))
    np.testing.assert_allclose(e_psi, [-math.pi / 2, 2 * math.pi - 3.5, 7.0 - 2 * math.pi],
                               rtol=1e-12)
    north = ReferencePath(np.array([[0.0, 0.0], [0.0, 1.0]]))
    _, e_psi = north.errors(np.zeros(1), np.zeros(1), np.array([-math.pi + 0.1]))
    assert e_psi[0] == pytest.approx(math.pi / 2 + 0.1, rel=1e-12)


def test_wrap_angle_leaves_angles_in_range_unchanged_bit_for_bit():
    a = np.array([0.0, 1e-300, -1e-300, 0.1, -0.1, 1.0, -3.0, 3.1, math.pi,
                  math.nextafter(-math.pi, 0.0), math.nextafter(math.pi, 0.0)])
    np.testing.assert_array_equal(wrap_angle(a), a)
    rng = np.random.default_rng(2)
    b = rng.uniform(-math.pi, math.pi, 1000)
    b = b[b > -math.pi]
    assert np.array_equal(wrap_angle(b), b)


def test_wrap_angle_wraps():
    got = wrap_angle(np.array([3 * math.pi / 2, -3 * math.pi / 2, 2 * math.pi, 7.0, -20.0,
                               3 * math.pi]))
    np.testing.assert_allclose(got, [-math.pi / 2, math.pi / 2, 0.0, 7.0 - 2 * math.pi,
                                     -20.0 + 6 * math.pi, math.pi], atol=1e-14)


@pytest.mark.parametrize("a", [-math.pi, math.nextafter(math.pi, 4.0), -3 * math.pi, 3 * math.pi,
                               5 * math.pi, -math.pi - 1e-15])
def test_wrap_angle_result_is_in_the_half_open_range(a):
    # (-π, π]: -π itself is outside and maps to π.
    w = float(wrap_angle(a))
    assert -math.pi < w <= math.pi
    assert math.isclose(math.cos(w), math.cos(a), abs_tol=1e-12)
    assert math.isclose(math.sin(w), math.sin(a), abs_tol=1e-12)



def test_yaw_rate_error_is_the_turn_beyond_the_paths():
    # A car driving a 500 m arc at 30 m/s turns at 0.06 rad/s: on its path, its yaw-rate error
    # is zero; turning twice as fast it is that much.
    radius, speed = 500.0, 30.0
    a = np.linspace(0.0, 1.2, 61)
    path = ReferencePath.smoothed(np.c_[radius * np.sin(a), radius - radius * np.cos(a)])
    b = a[10:-10]
    x, y = radius * np.sin(b), radius - radius * np.cos(b)
    on_path = path.yaw_rate_error(x, y, b, np.full(len(b), speed), np.zeros(len(b)),
                                  np.full(len(b), speed / radius))
    np.testing.assert_allclose(on_path, 0.0, atol=1e-3)
    twice = path.yaw_rate_error(x, y, b, np.full(len(b), speed), np.zeros(len(b)),
                                np.full(len(b), 2 * speed / radius))
    np.testing.assert_allclose(twice, speed / radius, atol=1e-3)
    straight = ReferencePath.straight()
    wz = np.array([0.1, -0.2])
    assert straight.yaw_rate_error(np.zeros(2), np.zeros(2), np.zeros(2), np.ones(2),
                                   np.zeros(2), wz) is not None
    np.testing.assert_array_equal(
        straight.yaw_rate_error(np.zeros(2), np.zeros(2), np.zeros(2), np.ones(2), np.zeros(2),
                                wz), wz)
