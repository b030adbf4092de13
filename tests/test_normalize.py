# amaranth: UnusedElaboratable=no
# (components whose constructor raises are never elaborated, by design)
import numpy as np
import pytest
from amaranth.hdl import Module, Mux, Signal

from hdl.normalize import NORMALIZE_LATENCY, Normalizer, normalize_stages
from hdl.pipeline import StallPipeline
from model.normalize import (
    INPUT_FIELDS,
    NormalizeParams,
    accuracy,
    edge_inputs,
    length_value,
    normalize_internals,
    normalize_model,
    normalize_reference,
    random_inputs,
    rsqrt_table,
    small_grid,
)
from tb.amaranth_sim import run_cycle_check

#: The three uses in the lighting stage: N' (VECTOR), R mantissas, L = Lpos - P.
LIGHTING_USES = [{"width": 16, "out_frac": 16}, {"width": 18, "out_frac": 16},
                 {"width": 19, "out_frac": 16, "with_length": True}]


@pytest.fixture(scope="module")
def report():
    return accuracy()


def test_model_accuracy_default(report):
    """Target <= 1 ulp per component; measured 0.561 ulp over 1,053,842 vectors."""
    assert report["inputs"] == len(edge_inputs(NormalizeParams())["x"]) + 17 ** 3 + (1 << 20)
    assert report["max_err_ulp"] <= 0.57
    assert report["mean_err_ulp"] < 0.37
    assert report["within_half_ulp_share"] > 0.95
    assert report["length_max_rel_err"] < 2.0 ** -16
    assert report["rom_bits"] == 512 * (23 + 14)
    assert report["multiplier_count"] == 7
    assert report["formats"]["ux"] == "S1.14" and report["formats"]["x"] == "S1.14"


@pytest.mark.parametrize("kwargs", LIGHTING_USES)
def test_model_accuracy_lighting_uses(kwargs):
    """S1.16 unit vectors from 16-, 18- and 19-bit inputs: still within 1 ulp (0.76)."""
    r = accuracy(NormalizeParams(**kwargs), n=1 << 18)
    assert r["max_err_ulp"] < 0.8
    assert r["length_max_rel_err"] < 2.0 ** -16


def test_model_too_coarse_table_misses():
    """The error budget is the table's: 2^5 segments per octave exceed 1 ulp."""
    r = accuracy(NormalizeParams(index_bits=5), n=1 << 16)
    assert r["max_err_ulp"] > 1.0


def test_model_small_vectors_exhaustive():
    """Every vector in [-40, 40]^3 (531,441; few significant bits, every octave)."""
    p = NormalizeParams()
    inputs = small_grid(p, 40)
    out = normalize_model(p, inputs)
    u, _ = normalize_reference(p, inputs)
    got = np.stack([out[k] for k in ("ux", "uy", "uz")], axis=-1)
    assert np.abs(got - u * (1 << p.out_frac)).max() <= 0.57


def test_model_symmetry_and_scale():
    """u(-v) = -u(v) and u(2^j v) = u(v) bit for bit (the unit is scale-free)."""
    p = NormalizeParams()
    rng = np.random.default_rng(5)
    v = random_inputs(p, rng, 20_000)
    base = normalize_model(p, v)
    neg = normalize_model(p, {k: -np.maximum(c, -p.max_mag) for k, c in v.items()})
    for k in ("ux", "uy", "uz"):
        np.testing.assert_array_equal(neg[k], -base[k])
    small = {k: c >> 4 for k, c in v.items()}
    ok = np.all([(small[k] << 4) == v[k] for k in INPUT_FIELDS], axis=0)
    for j in range(1, 4):
        scaled = normalize_model(p, {k: c[ok] << j for k, c in small.items()})
        ref = normalize_model(p, {k: c[ok] for k, c in small.items()})
        for k in ("ux", "uy", "uz"):
            np.testing.assert_array_equal(scaled[k], ref[k])


def test_model_edges_and_flags():
    p = NormalizeParams(with_length=True)
    mn, mx = p.input_format.min_code, p.max_mag
    one = 1 << p.out_frac
    v = {"x": np.array([0, mx, -mx, mn, 1, 0, 3]), "y": np.array([0, 0, 0, 0, 0, -5, 4]),
         "z": np.array([0, 0, 0, 0, 0, 0, 0])}
    out = normalize_model(p, v)
    assert out["zero"].tolist() == [1, 0, 0, 0, 0, 0, 0]
    assert out["clamped"].tolist() == [0, 0, 0, 1, 0, 0, 0]
    assert out["ux"].tolist()[:5] == [0, one, -one, -one, one]
    assert out["uy"][5] == -one
    assert (out["ux"][6], out["uy"][6]) == (round(0.6 * one), round(0.8 * one))
    assert out["len_mant"][0] == 0 and out["len_exp"][0] == 0
    np.testing.assert_allclose(length_value(out)[1:], [mx, mx, mx, 1, 5, 5], rtol=2.0 ** -16)


def test_model_output_ranges():
    """|u_i| <= 1 + 1 ulp; the rsqrt code stays in [2^17, 2^18); length mantissa in
    [2^17, 2^18) for every non-zero vector."""
    for kwargs in [{}, *LIGHTING_USES]:
        p = NormalizeParams(**{**kwargs, "with_length": True})
        rng = np.random.default_rng(11)
        v = {k: np.concatenate([a, b]) for (k, a), b in zip(
            random_inputs(p, rng, 100_000).items(), edge_inputs(p).values(), strict=True)}
        out = normalize_model(p, v)
        it = normalize_internals(p, v)
        live = it["zero"] == 0
        for k in ("ux", "uy", "uz"):
            assert np.abs(out[k]).max() <= (1 << p.out_frac) + 1
        assert it["y"][live].min() >= 1 << 17 and it["y"].max() < 1 << 18
        assert out["len_mant"][live].min() >= 1 << 17
        assert out["len_mant"].max() < 1 << 18
        assert it["m1c"][live].min() >= 1 << 17


@pytest.mark.parametrize("kwargs", [{}, {"index_bits": 5}, {"width": 19, "out_frac": 16}])
def test_table(kwargs):
    """Continuous, decreasing nodes per octave; the end of the [1, 2) octave meets the
    start of the [2, 4) one (both near 1/sqrt(2)) up to their minimax offsets."""
    p = NormalizeParams(**kwargs)
    c0, c1 = rsqrt_table(p)
    n = 1 << p.index_bits
    assert len(c0) == 2 * n and np.all(c1 > 0)
    for o in (0, 1):
        c0o, c1o = c0[o * n:(o + 1) * n], c1[o * n:(o + 1) * n]
        np.testing.assert_array_equal(c0o[1:], c0o[:-1] - c1o[:-1])
    seam = c0[n - 1] - c1[n - 1]
    assert abs(seam - c0[n]) < 1 << (p.table_frac - 2 * p.index_bits)
    assert c0[0] - (1 << (p.guard_bits - 1)) <= 1 << p.table_frac
    assert c0.max() < 1 << p.c0_bits and c1.max() < 1 << p.c1_bits


def test_model_rejects_out_of_range_input():
    with pytest.raises(ValueError, match="y has codes"):
        normalize_model(NormalizeParams(), {"x": np.array([0]), "y": np.array([1 << 15]),
                                            "z": np.array([0])})


@pytest.mark.parametrize("kwargs, message", [
    ({"width": 3}, "width must be in"),
    ({"width": 20}, "width must be in"),
    ({"width": 16.0}, "width must be an int"),
    ({"out_frac": 3}, "out_frac must be in"),
    ({"out_frac": 17}, "out_frac must be in"),
    ({"index_bits": 1}, "index_bits must be in"),
    ({"index_bits": 11}, "index_bits must be in"),
    ({"width": 4, "index_bits": 7}, "index_bits must be in"),
    ({"guard_bits": 0}, "guard_bits must be in"),
    ({"guard_bits": 9}, "guard_bits must be in"),
    ({"with_length": 1}, "with_length must be a bool"),
    ({"index_bits": 2}, "DSP limit"),
])
def test_init_wrong_params(kwargs, message):
    with pytest.raises((ValueError, TypeError), match=message):
        Normalizer(**kwargs)


def test_stages_reject_wrong_widths():
    m = Module()
    p = NormalizeParams()

    class _S:
        def __init__(self):
            self.valid, self.ready = Signal(), Signal()

    pipe = StallPipeline(m, _S(), _S(), NORMALIZE_LATENCY)
    with pytest.raises(ValueError, match="three 16-bit components"):
        normalize_stages(m, pipe, [Signal(16), Signal(16), Signal(15)], p)


    with pytest.raises(ValueError, match="magnitudes is"):
        normalize_stages(m, pipe, [Signal(16)] * 3, p, magnitudes=([Signal(15)] * 3, []))


class _FromMagnitudes(Normalizer):
    """The normaliser given (|v_i|, v_i < 0) in place of v, as the lighting stage gives
    its L (``normalize_stages(magnitudes=...)``)."""

    def _stages(self, m, pipe):
        v = [self.i.payload[k].as_signed() for k in INPUT_FIELDS]
        mags = [Mux(c < 0, -c, c)[:self.params.mag_bits] for c in v]
        return normalize_stages(m, pipe, None, self.params, magnitudes=(mags, [c < 0 for c in v]))


def test_rtl_from_magnitudes_cycle_exact():
    """Given magnitudes and signs, the same results as from v (v's most negative code
    left out: the caller guarantees |v_i| fits, and ``clamped`` is then 0)."""
    dut = _FromMagnitudes(**LIGHTING_USES[2])
    p = dut.params
    inputs = _inputs(p, 1500, 5)
    keep = np.all([inputs[k] != p.input_format.min_code for k in INPUT_FIELDS], axis=0)
    inputs = {k: v[keep] for k, v in inputs.items()}
    want = normalize_model(p, inputs)
    assert not want["clamped"].any()
    res = run_cycle_check(dut, inputs, want, seed=6, p_valid=0.9, p_ready=0.6)
    assert res.transfers_out == len(inputs["x"])


def _inputs(p, n, seed):
    edges = edge_inputs(p)
    rnd = random_inputs(p, np.random.default_rng(seed), n)
    return {k: np.concatenate([edges[k], rnd[k]]) for k in INPUT_FIELDS}


def test_rtl_cycle_exact_random_and_edges():
    dut = Normalizer()
    p = dut.params
    inputs = _inputs(p, 10_000, 1)
    res = run_cycle_check(dut, inputs, normalize_model(p, inputs), seed=2)
    assert res.transfers_out == len(inputs["x"])
    assert res.stalled_cycles > 100


@pytest.mark.parametrize("kwargs", [LIGHTING_USES[2],
                                    {"width": 6, "out_frac": 5, "index_bits": 4}])
def test_rtl_cycle_exact_other_widths(kwargs):
    dut = Normalizer(**kwargs)
    p = dut.params
    inputs = _inputs(p, 1500, 3)
    run_cycle_check(dut, inputs, normalize_model(p, inputs), seed=4, p_valid=0.9, p_ready=0.5)
