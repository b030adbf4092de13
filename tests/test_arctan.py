# amaranth: UnusedElaboratable=no
# (components whose constructor raises are never elaborated, by design)
import numpy as np
import pytest

from hdl.arctan import ArctanRom
from model.arctan import (
    ArctanParams,
    accuracy,
    arctan_model,
    arctan_reference,
    arctan_table,
    edge_inputs,
    exhaustive_inputs,
    random_inputs,
    texel_solid_angle_spread,
)
from tb.amaranth_sim import run_cycle_check

#: Non-default widths the model and the RTL are also checked at; the last has K = F
#: (no position inside a segment, so no multiplier) and no guard bits (no rounding).
OTHER_PARAMS = [{"frac": 10, "segment_bits": 5},
                {"frac": 16, "segment_bits": 8, "guard_bits": 2},
                {"frac": 8, "segment_bits": 8, "guard_bits": 0}]


def test_model_exhaustive_faithful():
    """Every one of the 2^16 codes: at most 1 ulp (measured 0.615), mean about 1/4."""
    report = accuracy()
    assert report["inputs"] == 1 << 16
    assert report["max_err_ulp"] <= 0.62
    assert report["mean_err_ulp"] < 0.26
    assert report["faithful"] and report["odd_symmetric"] and report["monotonic"]
    assert report["clamped_inputs"] == (1 << 15) - (1 << 14) - 1 + (1 << 15) - (1 << 14)
    assert report["clamped_max_err_ulp"] == 0.0
    assert report["correctly_rounded_share"] > 0.9
    assert report["rom_bits"] == 129 * (19 + 12)
    assert report["multipliers"] == ["12x7 unsigned"]


def test_model_worst_input_is_where_the_error_is():
    p = ArctanParams()
    report = accuracy(p)
    a = np.array([report["worst_input"]["a"]])
    y = arctan_model(p, {"a": a})["y"] * p.output_format.ulp
    err = abs(y[0] - arctan_reference(p, {"a": a})[0]) / p.output_format.ulp
    assert err == pytest.approx(report["max_err_ulp"])


@pytest.mark.parametrize("kwargs", [{"segment_bits": 8}, *OTHER_PARAMS[:2]])
def test_model_faithful_at_other_widths(kwargs):
    report = accuracy(ArctanParams(**kwargs))
    assert report["max_err_ulp"] < 1.0


def test_model_too_few_segments_is_not_faithful():
    """The error bound is the table's, not the rounding's: 2^5 segments miss at F = 14."""
    assert accuracy(ArctanParams(segment_bits=5))["max_err_ulp"] > 1.0


def test_texel_solid_angle_spread():
    """ANCHORS.md: 5.16 plain, 1.41 equi-angular (exact arctan). Through the ROM the
    texel edges fall on 2^-14 input codes (100 to 200 codes a texel), which widens the
    spread by about 3%; at F = 16 it comes back towards 1.41."""
    report = accuracy()
    assert report["texel_solid_angle_spread_plain"] == pytest.approx(5.16, abs=0.005)
    assert report["texel_solid_angle_spread_arctan_exact"] == pytest.approx(1.41, abs=0.005)
    assert 1.41 < report["texel_solid_angle_spread_arctan"] < 1.46
    fine = texel_solid_angle_spread(ArctanParams(frac=16, segment_bits=8))
    assert 1.41 < fine < report["texel_solid_angle_spread_arctan"]
    assert texel_solid_angle_spread(texels=4096, corrected=False) == pytest.approx(
        3 * np.sqrt(3), rel=1e-3)
    assert texel_solid_angle_spread(texels=4096, ideal=True) == pytest.approx(
        np.sqrt(2), rel=1e-3)
    with pytest.raises(ValueError, match="no input code"):
        texel_solid_angle_spread(ArctanParams(frac=6, segment_bits=4))


@pytest.mark.parametrize("kwargs", [{}, *OTHER_PARAMS])
def test_model_properties_every_code(kwargs):
    """Odd symmetry, saturation, range, monotonicity and the exact points, every code."""
    p = ArctanParams(**kwargs)
    a = exhaustive_inputs(p)["a"]
    out = arctan_model(p, {"a": a})
    y, clamped = out["y"], out["clamped"]
    one = p.one
    # odd symmetry, bit-exact (the most negative code has no opposite)
    np.testing.assert_array_equal(arctan_model(p, {"a": -a[1:]})["y"], -y[1:])
    # saturation exactly beyond +-1.0, to +-1.0
    np.testing.assert_array_equal(clamped, (np.abs(a) > one).astype(np.int64))
    np.testing.assert_array_equal(y[clamped == 1], np.sign(a[clamped == 1]) * one)
    assert np.abs(y).max() == one
    assert np.all(np.diff(y) >= 0)
    at = dict(zip(a.tolist(), y.tolist(), strict=True))
    assert at[0] == 0 and at[one] == one and at[-one] == -one
    assert at[1] == 1 and at[-1] == -1  # (4/pi) 1 ulp = 1.27 ulp
    assert at[one - 1] == one - 1  # slope 2/pi at 1.0: 1.0 - 0.64 ulp
    assert at[a.min()] == -one and at[a.max()] == one


def test_model_table():
    p = ArctanParams()
    c0, d = arctan_table(p)
    assert len(c0) == len(d) == p.rows == 129
    assert c0[0] == 0 and c0[-1] == 1 << p.table_frac and d[-1] == 0
    np.testing.assert_array_equal(c0[:-1] + d[:-1], c0[1:])
    x = np.arange(129) / 128
    np.testing.assert_allclose(c0 * 2.0 ** -p.table_frac, 4 / np.pi * np.arctan(x),
                               atol=2.0 ** -(p.table_frac + 1))
    assert int(d.max()).bit_length() == p.d_bits


def test_model_edge_results():
    p = ArctanParams()
    edges = edge_inputs(p)["a"]
    for code in (0, 1, -1, 1 << 14, -(1 << 14), (1 << 14) - 1, -(1 << 14) + 1,
                 -(1 << 15), (1 << 15) - 1, (1 << 14) + 1, -(1 << 14) - 1, 1 << 7, 127):
        assert code in edges
    out = arctan_model(p, {"a": edges})
    ref = arctan_reference(p, {"a": edges})
    assert np.abs(out["y"] * p.output_format.ulp - ref).max() < p.output_format.ulp


def test_model_rounding_ties_go_away_from_zero():
    """Inputs whose interpolated value is exactly half-way: up in magnitude, both signs."""
    p = ArctanParams()
    u = exhaustive_inputs(p)["a"]
    u = u[(u >= 0) & (u <= p.one)]
    c0, d = p.table
    T, R = p.t_bits, p.round_bits
    s = (c0[u >> T] << T) + d[u >> T] * (u & ((1 << T) - 1))
    ties = u[(s % (1 << R)) == 1 << (R - 1)]
    assert len(ties) > 10
    pos = arctan_model(p, {"a": ties})["y"]
    neg = arctan_model(p, {"a": -ties})["y"]
    want = (s[np.isin(u, ties)] >> R) + 1
    np.testing.assert_array_equal(pos, want)
    np.testing.assert_array_equal(neg, -want)


def test_model_rejects_out_of_range_input():
    with pytest.raises(ValueError, match="a has codes"):
        arctan_model(ArctanParams(), {"a": np.array([1 << 15])})
    with pytest.raises(ValueError, match="a has codes"):
        arctan_model(ArctanParams(frac=10), {"a": np.array([-(1 << 11) - 1])})


def test_random_inputs_cover_both_ranges():
    p = ArctanParams()
    a = random_inputs(p, np.random.default_rng(0), 10_000)["a"]
    inside = np.abs(a) <= p.one
    assert 0.85 < inside.mean() < 0.98
    assert a.min() >= p.input_format.min_code and a.max() <= p.input_format.max_code


@pytest.mark.parametrize("kwargs, message", [
    ({"frac": 5}, "frac must be in"),
    ({"frac": 17}, "frac must be in"),
    ({"frac": 14.0}, "frac must be an int"),
    ({"segment_bits": 1}, "segment_bits must be in"),
    ({"frac": 10, "segment_bits": 11}, "segment_bits must be in"),
    ({"segment_bits": True}, "segment_bits must be an int"),
    ({"guard_bits": -1}, "guard_bits must be in"),
    ({"guard_bits": 9}, "guard_bits must be in"),
    ({"guard_bits": "4"}, "guard_bits must be an int"),
    ({"frac": 16, "segment_bits": 2}, "DSP limit"),
])
def test_init_wrong_params(kwargs, message):
    with pytest.raises((ValueError, TypeError), match=message):
        ArctanRom(**kwargs)


def test_rtl_cycle_exact_random_and_edges():
    dut = ArctanRom()
    p = dut.params
    assert p == ArctanParams() and dut.latency == 5  # the component's defaults are the model's
    rng = np.random.default_rng(1)
    edges = edge_inputs(p)
    rand = random_inputs(p, rng, 10_000)
    inputs = {"a": np.concatenate([edges["a"], rand["a"]])}
    res = run_cycle_check(dut, inputs, arctan_model(p, inputs), seed=2)
    assert res.transfers_out == len(inputs["a"])
    assert res.stalled_cycles > 100


@pytest.mark.parametrize("kwargs", OTHER_PARAMS)
def test_rtl_cycle_exact_other_widths(kwargs):
    dut = ArctanRom(**kwargs)
    p = dut.params
    inputs = {"a": np.concatenate([edge_inputs(p)["a"],
                                   random_inputs(p, np.random.default_rng(3), 1000)["a"]])}
    run_cycle_check(dut, inputs, arctan_model(p, inputs), seed=4, p_valid=0.9, p_ready=0.5)


def test_rtl_cycle_exact_address_register():
    """The cube sampler's build (the table's address from registers, a clock more)."""
    dut = ArctanRom(address_register=True)
    p = dut.params
    assert dut.latency == 6
    rng = np.random.default_rng(6)
    inputs = {"a": np.concatenate([edge_inputs(p)["a"], random_inputs(p, rng, 10_000)["a"]])}
    res = run_cycle_check(dut, inputs, arctan_model(p, inputs), seed=7)
    assert res.transfers_out == len(inputs["a"])


@pytest.mark.long
@pytest.mark.parametrize("address_register", [False, True])
def test_rtl_exhaustive(address_register):
    """All 2^16 codes through the RTL at the default widths (about 30 s each)."""
    dut = ArctanRom(address_register=address_register)
    p = dut.params
    inputs = exhaustive_inputs(p)
    res = run_cycle_check(dut, inputs, arctan_model(p, inputs), seed=5,
                          p_valid=0.9, p_ready=0.9)
    assert res.transfers_out == 1 << 16
