# amaranth: UnusedElaboratable=no
# (components whose constructor raises are never elaborated, by design)
import json

import numpy as np
import pytest
from amaranth.hdl import Module
from amaranth.lib import stream, wiring
from amaranth.lib.wiring import In, Out

from hdl.perspective import PERSPECTIVE_LATENCY, Perspective
from model.formats import PLANE_ACC_BITS, PLANE_FRAG_BITS, round_shift
from model.perspective import (
    AQ_BITS,
    ATTR_PLANES,
    OUTPUT_FIELDS,
    PerspectiveParams,
    accuracy,
    edge_inputs,
    perspective_model,
    perspective_reference,
    perspective_state,
    random_inputs,
    sweep_scenes,
    unit_accuracy,
)
from model.rasterizer import PLANE_ATTRIBUTE, PLANE_FORMAT, RasterizerParams, rasterize
from model.scene import ATTRIBUTES
from model.setup import setup_frame
from tb.amaranth_sim import run_cycle_check

P = PerspectiveParams()
HOMOGENEOUS = dict.fromkeys(ATTRIBUTES, 1)
LINEAR = dict.fromkeys(ATTRIBUTES, 0)
MIXED = {"texcoord": 1, "bumpcoord": 0, "normal": 1, "eye": 0, "light": 1, "color": 0,
         "depth": 0}


class WithState(wiring.Component):
    """The unit with its per-frame state tied to constants, for run_cycle_check."""

    def __init__(self, dut, state):
        self.dut, self.state_values, self.latency = dut, state, dut.latency
        super().__init__({"i": In(stream.Signature(dut.input_layout)),
                          "o": Out(stream.Signature(dut.output_layout))})

    def elaborate(self, platform):
        m = Module()
        m.submodules.dut = dut = self.dut
        wiring.connect(m, wiring.flipped(self.i), dut.i)
        wiring.connect(m, dut.o, wiring.flipped(self.o))
        m.d.comb += [dut.state[k].eq(v) for k, v in self.state_values.items()]
        return m


def concat(*dicts):
    return {k: np.concatenate([d[k] for d in dicts]) for k in dicts[0]}


def scene_fragments(n_scenes=2, seed=21, p=P):
    """Real fragments: random sweep scenes through setup and the rasterizer model."""
    rp = RasterizerParams(acc_bits=min(48, p.frag_bits + PLANE_ACC_BITS - PLANE_FRAG_BITS),
                          frag_bits=p.frag_bits)
    out = []
    for sc in sweep_scenes(np.random.default_rng(seed), n_scenes, 48, 36):
        fs = setup_frame(sc, rp)
        out.append(rasterize(rp, fs.records, fs.state)[0])
    return concat(*out)


# (a) accuracy


def test_accuracy_end_to_end_sweep():
    """WC fields against the exact perspective-correct value from the setup's float64
    data, near/far up to 2^16: 18-bit formats <= 1.6 ulp, VECTOR <= 0.8, COLOR <= 0.6;
    homogeneous depth (a w-buffer) <= 256 DEPTH ulps (2^-16); every field in linear
    mode <= 0.5 ulp + the plane's 2^-9; the shared shift matters (without it > 100)."""
    r = accuracy()
    json.dumps(r)
    assert r["inputs"] > 100_000 and "65536" in r["domain"]
    by = r["max_err_ulp_by_field"]
    for pl in ATTR_PLANES:
        fmt = PLANE_FORMAT[pl]
        limit = {18: 1.6, 16: 0.8, 12: 0.6, 24: 256}[fmt.width]
        assert by[pl] <= limit, pl
        assert r["linear_mode"]["max_err_ulp_by_field"][pl] <= 0.51, pl
    assert r["max_err_ulp"] <= 1.6
    assert r["max_err_ulp_without_shared_shift"] > 100
    assert r["clamped_fragments"] == 0


def test_unit_against_exact_division():
    """The unit alone, on random codes (every lz), against exact a / q: within the
    documented bounds (about 2 ulps for 18-bit formats, 1 for VECTOR)."""
    errs = unit_accuracy(P, 100_000)
    for pl, e in errs.items():
        assert e <= {18: 2.0, 16: 1.0, 12: 0.6, 24: 192}[PLANE_FORMAT[pl].width], pl


# (b) properties


def test_common_power_of_two_scale_cancels():
    """q and every plane times 2^k give the same result, bit for bit: the shared
    normalising shift makes the far plane as precise as the near plane."""
    rng = np.random.default_rng(3)
    base = random_inputs(P, rng, 5000)
    small = {k: (v >> 12 if k == "q" or k in ATTR_PLANES else v) for k, v in base.items()}
    small = {**small, "q": np.maximum(small["q"], 1)}
    ref = perspective_model(P, small)
    for k in (1, 5, 11):
        scaled = {kk: (v << k if kk == "q" or kk in ATTR_PLANES else v)
                  for kk, v in small.items()}
        out = perspective_model(P, scaled)
        for pl in ATTR_PLANES:
            np.testing.assert_array_equal(out[pl], ref[pl])


def test_symmetry_and_flags():
    rng = np.random.default_rng(4)
    ins = random_inputs(P, rng, 5000)
    neg = {k: (-v if k in ATTR_PLANES else v) for k, v in ins.items()}
    a, b = perspective_model(P, ins), perspective_model(P, neg)
    for pl in ATTR_PLANES:
        fmt = PLANE_FORMAT[pl]
        ok = (np.abs(a[pl]) < fmt.max_code) & (a["persp_clamped"] == 0)
        if fmt.signed:
            np.testing.assert_array_equal(a[pl][ok], -b[pl][ok])
    # q <= 0: every homogeneous plane 0, flagged
    z = {k: v[:5].copy() for k, v in ins.items()}
    z["q"] = np.array([0, -1, -5, 0, -(1 << (P.frag_bits - 1))])
    out = perspective_model(P, z)
    assert out["persp_clamped"].all()
    for pl in ATTR_PLANES:
        np.testing.assert_array_equal(out[pl], 0)
    # |plane| > q is clamped to +-q (V_norm = +-1) and flagged
    c = {k: v[:3].copy() for k, v in ins.items()}
    c["q"] = np.array([1000, 1 << 20, 77])
    for pl in ATTR_PLANES:
        c[pl] = np.array([5000, -(1 << 21), 78])
    out = perspective_model(P, c)
    assert out["persp_clamped"].all()
    assert out["u"].tolist() == [(1 << 17) - 1, -(1 << 17), (1 << 17) - 1]
    assert out["depth"].tolist() == [(1 << 24) - 1, 0, (1 << 24) - 1]


def test_exact_values_and_linear_mode():
    """V_norm = 1/4 with q a power of two (exact reciprocal) comes out exact; with
    another q within the reciprocal's 2^-17; linear mode is one rounding."""
    m = P.mag_bits
    q = np.array([1 << (m - 1), 1 << 20, 1 << 3, 3 << (m - 9), 12344])
    ins = {"x": np.zeros(5, int), "y": np.zeros(5, int), "q": q}
    for pl in ATTR_PLANES:
        ins[pl] = q // 4
    for a in ("a00", "a10", "a20", "a01", "a11", "a21", "material"):
        ins[a] = np.zeros(5, int)
    out = perspective_model(P, ins)
    for pl in ATTR_PLANES:
        fmt = PLANE_FORMAT[pl]
        quarter = 1 << (fmt.width - fmt.signed - 2)
        assert (out[pl][:3] == quarter).all(), pl
        assert (np.abs(out[pl][3:] - quarter) <= 0.5 + quarter * 2.0 ** -17).all(), pl
    lin = perspective_model(P, ins, LINEAR)
    for pl in ATTR_PLANES:
        fmt = PLANE_FORMAT[pl]
        want = np.clip(round_shift(q // 4, P.frag_bits - 2 - (fmt.width - fmt.signed)),
                       fmt.min_code, fmt.max_code)
        np.testing.assert_array_equal(lin[pl], want)


def test_state_selects_mode_per_attribute():
    ins = random_inputs(P, np.random.default_rng(6), 2000)
    hom, lin = perspective_model(P, ins, HOMOGENEOUS), perspective_model(P, ins, LINEAR)
    mixed = perspective_model(P, ins, MIXED)
    for pl in ATTR_PLANES:
        want = hom if MIXED[PLANE_ATTRIBUTE[pl]] else lin
        np.testing.assert_array_equal(mixed[pl], want[pl])
    ref = perspective_reference(P, ins, MIXED)
    assert set(ref) == set(ATTR_PLANES)


def test_state_from_scene_and_validation():
    sc = sweep_scenes(np.random.default_rng(0), 1)[0]
    sc.interpolation = {**dict.fromkeys(ATTRIBUTES, "homogeneous"), "depth": "linear"}
    assert perspective_state(sc) == {**HOMOGENEOUS, "depth": 0}
    ins = edge_inputs(P)
    with pytest.raises(ValueError, match="lacks attribute 'depth'"):
        perspective_model(P, ins, {k: 1 for k in ATTRIBUTES if k != "depth"})
    with pytest.raises(ValueError, match="must be 0 \\(linear\\) or 1"):
        perspective_model(P, ins, {**HOMOGENEOUS, "eye": 2})
    with pytest.raises(ValueError, match="q has codes"):
        perspective_model(P, {**ins, "q": ins["q"] + (1 << P.frag_bits)})


def test_outputs_in_format_and_pass_through():
    ins = concat(edge_inputs(P), random_inputs(P, np.random.default_rng(8), 3000))
    out = perspective_model(P, ins)
    assert tuple(out) == OUTPUT_FIELDS
    for k, fmt in P.output_formats.items():
        fmt.check_codes(out[k], k)
    for k in ("x", "y", "a00", "a21", "material"):
        np.testing.assert_array_equal(out[k], ins[k])


# (c) parameter validation


@pytest.mark.parametrize("kwargs, message", [
    ({"frag_bits": 25}, "frag_bits must be in"),
    ({"frag_bits": 49}, "frag_bits must be in"),
    ({"frag_bits": 40.0}, "frag_bits must be an int"),
    ({"pixel_bits": 14}, "pixel_bits must be in"),
    ({"matrix_bits": 19}, "matrix_bits must be in"),
    ({"material_bits": 9}, "material_bits must be in"),
    ({"recip_width": 17}, "recip_width must be in"),
    ({"frag_bits": 30, "recip_width": 30}, "recip_width must be in"),
    ({"recip_frac": 8}, "recip_frac must be in"),
    ({"recip_frac": 18}, "recip_frac must be in"),
    ({"recip_index_bits": 24}, "recip_index_bits must be in"),
    ({"recip_guard_bits": 1}, "recip_guard_bits must be in"),
    ({"recip_width": 32, "frag_bits": 40, "recip_index_bits": 4}, "DSP limit"),
])
def test_init_wrong_params(kwargs, message):
    with pytest.raises((ValueError, TypeError), match=message):
        Perspective(**kwargs)


# (d) RTL, cycle exact


def test_rtl_cycle_exact_random_edges_and_scenes():
    dut = Perspective()
    assert dut.latency == PERSPECTIVE_LATENCY
    inputs = concat(edge_inputs(P), random_inputs(P, np.random.default_rng(1), 10_000),
                    {k: v[:300] for k, v in scene_fragments().items()})
    res = run_cycle_check(WithState(dut, HOMOGENEOUS), inputs,
                          perspective_model(P, inputs, HOMOGENEOUS), seed=2,
                          p_valid=0.8, p_ready=0.8)
    assert res.transfers_out == len(inputs["q"]) == len(edge_inputs(P)["q"]) + 10_300
    assert res.stalled_cycles > 100


def test_rtl_rounding_ties_of_the_normalised_plane_at_every_shift():
    """Stage 3 rounds AQn = plane << lz to 18 bits and sees AQn's bits below the half
    bit only as "all zero or not" (hdl/perspective.py): planes that put the half bit
    and nothing, every single bit, or every bit below it, of both signs, at every lz."""
    M = P.mag_bits
    drop = M - (AQ_BITS - 1)  # AQn's bits below the 18-bit operand
    rng = np.random.default_rng(31)
    rows = []
    for lz in range(M):
        q = (1 << (M - 1 - lz)) | int(rng.integers(0, 1 << max(M - 1 - lz, 1))) >> 1
        q = max(q, 1)
        k = drop - 1 - lz  # the plane's half bit: AQn's bit drop - 1
        lows = [0, (1 << k) - 1, *(1 << j for j in range(k))] if k >= 0 else [None]
        for negative in (False, True):
            for below in lows:
                if below is None:  # no bit below the half bit: any plane
                    plane = int(rng.integers(-q, q + 1))
                else:  # the bits as two's complement: high part T < 0 for a negative plane
                    top = int(rng.integers(0, max((q >> (k + 1)), 1)))
                    high = -top - 1 if negative else top
                    plane = (high << (k + 1)) + (1 << k) + below
                    assert -q <= plane <= q
                rows.append((q, plane))
    inputs = random_inputs(P, np.random.default_rng(32), len(rows))
    inputs["q"] = np.array([r[0] for r in rows], dtype=np.int64)
    for pl in ATTR_PLANES:  # every plane is signed(F) on input
        inputs[pl] = np.array([r[1] for r in rows], dtype=np.int64)
    run_cycle_check(WithState(Perspective(), HOMOGENEOUS), inputs,
                    perspective_model(P, inputs, HOMOGENEOUS), seed=33, p_valid=1.0,
                    p_ready=1.0)


def test_rtl_cycle_exact_mixed_modes():
    inputs = concat(edge_inputs(P), random_inputs(P, np.random.default_rng(5), 400),
                    {k: v[:300] for k, v in scene_fragments(1, 23).items()})
    run_cycle_check(WithState(Perspective(), MIXED), inputs,
                    perspective_model(P, inputs, MIXED), seed=6, p_valid=0.9, p_ready=0.5)


@pytest.mark.parametrize("kwargs", [
    {"frag_bits": 30, "recip_width": 20, "recip_frac": 14, "recip_index_bits": 7},
    {"frag_bits": 44, "pixel_bits": 9, "matrix_bits": 10, "material_bits": 2},
])
def test_rtl_cycle_exact_other_widths(kwargs):
    dut = Perspective(**kwargs)
    p = dut.params
    state = {**HOMOGENEOUS, "color": 0}
    inputs = concat(edge_inputs(p), random_inputs(p, np.random.default_rng(7), 500))
    run_cycle_check(WithState(dut, state), inputs, perspective_model(p, inputs, state),
                    seed=8, p_valid=0.9, p_ready=0.5)
