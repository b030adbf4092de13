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


# hdl/formats.py: the same rounding and saturation as logic, over every code of small
# operands (every bit pattern of the cheap forms' carry and OR terms is reached)

def _comb_outputs(shape, build):
    """Every code of a signal of ``shape`` through the combinational ``build(m, x)``,
    which returns values; their outputs as an int64 array (codes x values)."""
    from amaranth.hdl import Module, Signal
    from amaranth.sim import Simulator

    x = Signal(shape)
    m = Module()
    values = build(m, x)
    outs = [Signal(v.shape(), name=f"out{j}") for j, v in enumerate(values)]
    m.d.comb += [o.eq(v) for o, v in zip(outs, values, strict=True)]
    lo = -(1 << (shape.width - 1)) if shape.signed else 0
    codes = range(lo, lo + (1 << shape.width))
    rows = []

    async def bench(ctx):
        for c in codes:
            ctx.set(x, c)
            rows.append([ctx.get(o) for o in outs])

    sim = Simulator(m)
    sim.add_testbench(bench)
    sim.run()
    return np.array(list(codes), dtype=np.int64), np.array(rows, dtype=np.int64)


@pytest.mark.parametrize(("signed_", "width"), [(True, 2), (True, 7), (True, 9), (False, 1),
                                               (False, 2), (False, 7), (False, 9)])
def test_hdl_round_shift_matches_the_model_exhaustively(signed_, width):
    from amaranth.hdl import signed, unsigned

    from hdl.formats import round_shift as hdl_round_shift

    shifts = list(range(0, width + 2))
    shape = signed(width) if signed_ else unsigned(width)
    codes, got = _comb_outputs(shape, lambda m, x: [hdl_round_shift(x, k) for k in shifts])
    for j, k in enumerate(shifts):
        np.testing.assert_array_equal(got[:, j], round_shift(codes, k), err_msg=f"k={k}")


def test_hdl_round_shift_refuses_a_negative_or_variable_shift():
    from amaranth.hdl import Signal

    from hdl.formats import round_shift as hdl_round_shift

    for k in (-1, 1.5, Signal(3)):
        with pytest.raises(ValueError, match="constant shift"):
            hdl_round_shift(Signal(8), k)


@pytest.mark.parametrize("signed_", [True, False])
@pytest.mark.parametrize("fmt", [Fixed(4, 0, True), Fixed(4, 2, False), Fixed(8, 0, True),
                                 Fixed(8, 0, False), Fixed(2, 0, True), Fixed(1, 0, False)])
def test_hdl_saturate_matches_the_model_exhaustively(signed_, fmt):
    """Operands narrower than, as wide as and wider than the format, either sign."""
    from amaranth.hdl import signed, unsigned

    from hdl.formats import saturate as hdl_saturate

    for width in (2, 3, 4, 5, 8, 9):
        shape = signed(width) if signed_ else unsigned(width)
        codes, got = _comb_outputs(shape, lambda m, x: list(hdl_saturate(m, x, fmt, "s")))
        want, over = saturate(codes, fmt)
        np.testing.assert_array_equal(got[:, 0], want, err_msg=f"{shape} -> {fmt}")
        np.testing.assert_array_equal(got[:, 1], over, err_msg=f"{shape} -> {fmt}")


@pytest.mark.parametrize("shape_signed", [True, False])
def test_hdl_round_shift_parts_sum_to_the_rounding(shape_signed):
    """(kept + carry) >> 1, the two halves a pipeline registers apart, is round_shift."""
    from amaranth.hdl import Signal, signed, unsigned

    from hdl.formats import round_shift_parts

    shape = signed(8) if shape_signed else unsigned(8)
    shifts = range(1, 10)

    def build(m, x):
        out = []
        for k in shifts:
            kept, carry = round_shift_parts(x, k)
            out.append((kept + carry).shift_right(1))
        return out

    codes, got = _comb_outputs(shape, build)
    for j, k in enumerate(shifts):
        np.testing.assert_array_equal(got[:, j], round_shift(codes, k), err_msg=f"k={k}")
    with pytest.raises(ValueError, match="k >= 1"):
        round_shift_parts(Signal(4), 0)
