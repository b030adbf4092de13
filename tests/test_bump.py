# amaranth: UnusedElaboratable=no
# (components whose constructor raises are never elaborated, by design)
import itertools

import numpy as np
import pytest

from hdl.bump import BUMP_LATENCY, BumpEngine
from model.bump import (
    MATRIX_FIELDS,
    NORMAL_FIELDS,
    BumpParams,
    accuracy,
    bump_banks,
    bump_map,
    bump_model,
    bump_reference,
    bump_state,
    edge_inputs,
    perturbation_reference,
    random_bump_map,
    random_inputs,
)
from model.scene import Material
from model.texture_sampler import ALL_BILINEAR, ALL_NEAREST, MATERIALS
from tb.amaranth_sim import run_cycle_check
from tests.test_texture_sampler import MIXED_STATE, MapHarness, concat, scene_with


def fragments(p: BumpParams, n: int, **fields):
    """n fragments: the given fields (broadcast), zeros elsewhere."""
    out = {k: np.zeros(n, dtype=np.int64) for k in ("s", "t", *NORMAL_FIELDS, *MATRIX_FIELDS,
                                                     "material")}
    for k, v in fields.items():
        out[k] = np.broadcast_to(np.asarray(v, dtype=np.int64), (n,)).copy()
    return out


def err_ulp(p, out, ref):
    ulp = p.vector_format.ulp
    return max(float(np.abs(out[k] * ulp - ref[k]).max()) / ulp for k in NORMAL_FIELDS)


# (a) accuracy against float64


def test_model_accuracy_default():
    """256x256 (5 weight bits, exact): within 0.5 ulp of float64 N + A (du, dv) with
    bilinear (du, dv) at the exact coordinate, ~786k fragments (every s and every t code
    of a repeat); nearest also 0.5 ulp; at 16x16 0.5 ulp at the sub-texel grid."""
    r = accuracy()
    assert r["inputs"] > 700_000
    assert r["weight_bits"] == 5
    assert r["max_err_ulp"] <= 0.5
    assert r["nearest_max_err_ulp"] <= 0.5
    assert r["map_16x16"]["max_err_ulp_at_subtexel_grid"] <= 0.5
    assert 0.01 < r["clamped_share"] < 0.5  # the full-range quarter saturates, and is measured
    p = BumpParams()
    bm = random_bump_map(np.random.default_rng(2024), 256, 256)
    w = {k: np.array([v]) for k, v in r["worst_input"].items()}
    assert err_ulp(p, bump_model(p, w, ALL_BILINEAR, bm),
                   bump_reference(p, w, ALL_BILINEAR, bm)) == pytest.approx(r["max_err_ulp"])


def test_model_exhaustive_weights_extreme_texels():
    """2x2 map, C = 6 (5 exact weight bits): every (s, t) code of a repeat (every weight
    pair at every texel offset) with each corner pattern of extreme (du, dv) and extreme
    matrices and normals: within 0.5 ulp of float64, saturation included."""
    p = BumpParams(coord_width=8, coord_frac=6, map_width=2, map_height=2)
    assert p.weight_bits == 5
    codes = np.arange(64)
    s, t = (g.reshape(-1) for g in np.meshgrid(codes, codes, indexing="ij"))
    n = s.size
    one = 1 << 14
    cases = [(0, one, -one), (one, 0, 0), (32767, -32768, 0), (-one, one // 3, 5)]
    mats = [(one, 0, 0, 0, one, 0), (32767, -32768, 32767, -32768, 32767, -32768),
            (-one, one, 123, -4567, one // 2, -one // 2)]
    worst = 0.0
    for pattern in itertools.product((-128, 127), repeat=4):
        bm = np.array(pattern).reshape(2, 2, 1).repeat(2, axis=2)
        bm[..., 1] = bm[..., 1][::-1]
        for nv, av in itertools.product(cases, mats):
            f = fragments(p, n, s=s, t=t, **dict(zip(NORMAL_FIELDS, nv, strict=True)),
                          **dict(zip(MATRIX_FIELDS, av, strict=True)))
            worst = max(worst, err_ulp(p, bump_model(p, f, ALL_BILINEAR, bm),
                                       bump_reference(p, f, ALL_BILINEAR, bm)))
    assert worst <= 0.5


# (b) model properties


def test_model_disabled_passes_normal():
    p = BumpParams(map_width=16, map_height=16)
    rng = np.random.default_rng(1)
    bm = random_bump_map(rng, 16, 16)
    inputs = random_inputs(p, rng, 5000)
    out = bump_model(p, inputs, MIXED_STATE, bm)
    off = MIXED_STATE["enable"][inputs["material"]] == 0
    assert off.any()
    for k in NORMAL_FIELDS:
        np.testing.assert_array_equal(out[k][off], inputs[k][off])
    assert not out["bump_clamped"][off].any()
    assert out["bump_clamped"][~off].any()


def test_model_zero_matrix_and_nearest_texel():
    """A = 0 gives N' = N; nearest with A = identity columns gives N + (du, dv) of the
    texel containing the point, for every texel."""
    p = BumpParams(map_width=16, map_height=16)
    rng = np.random.default_rng(2)
    bm = random_bump_map(rng, 16, 16)
    inputs = random_inputs(p, rng, 2000)
    for k in MATRIX_FIELDS:
        inputs[k][:] = 0
    out = bump_model(p, inputs, ALL_BILINEAR, bm)
    for k in NORMAL_FIELDS:
        np.testing.assert_array_equal(out[k], inputs[k])
    i, j = (g.reshape(-1) for g in np.meshgrid(np.arange(16), np.arange(16), indexing="ij"))
    step = 1 << 9
    f = fragments(p, i.size, s=i * step + 5, t=j * step + step - 1, nx=100, a00=1 << 14,
                  a11=1 << 14)
    out = bump_model(p, f, ALL_NEAREST, bm)
    np.testing.assert_array_equal(out["nx"], 100 + bm[j, i, 0].astype(np.int64) * 128)
    np.testing.assert_array_equal(out["ny"], bm[j, i, 1].astype(np.int64) * 128)
    np.testing.assert_array_equal(out["nz"], 0)


def test_model_odd_symmetry():
    """Rounding is symmetric: N' of (-N, -A) is -N' of (N, A) wherever nothing saturates."""
    p = BumpParams(map_width=32, map_height=16)
    rng = np.random.default_rng(3)
    bm = random_bump_map(rng, 16, 32)
    inputs = random_inputs(p, rng, 20_000)
    for k in (*NORMAL_FIELDS, *MATRIX_FIELDS):
        inputs[k] = np.clip(inputs[k], -32767, 32767)
    neg = dict(inputs) | {k: -inputs[k] for k in (*NORMAL_FIELDS, *MATRIX_FIELDS)}
    a = bump_model(p, inputs, ALL_BILINEAR, bm)
    b = bump_model(p, neg, ALL_BILINEAR, bm)
    fine = (a["bump_clamped"] == 0) & (b["bump_clamped"] == 0)
    assert fine.mean() > 0.5
    for k in NORMAL_FIELDS:
        np.testing.assert_array_equal(a[k][fine], -b[k][fine])


def test_model_saturation_flag():
    """The flag is set exactly where the exact N' rounds outside [-2, 2 - 2^-14] (float64
    is exact here: dyadic weights, < 53 bits), and N' is then that side's range end."""
    p = BumpParams(map_width=16, map_height=16)
    rng = np.random.default_rng(4)
    bm = random_bump_map(rng, 16, 16)
    inputs = random_inputs(p, rng, 20_000)
    inputs["material"][:] = 0
    out = bump_model(p, inputs, ALL_BILINEAR, bm)
    du, dv = perturbation_reference(p, inputs, np.ones(20_000), bm, quantised=True)
    fmt, mfmt = p.vector_format, p.matrix_format
    flag = np.zeros(du.size, dtype=bool)
    for r, k in enumerate(NORMAL_FIELDS):
        exact = (fmt.to_float(inputs[k]) + mfmt.to_float(inputs[f"a{r}0"]) * du
                 + mfmt.to_float(inputs[f"a{r}1"]) * dv) / fmt.ulp
        high, low = exact >= fmt.max_code + 0.5, exact <= fmt.min_code - 0.5
        assert np.all(out[k][high] == fmt.max_code) and np.all(out[k][low] == fmt.min_code)
        flag |= high | low
    assert 0.01 < flag.mean() < 0.5
    np.testing.assert_array_equal(out["bump_clamped"], flag)


def test_banks_layout():
    bm = random_bump_map(np.random.default_rng(5), 4, 8)
    banks = bump_banks(bm)
    assert [len(b) for b in banks] == [8] * 4
    for j in range(4):
        for i in range(8):
            word = banks[(i & 1) + 2 * (j & 1)][(j >> 1) * 4 + (i >> 1)]
            du, dv = word & 255, word >> 8
            assert [du - 256 * (du > 127), dv - 256 * (dv > 127)] == bm[j, i].tolist()
    with pytest.raises(ValueError, match="bump map has codes"):
        bump_banks(np.full((2, 2, 2), 128))
    with pytest.raises(ValueError, match=r"\(H, W, 2\)"):
        bump_banks(np.zeros((2, 2, 3)))


def test_model_rejects_bad_inputs():
    p = BumpParams(map_width=4, map_height=4)
    bm = np.zeros((4, 4, 2), dtype=np.int8)
    with pytest.raises(ValueError, match="nz has codes"):
        bump_model(p, fragments(p, 1, nz=1 << 15), ALL_BILINEAR, bm)
    with pytest.raises(ValueError, match="a21 has codes"):
        bump_model(p, fragments(p, 1, a21=-(1 << 15) - 1), ALL_BILINEAR, bm)
    with pytest.raises(ValueError, match="t has codes"):
        bump_model(p, fragments(p, 1, t=1 << 17), ALL_BILINEAR, bm)
    with pytest.raises(ValueError, match="built for"):
        bump_model(p, fragments(p, 1), ALL_BILINEAR, np.zeros((4, 8, 2)))


def test_state_from_scene():
    bmap = np.zeros((4, 4, 2), dtype=np.int8)
    scene = scene_with({"a": Material(bump="b", filter="nearest"), "b": Material()}, {})
    scene.bump_maps = {"b": bmap}
    st = bump_state(scene)
    assert st["enable"].tolist() == [1] + [0] * 7
    assert st["bilinear"].tolist() == [0, 1] + [0] * 6
    assert np.array_equal(bump_map(scene), bmap)
    assert bump_map(scene, ["b"]) is None


# (c) parameter validation


@pytest.mark.parametrize("kwargs, message", [
    ({"coord_width": 25}, "coord_width must be in"),
    ({"coord_frac": 1}, "coord_frac must be in"),
    ({"map_width": 48}, "map_width must be a power of two"),
    ({"map_height": 1 << 13}, "map_height must be in"),
    ({"map_width": 2.0}, "map_width must be an int"),
    ({"subtexel_bits": 6}, "subtexel_bits must be in"),
    ({"vector_frac": 17}, "vector_frac must be in"),
    ({"matrix_frac": 7}, "matrix_frac must be in"),
    ({"matrix_frac": "14"}, "matrix_frac must be an int"),
])
def test_init_wrong_params(kwargs, message):
    with pytest.raises((ValueError, TypeError), match=message):
        BumpEngine(**kwargs)


# (d) RTL against the model, cycle by cycle, with the banks in Memory


def run_rtl(dut, bm, inputs, state=MIXED_STATE, **kw):
    want = bump_model(dut.params, inputs, state, bm)
    return run_cycle_check(MapHarness(dut, bump_banks(bm), state), inputs, want, **kw)


def test_rtl_cycle_exact_random_and_edges():
    """16x16 bump map (coordinate rounded to 5 weight bits), default widths: the edge
    set and 10,000 random fragments, every material mode, saturation, random stalls."""
    dut = BumpEngine(map_width=16, map_height=16)
    assert dut.latency == BUMP_LATENCY == 18
    rng = np.random.default_rng(21)
    bm = random_bump_map(rng, 16, 16)
    inputs = concat(edge_inputs(dut.params), random_inputs(dut.params, rng, 10_000))
    res = run_rtl(dut, bm, inputs, seed=22)
    assert res.transfers_out == inputs["s"].size >= 10_000
    assert res.stalled_cycles > 100


def test_rtl_cycle_exact_default_map():
    dut = BumpEngine()
    rng = np.random.default_rng(23)
    bm = random_bump_map(rng, 256, 256)
    edges = edge_inputs(dut.params)
    inputs = concat({k: v[::3] for k, v in edges.items()}, random_inputs(dut.params, rng, 800))
    run_rtl(dut, bm, inputs, seed=24, p_valid=0.9, p_ready=0.6)


@pytest.mark.parametrize("kwargs", [
    {"coord_width": 12, "coord_frac": 9, "map_width": 8, "map_height": 4, "subtexel_bits": 3,
     "vector_frac": 12, "matrix_frac": 10},
    {"coord_width": 8, "coord_frac": 6, "map_width": 2, "map_height": 2, "vector_frac": 16,
     "matrix_frac": 16},
])
def test_rtl_cycle_exact_other_widths(kwargs):
    dut = BumpEngine(**kwargs)
    p = dut.params
    rng = np.random.default_rng(25)
    bm = random_bump_map(rng, p.map_height, p.map_width)
    inputs = concat(edge_inputs(p), random_inputs(p, rng, 1200))
    state = {"enable": np.array([1] * 7 + [0]), "bilinear": np.arange(MATERIALS) % 2}
    run_rtl(dut, bm, inputs, state, seed=26, p_valid=0.9, p_ready=0.5)
