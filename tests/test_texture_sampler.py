# amaranth: UnusedElaboratable=no
# (components whose constructor raises are never elaborated, by design)
import itertools

import numpy as np
import pytest
from amaranth.hdl import Module, unsigned
from amaranth.lib import stream, wiring
from amaranth.lib.memory import Memory
from amaranth.lib.wiring import In, Out

from hdl.texture_sampler import TEXTURE_SAMPLER_LATENCY, TextureSampler
from model.formats import round_shift
from model.scene import Camera, Material, Scene
from model.texture_sampler import (
    ALL_BILINEAR,
    ALL_NEAREST,
    MATERIALS,
    TextureSamplerParams,
    accuracy,
    bilinear_sum,
    edge_inputs,
    random_image,
    random_inputs,
    texture_banks,
    texture_sampler_map,
    texture_sampler_model,
    texture_sampler_reference,
    texture_sampler_state,
    wrap_footprint,
)
from tb.amaranth_sim import run_cycle_check

OUT = ("tr", "tg", "tb")

#: Per-material state of the RTL runs: every (enable, bilinear) combination occurs.
MIXED_STATE = {"enable": np.array([1, 1, 1, 1, 1, 0, 1, 0]),
               "bilinear": np.array([1, 0, 1, 1, 0, 1, 1, 0])}


class MapHarness(wiring.Component):
    """Test-only: a map reader with its four banks as ``Memory`` (initialised from the
    model's ``*_banks`` function, read ports wired straight to the reader's, so their
    ``en`` is the reader's pipeline enable) and a constant state table. Same streams
    and latency as the reader."""

    def __init__(self, dut, banks, state):
        self.dut = dut
        self.latency = dut.latency
        self.bank_init = banks
        self.state_init = state
        super().__init__({"i": In(stream.Signature(dut.input_layout)),
                          "o": Out(stream.Signature(dut.output_layout))})

    def elaborate(self, platform):
        m = Module()
        m.submodules.dut = dut = self.dut
        wiring.connect(m, wiring.flipped(self.i), dut.i)
        wiring.connect(m, dut.o, wiring.flipped(self.o))
        for k, init in enumerate(self.bank_init):
            port = dut.banks[k]
            mem = Memory(shape=unsigned(len(port.data)), depth=len(init), init=init)
            m.submodules[f"bank{k}"] = mem
            rd = mem.read_port()
            m.d.comb += [rd.addr.eq(port.addr), rd.en.eq(port.en), port.data.eq(rd.data)]
        rows = [{"enable": int(e), "bilinear": int(b)}
                for e, b in zip(self.state_init["enable"], self.state_init["bilinear"],
                                strict=True)]
        m.d.comb += dut.state.eq(dut.state_layout.const(rows))
        return m


def concat(*dicts):
    return {k: np.concatenate([d[k] for d in dicts]) for k in dicts[0]}


def frag(u, v, material=0):
    u, v = np.atleast_1d(u), np.atleast_1d(v)
    return {"u": u, "v": v, "material": np.full(u.size, material)}


# (a) accuracy against float64 bilinear filtering


def test_model_accuracy_default():
    """Default 256x256 (weights exact, 5 bits): within 0.5 ulp of float64 bilinear at
    the exact coordinate on ~786k fragments (every u and v code of a repeat); nearest is
    the float nearest texel; at 16x16 (coordinate rounded to 8 bits) 0.5 ulp at the
    sub-texel grid and 1.5 ulp against the exact coordinate."""
    r = accuracy()
    assert r["inputs"] > 700_000
    assert r["weight_bits"] == 5
    assert r["max_err_ulp"] <= 0.5
    assert r["nearest_mismatches"] == 0
    assert r["map_16x16"]["weight_bits"] == 8
    assert r["map_16x16"]["max_err_ulp_at_subtexel_grid"] <= 0.5
    assert r["map_16x16"]["max_err_ulp"] < 1.5  # measured 1.38: the sub-texel rounding
    p = TextureSamplerParams()
    rng = np.random.default_rng(2024)
    image = random_image(rng, 256, 256)
    w = frag(r["worst_input"]["u"], r["worst_input"]["v"])
    out = texture_sampler_model(p, w, ALL_BILINEAR, image)
    ref = texture_sampler_reference(p, w, ALL_BILINEAR, image)
    assert max(abs(out[k][0] - ref[k][0]) for k in OUT) == pytest.approx(r["max_err_ulp"])


@pytest.mark.parametrize("w", [1, 5, 8, 9])
def test_filter_exhaustive_weights(w):
    """Every weight pair (fx, fy) with every 0/255 corner pattern and random corners:
    the rounded exact sum is within 0.5 of float64 bilinear (the one rounding)."""
    f = np.arange(1 << w, dtype=np.int64)
    fx, fy = (g.reshape(-1) for g in np.meshgrid(f, f, indexing="ij"))
    rng = np.random.default_rng(w)
    corners = [np.array(c) * 255 for c in itertools.product((0, 1), repeat=4)]
    corners += [rng.integers(0, 256, 4) for _ in range(8)]
    for t00, t10, t01, t11 in corners:
        got = round_shift(bilinear_sum(t00, t10, t01, t11, fx, fy, w), 2 * w)
        x, y = fx / float(1 << w), fy / float(1 << w)
        ref = (t00 * (1 - x) + t10 * x) * (1 - y) + (t01 * (1 - x) + t11 * x) * y
        assert np.abs(got - ref).max() <= 0.5
        assert got.min() >= 0 and got.max() <= 255


def test_model_exhaustive_texel_cell_small_map():
    """16x16, every (u, v) code pair of one texel cell and its neighbour (1024 x 1024
    codes: every sub-texel position and every rounding tie): 0.5 ulp at the sub-texel
    grid; and the rounding is the documented half up on the wrapped code."""
    p = TextureSamplerParams(map_width=16, map_height=16)
    rng = np.random.default_rng(5)
    image = random_image(rng, 16, 16)
    codes = np.arange(-(1 << 9), 1 << 9)
    u, v = (g.reshape(-1) for g in np.meshgrid(codes, codes, indexing="ij"))
    f = frag(u, v)
    out = texture_sampler_model(p, f, ALL_BILINEAR, image)
    ref = texture_sampler_reference(p, f, ALL_BILINEAR, image, quantised=True)
    assert max(np.abs(out[k] - ref[k]).max() for k in OUT) <= 0.5
    i0, fx = wrap_footprint(codes, 13, 4, 8)
    x = (codes - 256) / 2.0  # texel coordinate in 2^-8 texels, before rounding
    np.testing.assert_array_equal(i0 * 256 + fx, np.floor(x + 0.5).astype(np.int64) % 4096)


# (b) model properties


def test_model_disabled_is_white_and_state_per_material():
    p = TextureSamplerParams(map_width=16, map_height=16)
    image = random_image(np.random.default_rng(0), 16, 16)
    inputs = random_inputs(p, np.random.default_rng(1), 4000)
    out = texture_sampler_model(p, inputs, MIXED_STATE, image)
    off = MIXED_STATE["enable"][inputs["material"]] == 0
    assert off.any() and (~off).any()
    for k in OUT:
        assert np.all(out[k][off] == 255)
    # the per-material filter: equal to the all-nearest / all-bilinear results
    near = texture_sampler_model(p, inputs, ALL_NEAREST, image)
    bil = texture_sampler_model(p, inputs, ALL_BILINEAR, image)
    b = MIXED_STATE["bilinear"][inputs["material"]] == 1
    for k in OUT:
        want = np.where(b, bil[k], near[k])
        np.testing.assert_array_equal(out[k][~off], want[~off])


def test_model_nearest_and_texel_centres():
    """Nearest gives the texel containing u W (edges go right); bilinear exactly at a
    texel centre gives that texel; both for every texel of a 16x16 map."""
    p = TextureSamplerParams(map_width=16, map_height=16)
    image = random_image(np.random.default_rng(2), 16, 16)
    i, j = (g.reshape(-1) for g in np.meshgrid(np.arange(16), np.arange(16), indexing="ij"))
    step = 1 << 9  # one texel in u codes
    for du, state in ((step // 2, ALL_BILINEAR), (0, ALL_NEAREST), (step - 1, ALL_NEAREST)):
        out = texture_sampler_model(p, frag(i * step + du, j * step + du), state, image)
        for c, k in enumerate(OUT):
            np.testing.assert_array_equal(out[k], image[j, i, c])


def test_model_wrap_periodic_and_constant_image():
    p = TextureSamplerParams(map_width=32, map_height=16)
    rng = np.random.default_rng(3)
    image = random_image(rng, 16, 32)
    inputs = random_inputs(p, rng, 3000)
    inputs["u"] = np.clip(inputs["u"], -(7 << 13), 7 << 13)
    inputs["v"] = np.clip(inputs["v"], -(7 << 13), 7 << 13)
    base = texture_sampler_model(p, inputs, MIXED_STATE, image)
    for k in (-8, -1, 1, 8):
        moved = dict(inputs, u=inputs["u"] + (k << 13), v=inputs["v"] - (k << 13))
        out = texture_sampler_model(p, moved, MIXED_STATE, image)
        for name in OUT:
            np.testing.assert_array_equal(out[name], base[name])
    flat = np.full((16, 32, 3), (7, 128, 250), dtype=np.uint8)
    out = texture_sampler_model(p, inputs, ALL_BILINEAR, flat)
    assert [set(out[k].tolist()) for k in OUT] == [{7}, {128}, {250}]


def test_banks_layout_and_footprint():
    """Bank px + 2 py, address (j >> 1) W/2 + (i >> 1), word r | g << 8 | b << 16; every
    wrapped 2x2 footprint has one texel in each bank at the addresses the unit forms."""
    h, w = 8, 16
    image = random_image(np.random.default_rng(4), h, w)
    banks = texture_banks(image)
    assert [len(b) for b in banks] == [h * w // 4] * 4
    for j in range(h):
        for i in range(w):
            word = banks[(i & 1) + 2 * (j & 1)][(j >> 1) * (w // 2) + (i >> 1)]
            assert [(word >> s) & 255 for s in (0, 8, 16)] == image[j, i].tolist()
    for i0 in range(w):
        col = {0: ((i0 + 1) >> 1) % (w // 2), 1: i0 >> 1}
        for x in (i0, (i0 + 1) % w):
            assert col[x & 1] == x >> 1
    with pytest.raises(ValueError, match="power of two"):
        texture_banks(np.zeros((6, 8, 3), dtype=np.uint8))
    with pytest.raises(ValueError, match="texture has codes"):
        texture_banks(np.full((2, 2, 3), 256))


def test_model_rejects_bad_inputs():
    p = TextureSamplerParams(map_width=4, map_height=4)
    img = np.zeros((4, 4, 3), dtype=np.uint8)
    with pytest.raises(ValueError, match="u has codes"):
        texture_sampler_model(p, frag(1 << 17, 0), ALL_BILINEAR, img)
    with pytest.raises(ValueError, match="material has codes"):
        texture_sampler_model(p, frag(0, 0, material=8), ALL_BILINEAR, img)
    with pytest.raises(ValueError, match="needs 8 entries"):
        texture_sampler_model(p, frag(0, 0), {"enable": [1], "bilinear": [1]}, img)
    with pytest.raises(ValueError, match="state bilinear has codes"):
        texture_sampler_model(p, frag(0, 0), {"enable": [1] * 8, "bilinear": [2] * 8}, img)
    with pytest.raises(ValueError, match="no field 'bilinear'"):
        texture_sampler_model(p, frag(0, 0), {"enable": [1] * 8}, img)
    with pytest.raises(ValueError, match="built for"):
        texture_sampler_model(p, frag(0, 0), ALL_BILINEAR, np.zeros((8, 4, 3)))


def scene_with(materials, textures):
    cam = Camera(eye=np.zeros(3), target=np.array([0.0, 0, -1]), up=np.array([0.0, 1, 0]))
    return Scene(camera=cam, width=8, height=8, meshes=[], materials=materials, lights=[],
                 textures=textures)


def test_state_from_scene():
    img = np.zeros((4, 4, 3), dtype=np.uint8)
    scene = scene_with({"a": Material(texture="t", filter="nearest"), "b": Material(),
                        "c": Material(texture="t")}, {"t": img})
    st = texture_sampler_state(scene)
    assert st["enable"].tolist() == [1, 0, 1, 0, 0, 0, 0, 0]
    assert st["bilinear"].tolist() == [0, 1, 1, 0, 0, 0, 0, 0]
    assert np.array_equal(texture_sampler_map(scene), img)
    assert texture_sampler_state(scene, ["c", "a"])["bilinear"].tolist()[:2] == [1, 0]
    two = scene_with({"a": Material(texture="t"), "b": Material(texture="u")},
                     {"t": img, "u": img})
    with pytest.raises(ValueError, match="2 different texture maps"):
        texture_sampler_map(two)
    with pytest.raises(ValueError, match="9 materials"):
        texture_sampler_state(scene_with({str(k): Material() for k in range(9)}, {}))
    with pytest.raises(ValueError, match="filter must be"):
        texture_sampler_state(scene_with({"a": Material(filter="trilinear")}, {}))


# (c) parameter validation


@pytest.mark.parametrize("kwargs, message", [
    ({"coord_width": 1}, "coord_width must be in"),
    ({"coord_width": 18.0}, "coord_width must be an int"),
    ({"coord_frac": 18}, "coord_frac must be in"),
    ({"map_width": 100}, "map_width must be a power of two"),
    ({"map_width": 1}, "map_width must be in"),
    ({"map_height": 8192}, "map_height must be in"),
    ({"map_height": True}, "map_height must be an int"),
    ({"subtexel_bits": 0}, "subtexel_bits must be in"),
    ({"subtexel_bits": 10}, "subtexel_bits must be in"),
])
def test_init_wrong_params(kwargs, message):
    with pytest.raises((ValueError, TypeError), match=message):
        TextureSampler(**kwargs)


# (d) RTL against the model, cycle by cycle, with the banks in Memory


def run_rtl(dut, image, inputs, state=MIXED_STATE, **kw):
    p = dut.params
    want = texture_sampler_model(p, inputs, state, image)
    return run_cycle_check(MapHarness(dut, texture_banks(image), state), inputs, want, **kw)


def test_rtl_cycle_exact_random_and_edges():
    """16x16 map (8 weight bits, coordinate rounding active), default widths: every edge
    coordinate pair and 10,000 random fragments, every material mode, random stalls."""
    dut = TextureSampler(map_width=16, map_height=16)
    assert dut.latency == TEXTURE_SAMPLER_LATENCY == 12
    rng = np.random.default_rng(11)
    image = random_image(rng, 16, 16)
    inputs = concat(edge_inputs(dut.params), random_inputs(dut.params, rng, 10_000))
    res = run_rtl(dut, image, inputs, seed=12)
    assert res.transfers_out == inputs["u"].size >= 10_000
    assert res.stalled_cycles > 100


def test_rtl_cycle_exact_default_map():
    dut = TextureSampler()
    rng = np.random.default_rng(13)
    image = random_image(rng, 256, 256)
    edges = edge_inputs(dut.params)
    inputs = concat({k: v[::3] for k, v in edges.items()},
                    random_inputs(dut.params, rng, 800))
    run_rtl(dut, image, inputs, seed=14, p_valid=0.9, p_ready=0.6)


@pytest.mark.parametrize("kwargs", [
    {"coord_width": 12, "coord_frac": 9, "map_width": 8, "map_height": 4, "subtexel_bits": 3},
    {"coord_width": 10, "coord_frac": 6, "map_width": 2, "map_height": 2, "subtexel_bits": 9},
])
def test_rtl_cycle_exact_other_widths(kwargs):
    dut = TextureSampler(**kwargs)
    p = dut.params
    rng = np.random.default_rng(15)
    image = random_image(rng, p.map_height, p.map_width)
    inputs = concat(edge_inputs(p), random_inputs(p, rng, 1200))
    state = {"enable": np.array([1] * 7 + [0]), "bilinear": np.arange(MATERIALS) % 2}
    run_rtl(dut, image, inputs, state, seed=16, p_valid=0.9, p_ready=0.5)
