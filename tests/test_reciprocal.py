# amaranth: UnusedElaboratable=no
# (components whose constructor raises are never elaborated, by design)
import numpy as np
import pytest

from hdl.reciprocal import Reciprocal
from model.reciprocal import (
    ReciprocalParams,
    accuracy,
    edge_inputs,
    exhaustive_mantissas,
    random_inputs,
    reciprocal_model,
    reciprocal_value,
)
from tb.amaranth_sim import run_cycle_check


def test_model_exhaustive_faithful():
    """Every mantissa: faithful (< 1 ulp), relative error <= 2^-17."""
    report = accuracy()
    assert report["inputs"] == 1 << 23
    assert report["max_err_ulp"] < 1.0
    assert report["max_rel_err"] <= 2.0 ** -17
    assert report["correctly_rounded_share"] > 0.9


def test_model_every_binade_matches_mantissa():
    """Q * 2^-k has the same mantissa as Q and a shift k smaller."""
    p = ReciprocalParams()
    q = exhaustive_mantissas(p)["q"][::997]
    top = reciprocal_model(p, {"q": q})
    for k in range(1, p.width - 1):
        qk = q >> k
        keep = (qk << k) == q
        out = reciprocal_model(p, {"q": qk[keep]})
        np.testing.assert_array_equal(out["mant"], top["mant"][keep])
        np.testing.assert_array_equal(out["shift"], top["shift"][keep] - k)


def test_model_output_ranges_and_zero():
    p = ReciprocalParams()
    out = reciprocal_model(p, exhaustive_mantissas(p))
    assert out["mant"].min() >= 1 << p.out_frac
    assert out["mant"].max() < 1 << (p.out_frac + 1)
    z = reciprocal_model(p, {"q": np.array([0, 1])})
    assert z["zero"].tolist() == [1, 0]
    assert z["mant"][0] == (1 << (p.out_frac + 1)) - 1 and z["shift"][0] == 0
    assert reciprocal_value(p, z)[0] > reciprocal_value(p, z)[1] == 1.0


def test_model_rejects_out_of_range_input():
    with pytest.raises(ValueError, match="q has codes"):
        reciprocal_model(ReciprocalParams(), {"q": np.array([1 << 24])})


@pytest.mark.parametrize("kwargs, message", [
    ({"width": 1}, "width must be in"),
    ({"width": 24.0}, "width must be an int"),
    ({"out_frac": 18}, "out_frac must be in"),
    ({"index_bits": 24}, "index_bits must be in"),
    ({"guard_bits": 1}, "guard_bits must be in"),
    ({"width": 32, "index_bits": 4}, "DSP limit"),
    ({"index_bits": 13}, "reciprocal table does not fit"),
])
def test_init_wrong_params(kwargs, message):
    with pytest.raises((ValueError, TypeError), match=message):
        Reciprocal(**kwargs)


def test_rtl_cycle_exact_random_and_edges():
    dut = Reciprocal()
    p = dut.params
    rng = np.random.default_rng(1)
    edges = edge_inputs(p)
    rand = random_inputs(p, rng, 10_000)
    inputs = {"q": np.concatenate([edges["q"], rand["q"]])}
    res = run_cycle_check(dut, inputs, reciprocal_model(p, inputs), seed=2)
    assert res.transfers_out == len(inputs["q"])
    assert res.stalled_cycles > 100


@pytest.mark.parametrize("kwargs", [{"width": 16, "out_frac": 12, "index_bits": 6},
                                    {"width": 18, "guard_bits": 3}])
def test_rtl_cycle_exact_other_widths(kwargs):
    dut = Reciprocal(**kwargs)
    p = dut.params
    inputs = {"q": np.concatenate([edge_inputs(p)["q"],
                                   random_inputs(p, np.random.default_rng(3), 1500)["q"]])}
    run_cycle_check(dut, inputs, reciprocal_model(p, inputs), seed=4, p_valid=0.9, p_ready=0.5)
