import numpy as np
import pytest

from model.formats import FACE_COORD, VECTOR, Fixed, check_width, round_shift, saturate


def test_round_shift_ties_away_from_zero_on_both_signs():
    x = np.array([5, 6, 7, -5, -6, -7, 4, -4, 0, 1, -1, 2, -2, 3, -3])
    # x / 4: 1.25 1.5 1.75 -1.25 -1.5 -1.75 1 -1 0 .25 -.25 .5 -.5 .75 -.75
    assert round_shift(x, 2).tolist() == [1, 2, 2, -1, -2, -2, 1, -1, 0, 0, 0, 1, -1, 1, -1]


def test_round_shift_is_odd_symmetric_and_matches_exact_rounding():
    rng = np.random.default_rng(0)
    x = rng.integers(-(1 << 40), 1 << 40, 100_000)
    for s in (0, 1, 5, 17):
        r = round_shift(x, s)
        np.testing.assert_array_equal(round_shift(-x, s), -r)
        exact = np.sign(x) * np.floor(np.abs(x) / 2.0 ** s + 0.5)
        np.testing.assert_array_equal(r, exact.astype(np.int64))


def test_round_shift_per_element_shift_and_python_ints():
    x = np.array([3, -3, 10], dtype=np.int64)
    assert round_shift(x, np.array([1, 1, 0])).tolist() == [2, -2, 10]
    big = np.array([(1 << 70) + (1 << 9), -((1 << 70) + (1 << 9))], dtype=object)
    assert round_shift(big, 10).tolist() == [(1 << 60) + 1, -((1 << 60) + 1)]


def test_fixed_ranges_and_conversion():
    assert (VECTOR.min_code, VECTOR.max_code, str(VECTOR)) == (-32768, 32767, "S1.14")
    assert FACE_COORD.from_float([1.0, -1.0]).tolist() == [16384, -16384]
    assert Fixed(8, 8, False).describe().startswith("UQ0.8")
    with pytest.raises(ValueError, match="outside format"):
        VECTOR.from_float([2.0])
    assert VECTOR.from_float([5.0, -5.0], clamp=True).tolist() == [32767, -32768]
    with pytest.raises(ValueError, match="outside"):
        VECTOR.check_codes([40000], "n")


def test_saturate_flags_overflow():
    codes, over = saturate(np.array([-40000, 0, 40000]), VECTOR)
    assert codes.tolist() == [-32768, 0, 32767] and over.tolist() == [True, False, True]


@pytest.mark.parametrize("args, exc, message", [
    ((1, 0, True), ValueError, "width must be at least 2"),
    ((8.0, 0, True), TypeError, "width must be an int"),
    ((8, 0, 1), TypeError, "signed must be a bool"),
])
def test_init_wrong_fixed(args, exc, message):
    with pytest.raises(exc, match=message):
        Fixed(*args)


def test_check_width_messages():
    with pytest.raises(ValueError, match=r"w must be in \[2, 4\], not 5"):
        check_width("w", 5, lo=2, hi=4)
    with pytest.raises(TypeError, match="w must be an int"):
        check_width("w", True, lo=0, hi=4)
