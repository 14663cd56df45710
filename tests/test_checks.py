"""The validation vocabulary: each check converts good input and names what is wrong."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cell.checks import (
    check_array,
    check_bool,
    check_choice,
    check_cloud,
    check_increasing,
    check_int,
    check_number,
    check_points,
    check_rotations,
    check_unit_quaternion,
)
from cell.errors import InputError, KnotError, LimitError, ScanError


def test_number_accepts_and_converts():
    assert check_number(3, "x") == 3.0 and isinstance(check_number(np.float32(2.5), "x"), float)
    assert check_number(0.0, "x", low=0.0) == 0.0


@pytest.mark.parametrize("value, kw, match", [
    (True, {}, "must be a number"), ("1", {}, "must be a number"), (float("nan"), {}, "finite"),
    (float("inf"), {}, "finite"), (0.0, {"positive": True}, "> 0"), (-1.0, {"low": 0.0}, ">= 0"),
    (5.0, {"high": 4.0}, "<= 4"), (0.0, {"low": 0.0, "low_open": True}, "> 0"),
    (4.0, {"high": 4.0, "high_open": True}, "< 4, got 4"),
    (0.6, {"low": 0.0, "high": 0.5}, r"in \[0, 0.5\], got 0.6"),
    (90.0, {"low": 0.0, "high": 90.0, "low_open": True, "high_open": True}, r"in \(0, 90\)")])
def test_number_rejects(value, kw, match):
    with pytest.raises(LimitError, match=match) as err:
        check_number(value, "speed_mm_s", **kw)
    assert err.value.name == "speed_mm_s" and "speed_mm_s" in str(err.value)


def test_int_and_choice():
    assert check_int(np.int64(4), "n", low=4) == 4
    for bad in (4.0, True, "4", 3):
        with pytest.raises(LimitError, match="n must be an integer"):
            check_int(bad, "n", low=4)
    assert check_choice("paper", "closed", ("periodic", "paper")) == "paper"
    with pytest.raises(InputError, match="closed must be one of 'periodic', 'paper'; got True"):
        check_choice(True, "closed", ("periodic", "paper"))


def test_arrays_name_shape_and_index():
    assert check_points([[0, 0, 0]]).dtype == float
    with pytest.raises(InputError, match=r"Expected knots of shape \(N, 3\), got \(4, 2\)"):
        check_points(np.zeros((4, 2)), "knots")
    with pytest.raises(InputError, match="at least 2 rows"):
        check_points(np.zeros((1, 3)), "knots", min_rows=2)
    p = np.zeros((5, 3))
    p[3, 1] = np.nan
    with pytest.raises(InputError, match=r"knots\[3\] is not finite"):
        check_points(p, "knots")
    with pytest.raises(InputError, match="must be numbers"):
        check_array([["a", 1, 2]], "knots", (None, 3))
    assert check_array(np.ones(6), "q", (6,)).shape == (6,)


def test_array_errors_carry_the_row_and_the_callers_type():
    p = np.zeros((5, 3))
    p[2, 0] = np.inf
    with pytest.raises(KnotError, match=r"knots\[2\] is not finite") as err:
        check_points(p, "knots", error=KnotError)
    assert err.value.index == 2
    with pytest.raises(KnotError, match="at least 6 rows"):
        check_points(p, "knots", min_rows=6, error=KnotError)


def test_cloud():
    np.testing.assert_array_equal(check_cloud([[0, 0, 0], [5, 0, 0]]), [[0, 0, 0], [5, 0, 0]])
    with pytest.raises(ScanError, match="cloud is empty"):
        check_cloud(np.zeros((0, 3)))
    with pytest.raises(InputError, match=r"in metres\? .*scale by 1000"):
        check_cloud([[0, 0, 0], [0.2, 0.1, 0.0]])
    with pytest.raises(InputError, match=r"Expected cloud of shape \(N, 3\)"):
        check_cloud(np.zeros((4, 2)))


@settings(deadline=None)  # the first example imports scipy (~0.4 s)
@given(st.lists(st.floats(-3, 3), min_size=3, max_size=3))
def test_rotations_accept_rotations_reject_others(rv):
    from scipy.spatial.transform import Rotation

    r = Rotation.from_rotvec(rv).as_matrix()[None]
    np.testing.assert_array_equal(check_rotations(r, 1), r)
    with pytest.raises(InputError, match=r"rotations\[0\] is not a proper rotation"):
        check_rotations(-r, 1)  # det -1
    with pytest.raises(InputError, match=r"rotations\[1\]"):
        check_rotations(np.concatenate([r, 1.01 * r]))


def test_unit_quaternion():
    np.testing.assert_allclose(check_unit_quaternion([0, 0, 0, 1.0005]), [0, 0, 0, 1])
    with pytest.raises(InputError, match="unit quaternion"):
        check_unit_quaternion([0, 0, 0, 2])


def test_bool_is_true_or_false_itself():
    assert check_bool(True, "flag") is True and check_bool(np.bool_(False), "flag") is False
    for bad in (1, 0, "no", None, [True]):
        with pytest.raises(InputError, match="flag must be true or false"):
            check_bool(bad, "flag")


@given(st.lists(st.floats(0.001, 1.0), min_size=2, max_size=30), st.integers(0, 28))
def test_increasing_names_the_first_sample_that_does_not(steps, k):
    t = np.cumsum(steps)
    np.testing.assert_array_equal(check_increasing(t), t)
    k = k % (len(t) - 1) + 1
    t[k:] -= 2 * t[-1]  # sample k drops below sample k - 1, and later ones drop as well
    with pytest.raises(InputError, match=f"t_s must increase; sample {k} does not") as err:
        check_increasing(t)
    assert err.value.index == k
