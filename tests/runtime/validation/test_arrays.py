import numpy as np
import pytest

from dmn_runtime.errors import InputError
from dmn_runtime.validation.arrays import (check_disparity_map, check_map, check_ndarray, check_same_shape,
                                          check_unit_map, check_written_image, check_written_map)

MASKED = ("a is a masked array: its masked samples would be used as the values stored under the mask; give "
          "array.filled(value)")


@pytest.mark.parametrize("array", [np.zeros((2, 3), np.float32), np.zeros((2, 3), np.float64),
                                   np.zeros((2, 3), np.uint16), np.zeros((2, 3), np.int64)])
def test_real_arrays_become_float32(array):
    checked = check_map(array, "map")
    assert checked.dtype == np.float32 and checked.shape == (2, 3)


def test_a_float32_array_is_not_copied():
    array = np.zeros((2, 3), np.float32)
    assert check_map(array, "map") is array


@pytest.mark.parametrize("array, options, message", [
    ("map", {}, "map must be a numpy array, got str"),
    (np.zeros((2, 2), bool), {}, "map must hold real numbers, got bool"),
    (np.zeros((2, 2), np.complex64), {}, "map must hold real numbers, got complex64"),
    (np.zeros(3), {}, "map must have 2 dimensions, got shape (3,)"),
    (np.zeros((1, 1)), {"ndim": 1}, "map must have 1 dimension, got shape (1, 1)"),
    (np.array([np.nan, 1.0, np.inf]), {"ndim": 1}, "map holds NaN or inf at 2 of 3 elements"),
    (np.array([[1e300, -1e39]]), {}, "map holds 2 values beyond float32's range (+-3.40282e+38)"),
    (np.array([[1e300]]), {"finite": False}, "map holds 1 value beyond float32's range (+-3.40282e+38)"),
])
def test_bad_maps_are_refused_in_one_line(array, options, message):
    with pytest.raises(InputError) as raised:
        check_map(array, "map", **options)
    assert str(raised.value) == message


@pytest.mark.parametrize("options", [{"finite": False}, {"finite": False, "ndim": None}])
def test_non_finite_values_and_any_shape_pass_where_allowed(options):
    assert np.isnan(check_map(np.array([[np.nan]]), "map", **options)).all()


def test_shapes_must_agree():
    with pytest.raises(InputError) as raised:
        check_same_shape(np.zeros((2, 3)), "first", np.zeros((3, 2)), "second")
    assert str(raised.value) == "first has shape (2, 3) but second has shape (3, 2)"


@pytest.mark.parametrize("array, message", [
    (np.array([[0.0, 1.0 + 1e-6]]), "confidence must lie in [0, 1], got values from 0 to 1.000001"),
    (np.array([[-1.0, 0.5]]), "confidence must lie in [0, 1], got values from -1 to 0.5"),
    (np.array([[np.inf]]), "confidence holds NaN or inf at 1 of 1 elements"),
    (np.array([0.5]), "confidence must have 2 dimensions, got shape (1,)"),
])
def test_a_unit_map_holds_values_in_zero_to_one(array, message):
    with pytest.raises(InputError) as raised:
        check_unit_map(array, "confidence")
    assert str(raised.value) == message


def test_a_unit_map_of_any_shape_passes_as_float32():
    values = check_unit_map(np.array([0, 1], np.uint8), "confidence", ndim=None)
    assert (values.dtype, values.tolist()) == (np.float32, [0.0, 1.0])


@pytest.mark.parametrize("array, color, message", [
    (np.full((2, 2), np.nan, np.float32), False, "d holds NaN or -inf at 4 of 4 elements (inf marks an unknown value)"),
    (np.array([[-np.inf, 1.0]]), False, "d holds NaN or -inf at 1 of 2 elements (inf marks an unknown value)"),
    (np.array([[1e300, 1.0]]), False, "d holds 1 value beyond float32's range (+-3.40282e+38)"),
    (np.zeros((2, 4, 4), np.float32), False, "d must be H x W, got shape (2, 4, 4)"),
    (np.zeros((2, 4, 4), np.float32), True, "d must be H x W or H x W x 3, got shape (2, 4, 4)"),
    (np.zeros(4, np.float32), False, "d must be H x W, got shape (4,)"),
    (np.zeros((0, 4), np.float32), False, "d is empty (shape (0, 4))"),
    ([[1.0]], False, "d must be a numpy array, got list"),
])
def test_a_map_to_write_is_refused_in_one_line(array, color, message):
    with pytest.raises(InputError) as raised:
        check_written_map(array, "d", color=color)
    assert str(raised.value) == message


@pytest.mark.parametrize("array, color", [(np.array([[np.inf, 1.0]], np.float64), False),
                                          (np.zeros((2, 3, 3), np.float32), True)])
def test_inf_and_a_colour_image_are_written_as_given(array, color):
    checked = check_written_map(array, "d", color=color)
    assert checked.dtype == np.float32
    np.testing.assert_array_equal(checked, array)


@pytest.mark.parametrize("value, example", [(5.74869e-41, "5.74869e-41"), (-1.0, "-1"), (np.nan, "nan"), (-np.inf, "-inf"),
                                            (2e6, "2e+06")])
def test_a_disparity_map_value_that_is_no_disparity_is_refused(value, example):
    disparity = np.array([[0.0, 1.0, np.inf, value]], np.float32)
    with pytest.raises(InputError) as raised:
        check_disparity_map(disparity, "truth")
    assert str(raised.value) == (f"truth holds 1 of 4 values that are no disparity (e.g. {example}; each must be 0, "
                                 "within 1.17549e-38 and 1e+06 px, or inf where unknown)")


def test_zero_the_smallest_normal_the_largest_disparity_and_inf_pass():
    tiny = np.finfo(np.float32).tiny
    assert check_disparity_map(np.array([[0.0, tiny, 1e6, np.inf]], np.float32), "truth") is None


@pytest.mark.parametrize("check", [check_ndarray, check_map, check_written_map, check_written_image, check_unit_map])
@pytest.mark.parametrize("array, message", [
    (np.ma.masked_array(np.zeros((2, 2), np.uint8), mask=[[True, False], [False, False]]), MASKED),
    (np.ma.zeros((2, 2), np.float32), MASKED),  # masked nowhere: still a masked array
    (np.asmatrix(np.zeros((2, 2), np.uint8)), "a must be a numpy array, got matrix"),
    (None, "a must be a numpy array, got NoneType"),
])
def test_every_array_check_refuses_masked_arrays_and_matrices(check, array, message):
    with pytest.raises(InputError) as raised:
        check(array, "a")
    assert str(raised.value) == message


def test_a_plain_array_passes_as_itself():
    array = np.zeros((2, 2), np.uint8)
    assert check_ndarray(array, "a") is array
