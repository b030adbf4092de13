# amaranth: UnusedElaboratable=no
# (components whose constructor raises are never elaborated, by design)
import numpy as np
import pytest
from amaranth.hdl import Module
from amaranth.lib import wiring

from hdl.blend import BLEND_LATENCY, Blend
from model.blend import (
    INPUT_FIELDS,
    OUTPUT_FIELDS,
    BlendParams,
    accuracy,
    blend_model,
    blend_reference,
    edge_inputs,
    example_state,
    random_inputs,
)
from model.lighting import MATERIAL_FIELDS, MATERIALS, lighting_state, random_scene
from tb.amaranth_sim import run_cycle_check


class WithState(wiring.Component):
    """``dut`` with its ``materials`` port tied to a constant state, so that the shared
    cycle check (which only drives ``i`` and ``o``) can run it."""

    def __init__(self, dut, state):
        self.dut, self.state, self.latency, self.params = dut, state, dut.latency, dut.params
        super().__init__({"i": dut.signature.members["i"], "o": dut.signature.members["o"]})

    def elaborate(self, platform):
        m = Module()
        m.submodules.dut = dut = self.dut
        wiring.connect(m, wiring.flipped(self.i), dut.i)
        wiring.connect(m, dut.o, wiring.flipped(self.o))
        refl = self.state["materials"]["reflectivity"]
        recs = [{k: ([0, 0, 0] if n > 1 else 0) for k, (_, n) in MATERIAL_FIELDS.items()}
                for _ in range(MATERIALS)]
        for rec, r in zip(recs, refl, strict=True):
            rec["reflectivity"] = int(r)
        m.d.comb += dut.materials.eq(
            dut.materials.shape().const([dict(r) for r in recs]))
        return m


@pytest.fixture(scope="module")
def report():
    return accuracy()


def test_model_correctly_rounded(report):
    """Exact arithmetic and one rounding: within half an ulp, correctly rounded at every
    one of 3,969,287 fragments (exhaustive slices plus random)."""
    assert report["inputs"] == 3_969_287
    assert report["max_err_ulp"] <= 0.5 + 1e-9
    assert report["correctly_rounded_share"] == 1.0
    assert report["multiplier_count"] == 12
    assert 0.05 < report["saturated_share"] < 0.6


@pytest.mark.parametrize("frac", [6, 16])
def test_model_correctly_rounded_other_widths(frac):
    r = accuracy(BlendParams(color_frac=frac), n=1 << 16)
    assert r["max_err_ulp"] <= 0.5 + 1e-9 and r["correctly_rounded_share"] == 1.0


def test_model_by_hand():
    p = BlendParams()
    st = example_state()
    one = 1 << p.color_frac
    rows = [  # base, spec, t, c, e, material -> out
        (one, 0, 255, one, 0, 0, 255),     # white
        (0, one >> 1, 0, 0, 0, 0, 128),    # 127.5: tie, upwards
        (one, 0, 128, one, 0, 0, 128),     # 128/255
        (0, 0, 0, 0, 255, 1, 255),         # reflectivity 1.0, white environment
        (0, 0, 0, 0, 200, 2, 100),         # reflectivity 0.5
        (0, 0, 0, 0, 255, 0, 0),           # reflectivity 0
        (2 * one - 1, 0, 255, one, 0, 0, 255),  # saturates
        (2 * one - 1, 0, 128, one // 2, 0, 0, 128),  # 1.9995 x 128/255 x 0.5 = 127.97/255
    ]
    v = {k: np.zeros(len(rows), dtype=np.int64) for k in INPUT_FIELDS}
    for i, (b, s, t, c, e, mat, _) in enumerate(rows):
        for ch in "rgb":
            v[f"base_{ch}"][i], v[f"spec_{ch}"][i], v[f"t{ch}"][i] = b, s, t
            v[f"c{ch}"][i], v[f"e{ch}"][i] = c, e
        v["material"][i] = mat
    out = blend_model(p, v, st)
    assert out["red"].tolist() == [r[-1] for r in rows]
    assert out["green"].tolist() == out["blue"].tolist() == out["red"].tolist()


def test_model_channels_independent_and_monotonic():
    p = BlendParams()
    st = example_state()
    v = random_inputs(p, np.random.default_rng(3), 20_000)
    out = blend_model(p, v, st)
    bumped = {k: a.copy() for k, a in v.items()}
    bumped["spec_g"] = np.minimum(bumped["spec_g"] + 7, p.color_format.max_code)
    bumped["tr"] = np.minimum(bumped["tr"] + 1, 255)
    out2 = blend_model(p, bumped, st)
    assert np.array_equal(out2["blue"], out["blue"])
    assert np.all(out2["green"] >= out["green"]) and np.all(out2["red"] >= out["red"])
    ref = blend_reference(p, v, st)
    assert ref.min() >= 0 and ref.max() <= 255


def test_state_from_lighting_state():
    """The reflectivity the lighting state records (0 without an environment map)."""
    st = lighting_state(random_scene(np.random.default_rng(1)), 1.0)
    refl = st["materials"]["reflectivity"]
    assert refl[0] == 0 and refl[1] > 0  # random_scene: odd materials have a map
    v = edge_inputs(BlendParams())
    blend_model(BlendParams(), v, st)


def test_model_rejects_bad_input_and_state():
    p = BlendParams()
    v = edge_inputs(p)
    bad = {**v, "tr": v["tr"] + 256}
    with pytest.raises(ValueError, match="tr has codes"):
        blend_model(p, bad, example_state())
    st = example_state()
    st["materials"]["reflectivity"][3] = 1 << 12
    with pytest.raises(ValueError, match="reflectivity has codes"):
        blend_model(p, v, st)
    with pytest.raises(ValueError, match="shape"):
        blend_model(p, v, {"materials": {"reflectivity": np.zeros(7, dtype=np.int64)}})


@pytest.mark.parametrize("kwargs, message", [
    ({"color_frac": 5}, "color_frac must be in"),
    ({"color_frac": 17}, "color_frac must be in"),
    ({"color_frac": 11.0}, "color_frac must be an int"),
])
def test_init_wrong_params(kwargs, message):
    with pytest.raises((ValueError, TypeError), match=message):
        Blend(**kwargs)


def _run(dut, n, seed, **kw):
    p = dut.params
    st = example_state(np.random.default_rng(seed))
    edges = edge_inputs(p)
    rnd = random_inputs(p, np.random.default_rng(seed), n)
    inputs = {k: np.concatenate([edges[k], rnd[k]]) for k in INPUT_FIELDS}
    res = run_cycle_check(WithState(dut, st), inputs, blend_model(p, inputs, st),
                          seed=seed + 1, **kw)
    assert res.transfers_out == len(inputs["tr"])
    return res


def test_rtl_cycle_exact_random_and_edges():
    res = _run(Blend(), 10_000, 1)
    assert res.stalled_cycles > 100


@pytest.mark.parametrize("frac", [6, 16])
def test_rtl_cycle_exact_other_widths(frac):
    _run(Blend(color_frac=frac), 1500, 3, p_valid=0.9, p_ready=0.5)


def test_latency_and_outputs():
    assert Blend.latency == BLEND_LATENCY == 6
    assert tuple(Blend().output_layout.members) == OUTPUT_FIELDS
