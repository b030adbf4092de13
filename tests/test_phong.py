# amaranth: UnusedElaboratable=no
# (the constructor and port tests build components they never simulate)
import numpy as np
import pytest
from amaranth.hdl import Module, Signal

from hdl.phong import PHONG_LATENCY, DirectPhong, phong_stages
from hdl.pipeline import StallPipeline
from model.phong import (
    PhongParams,
    accuracy,
    edge_inputs,
    exhaustive_inputs,
    exp_table,
    l_code,
    log_table,
    lyon,
    phong_model,
    phong_reference,
    random_inputs,
    schlick,
)
from tb.amaranth_sim import run_cycle_check

#: Non-default widths the model and the RTL are also checked at: narrow everything;
#: and the widest x and y with 2**9 log segments and fewer n fraction bits.
OTHER_PARAMS = [
    {"x_frac": 12, "n_frac": 2, "y_frac": 12, "l_frac": 18, "log_index_bits": 7,
     "exp_index_bits": 6},
    {"x_frac": 16, "n_frac": 3, "y_frac": 16, "log_index_bits": 9, "log_guard_bits": 4},
]


@pytest.fixture(scope="module")
def report():
    """The full sweep, every x code in [0, 1] for every n code in [0, 128], once."""
    return accuracy()


def test_model_every_x_every_n(report):
    """Target 2^-10; measured 1.643 ulp of 2^-15 (5.0e-5), budget 1.85 ulp."""
    assert report["inputs"] == ((1 << 15) + 1) * (128 * 16 + 1)
    assert report["max_abs_err"] <= 2.0 ** -10
    assert report["max_err_ulp"] <= 1.65
    assert report["max_abs_err"] == pytest.approx(report["max_err_ulp"] * 2.0 ** -15)
    assert report["mean_err_ulp"] < 0.075
    assert report["correctly_rounded_share"] > 0.99
    assert report["monotonic_x_max_violation"] == 0
    assert report["monotonic_n_max_violation"] == 0
    assert report["rom_bits"] == 256 * (26 + 18) + 256 * (21 + 12)
    assert [m.split()[0] for m in report["multipliers"]] == ["18x6", "12x13", "12x13", "12x18"]
    assert report["formats"] == {"x": "UQ1.15", "n": "UQ8.4", "y": "UQ1.15",
                                 "clamped": "unsigned 1-bit"}


def test_model_worst_input_is_where_the_error_is(report):
    p = PhongParams()
    inputs = {k: np.array([v]) for k, v in report["worst_input"].items()}
    y = phong_model(p, inputs)["y"] * p.y_format.ulp
    assert abs(y[0] - phong_reference(p, inputs)[0]) == pytest.approx(report["max_abs_err"])
    # where the budget says: x just below 1, n large
    assert inputs["x"][0] > 0.99 * p.x_one and inputs["n"][0] > 100 * 16


def test_comparison_schlick_and_lyon(report):
    """ANCHORS.md: Schlick 0.090 / 0.179 / 0.199 / 0.202 at n = 2 / 10 / 50 / 128, Lyon
    (g = 8) 0.02-0.03 at large n; DirectPhong is thousands of times closer."""
    cmp = report["comparison"]
    assert set(cmp) == {"directphong", "schlick", "lyon_g8"}
    for ref, got in zip([0.090, 0.179, 0.199, 0.202],
                        cmp["schlick"]["max_abs_err_per_n"].values(), strict=True):
        assert got == pytest.approx(ref, abs=0.0015)
    assert list(cmp["schlick"]["max_abs_err_per_n"]) == ["2", "10", "50", "128"]
    assert 0.02 <= cmp["lyon_g8"]["max_abs_err_per_n"]["50"] <= 0.035
    assert 0.02 <= cmp["lyon_g8"]["max_abs_err_per_n"]["128"] <= 0.035
    assert cmp["directphong"]["max_abs_err"] == report["max_abs_err"]
    for name in ("schlick", "lyon_g8"):
        assert cmp[name]["max_abs_err"] > 1000 * report["max_abs_err"]
        assert cmp[name]["mean_abs_err"] > 1000 * report["mean_abs_err"]
    assert max(cmp["directphong"]["max_abs_err_per_n"].values()) <= report["max_abs_err"]


def test_comparison_functions():
    assert schlick(np.array([0.0, 0.5, 1.0]), 0.0).tolist() == [1.0, 1.0, 1.0]
    assert schlick(0.5, 1.0) == 0.5 and schlick(0.0, 3.0) == 0.0 and schlick(1.0, 128) == 1.0
    assert lyon(1.0, 128) == 1.0 and lyon(0.0, 0.0) == 1.0 and lyon(0.5, 16) == 0.0
    assert lyon(0.75, 2) == pytest.approx(0.9375 ** 8)


@pytest.mark.parametrize("kwargs", OTHER_PARAMS[:1])
def test_model_every_x_every_n_other_widths(kwargs):
    p = PhongParams(**kwargs)
    r = accuracy(p)
    assert r["inputs"] == (p.x_one + 1) * (p.n_max + 1)
    assert r["max_abs_err"] <= 2.0 ** -10
    assert r["max_err_ulp"] < 2.0
    assert r["monotonic_x_max_violation"] == 0 and r["monotonic_n_max_violation"] == 0


def test_model_too_few_segments_misses():
    """The error is the log table's: with 2^5 segments it is far over 2 ulp."""
    p = PhongParams(log_index_bits=5, l_frac=20, log_guard_bits=2)
    x = np.arange(p.x_one - 2048, p.x_one + 1)
    err = np.abs(phong_model(p, {"x": x, "n": p.n_max})["y"] * p.y_format.ulp
                 - phong_reference(p, {"x": x, "n": p.n_max}))
    assert err.max() > 10 * p.y_format.ulp


@pytest.mark.parametrize("kwargs", [{}, *OTHER_PARAMS])
def test_l_every_x(kwargs):
    """L = -log2(x) over every x code in (0, 1): within the table's bound, positive,
    strictly decreasing (across binades too), exact powers of two up to the offset."""
    p = PhongParams(**kwargs)
    x = np.arange(1, p.x_one)
    L = l_code(p, x)
    err = np.abs(L * 2.0 ** -p.l_frac + np.log2(x * p.x_format.ulp))
    h = 2.0 ** -p.log_index_bits
    bound = h * h / (8 * np.log(2)) / 2 + 2.0 ** -(p.l_frac + 1) + 2.0 ** -p.log_table_frac
    assert err.max() <= bound
    assert L.min() > 0 and np.all(np.diff(L) < 0)
    assert L.max() < 1 << p.l_width
    if not kwargs:
        assert err.max() < 1.5e-6
        top = x >= p.x_one - (p.x_one >> 9)  # the last segment of the log table
        assert err[top].max() < 4.5e-7


@pytest.mark.parametrize("kwargs", [{}, *OTHER_PARAMS])
def test_tables(kwargs):
    """Continuous piecewise-linear tables: nodes decreasing, exact ends of 2^-f."""
    p = PhongParams(**kwargs)
    c0, c1 = log_table(p)
    d0, d1 = exp_table(p)
    assert len(c0) == 1 << p.log_index_bits and len(d0) == 1 << p.exp_index_bits
    assert np.all(c1 > 0) and np.array_equal(c0[1:], c0[:-1] - c1[:-1])
    assert d0[0] == 1 << p.exp_table_frac
    assert d0[-1] - d1[-1] == 1 << (p.exp_table_frac - 1)
    assert np.all(d1 > 0) and np.array_equal(d0[1:], d0[:-1] - d1[:-1])
    assert c0.max() < 1 << p.c0_bits and c1.max() < 1 << p.c1_bits
    assert d0.max() < 1 << p.d0_bits and d1.max() < 1 << p.d1_bits
    assert p.rom_bits == len(c0) * (p.c0_bits + p.c1_bits) + len(d0) * (p.d0_bits + p.d1_bits)
    assert all(int(s.split("x")[1].split()[0]) <= 18 and int(s.split("x")[0]) <= 18
               for s in p.multipliers)


@pytest.mark.parametrize("kwargs", [{}, *OTHER_PARAMS])
def test_model_special_cases(kwargs):
    p = PhongParams(**kwargs)
    all_x = np.arange(1 << p.x_format.width)
    all_n = np.arange(1 << p.n_width)
    one, top = p.y_one, (1 << p.x_format.width) - 1
    # n = 0: 1.0 for every x, 0 and out-of-range codes included (0^0 = 1)
    out = phong_model(p, {"x": all_x, "n": 0})
    assert np.all(out["y"] == one)
    assert np.array_equal(out["clamped"], (all_x > p.x_one).astype(int))
    # x = 0, n > 0: 0
    out = phong_model(p, {"x": 0, "n": all_n})
    assert out["y"][0] == one and np.all(out["y"][1:] == 0)
    assert np.array_equal(out["clamped"], (all_n > p.n_max).astype(int))
    # x = 1.0 and beyond: 1.0 for every n
    for x in (p.x_one, p.x_one + 1, top):
        out = phong_model(p, {"x": x, "n": all_n})
        assert np.all(out["y"] == one)
        assert np.array_equal(out["clamped"], ((x > p.x_one) | (all_n > p.n_max)).astype(int))
    # x = 1 ulp: 2^-X n, far below half an output ulp for n >= 1
    assert phong_model(p, {"x": 1, "n": 1 << p.n_frac})["y"] == (p.x_frac == p.y_frac)


@pytest.mark.parametrize("kwargs", [{}, *OTHER_PARAMS])
def test_model_saturation_is_the_saturated_result(kwargs):
    p = PhongParams(**kwargs)
    inputs = edge_inputs(p)
    rand = random_inputs(p, np.random.default_rng(5), 20_000)
    inputs = {k: np.concatenate([inputs[k], rand[k]]) for k in inputs}
    out = phong_model(p, inputs)
    sat = {"x": np.minimum(inputs["x"], p.x_one), "n": np.minimum(inputs["n"], p.n_max)}
    ref = phong_model(p, sat)
    assert np.array_equal(out["y"], ref["y"]) and not ref["clamped"].any()
    assert np.array_equal(out["clamped"].astype(bool),
                          (inputs["x"] > p.x_one) | (inputs["n"] > p.n_max))
    assert out["clamped"].any() and not out["clamped"].all()
    assert out["y"].min() >= 0 and out["y"].max() <= p.y_one
    err = np.abs(out["y"] * p.y_format.ulp - phong_reference(p, inputs))
    assert err.max() < 2 * p.y_format.ulp


def test_model_n_one_is_identity():
    """x^1 = x exactly at every code (X = Y): the pre-rounding error stays below 1/2 ulp."""
    p = PhongParams()
    x = np.arange(p.x_one + 1)
    assert np.array_equal(phong_model(p, {"x": x, "n": 1 << p.n_frac})["y"], x)


def test_model_exact_powers_of_a_half():
    """(1/2)^k for integer k: exact while 2^-k is an output code, then 0 beyond 2^-16."""
    p = PhongParams()
    k = np.arange(0, 129)
    y = phong_model(p, {"x": p.x_one >> 1, "n": k << p.n_frac})["y"]
    assert np.array_equal(y[:16], 1 << (15 - k[:16]))
    assert np.all(y[17:] == 0)


def test_model_monotonic_strided_grid():
    """The full sweep in accuracy() finds no violation; this checks the same properties
    directly, on every x for every 7th n, and on every n for every 13th x."""
    p = PhongParams()
    x = np.arange(p.x_one + 1)
    y = phong_model(p, {"x": x[None, :], "n": np.arange(0, p.n_max + 1, 7)[:, None]})["y"]
    assert np.all(np.diff(y, axis=1) >= 0)
    assert np.all(np.diff(y[:, :-1], axis=0) <= 0)
    n = np.arange(p.n_max + 1)
    y = phong_model(p, {"x": x[None, :-1:13], "n": n[:, None]})["y"]
    assert np.all(np.diff(y, axis=0) <= 0) and np.all(np.diff(y, axis=1) >= 0)


def test_model_rejects_out_of_range_input():
    p = PhongParams()
    with pytest.raises(ValueError, match="x has codes"):
        phong_model(p, {"x": np.array([1 << 16]), "n": np.array([0])})
    with pytest.raises(ValueError, match="n has codes"):
        phong_model(p, {"x": np.array([0]), "n": np.array([-1])})


def test_inputs_helpers():
    p = PhongParams()
    e = edge_inputs(p)
    assert {0, 1, p.x_one - 1, p.x_one, p.x_one + 1, (1 << 16) - 1} <= set(e["x"].tolist())
    assert {0, 1, 16, 2047, 2048, 2049, 4095} <= set(e["n"].tolist())
    assert len(e["x"]) == len(set(zip(e["x"].tolist(), e["n"].tolist(), strict=True)))
    r = random_inputs(p, np.random.default_rng(0), 10_000)
    assert r["x"].max() < 1 << 16 and r["n"].max() < 1 << 12
    assert 0.02 < ((r["x"] > p.x_one) | (r["n"] > p.n_max)).mean() < 0.15
    assert (r["x"] > p.x_one - 512).mean() > 0.1  # near 1, where the error is
    ex = exhaustive_inputs(p)
    assert len(ex["x"]) == 7 << 16 and set(ex["n"].tolist()) == {1, 16, 32, 160, 800, 2047, 2048}


@pytest.mark.parametrize("kwargs, message", [
    ({"x_frac": 3}, "x_frac must be in"),
    ({"x_frac": 15.0}, "x_frac must be an int"),
    ({"n_frac": 9}, "n_frac must be in"),
    ({"y_frac": 17}, "y_frac must be in"),
    ({"y_frac": True}, "y_frac must be an int"),
    ({"l_frac": 7}, "l_frac must be in"),
    ({"l_frac": 29}, "l_frac must be in"),
    ({"log_index_bits": 14}, "log_index_bits must be in"),
    ({"log_index_bits": "8"}, "log_index_bits must be an int"),
    ({"exp_index_bits": 1}, "exp_index_bits must be in"),
    ({"exp_index_bits": 13}, "exp_index_bits must be in"),
    ({"log_guard_bits": 0}, "log_guard_bits must be in"),
    ({"exp_guard_bits": 9}, "exp_guard_bits must be in"),
    ({"log_guard_bits": 4}, "log2 multiplier would be 19x6 bits"),
    ({"n_frac": 8}, "2\\^-f multiplier would be 12x22 bits"),
    ({"exp_index_bits": 7}, "2\\^-f multiplier would be 13x19 bits"),
    ({"log_index_bits": 4, "l_frac": 20, "log_guard_bits": 1}, "too coarse for x_frac = 15"),
])
def test_init_wrong_params(kwargs, message):
    with pytest.raises((ValueError, TypeError), match=message):
        DirectPhong(**kwargs)


def test_stages_wrong_widths():
    p = PhongParams()
    m = Module()
    dut = DirectPhong()
    pipe = StallPipeline(m, dut.i, dut.o, PHONG_LATENCY)
    with pytest.raises(ValueError, match="built for 16, 12"):
        phong_stages(m, pipe, Signal(15), Signal(12), p)


def test_rtl_ports_and_latency():
    dut = DirectPhong()
    assert dut.latency == PHONG_LATENCY == 13
    assert dut.i.payload.shape().size == 16 + 12
    assert dut.o.payload.shape().size == 16 + 1
    assert DirectPhong(**OTHER_PARAMS[0]).i.payload.shape().size == 13 + 10


def test_rtl_cycle_exact_random_and_edges():
    dut = DirectPhong()
    p = dut.params
    edges = edge_inputs(p)
    rand = random_inputs(p, np.random.default_rng(1), 10_000)
    inputs = {k: np.concatenate([edges[k], rand[k]]) for k in edges}
    res = run_cycle_check(dut, inputs, phong_model(p, inputs), seed=2)
    assert res.transfers_out == len(inputs["x"]) > 10_000
    assert res.stalled_cycles > 100


@pytest.mark.parametrize("kwargs", OTHER_PARAMS)
def test_rtl_cycle_exact_other_widths(kwargs):
    dut = DirectPhong(**kwargs)
    p = dut.params
    edges = edge_inputs(p)
    rand = random_inputs(p, np.random.default_rng(3), 1500)
    inputs = {k: np.concatenate([edges[k], rand[k]]) for k in edges}
    run_cycle_check(dut, inputs, phong_model(p, inputs), seed=4, p_valid=0.9, p_ready=0.5)


@pytest.mark.long
@pytest.mark.parametrize("n_code", [1, 16, 800, 2048])
def test_rtl_exhaustive_x(n_code):
    """Every x code (2^16, in range and beyond) at one n: 1/16, 1, 50, 128."""
    dut = DirectPhong()
    p = dut.params
    inputs = exhaustive_inputs(p, [n_code])
    res = run_cycle_check(dut, inputs, phong_model(p, inputs), seed=n_code,
                          p_valid=0.95, p_ready=0.95)
    assert res.transfers_out == 1 << 16
