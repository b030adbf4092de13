# amaranth: UnusedElaboratable=no
# (components whose constructor raises are never elaborated, by design)
import numpy as np
import pytest

from hdl.cube_face import CUBE_FACE_LATENCY
from hdl.cube_sampler import CUBE_SAMPLER_LATENCY, CubeSampler, cube_coordinate
from model.cube_face import AXES, cube_face_reference
from model.cube_sampler import (
    ROLES,
    CubeSamplerParams,
    accuracy,
    cube_axis,
    cube_banks,
    cube_sampler_map,
    cube_sampler_model,
    cube_sampler_reference,
    cube_sampler_state,
    direction_cube,
    edge_inputs,
    random_faces,
    random_inputs,
)
from model.scene import CubeMap, Material
from model.texture_sampler import ALL_BILINEAR, ALL_NEAREST, MATERIALS
from tb.amaranth_sim import run_cycle_check
from tests.test_texture_sampler import MIXED_STATE, MapHarness, concat, scene_with


def dirs(p: CubeSamplerParams, vectors, material=0):
    v = np.array(vectors, dtype=np.int64).reshape(-1, 3)
    out = {k: v[:, c] for c, k in enumerate(p.input_fields)}
    out["material"] = np.full(v.shape[0], material)
    return out


@pytest.fixture(scope="module")
def report():
    return accuracy()


# (a) accuracy against float64


def test_model_filter_accuracy(report):
    """~794k directions (edges, corners, ties, texel boundaries, random, uniform on the
    sphere), noise cube: the filter is within 0.5 ulp of float64 bilinear at the
    hardware's coordinate (weights exact at face size 128: no sub-texel rounding), and
    nearest picks the float nearest texel of that coordinate."""
    assert report["inputs"] > 700_000
    assert report["weight_bits"] == 8
    assert report["filter_only_max_err_ulp"] <= 0.5
    assert report["from_hardware_atan_max_err_ulp"] <= 0.5
    assert report["nearest_from_hardware_atan_max_err_ulp"] == 0
    assert report["face_16"]["filter_only_max_err_ulp"] <= 0.5


def test_model_end_to_end_accuracy(report):
    """Against the ideal float64 chain (face coordinates, atan, filtering): the face
    coordinate and arctan errors (about 1.3 ulp of 2^-14 together) move the texel
    coordinate by up to ~0.005 texel, which a noise map (neighbours differing by 255)
    turns into up to ~1.3 ulp per axis: measured 2.04 ulp max, 0.55% of channels over
    1 ulp; on the smooth direction cube 0.51 ulp."""
    assert report["max_err_ulp"] < 2.1
    assert report["mean_err_ulp"] < 0.3
    assert report["share_over_1_ulp"] < 0.01
    assert report["direction_cube_max_err_ulp"] < 0.6
    assert report["nearest_mismatch_share"] < 0.01
    p = CubeSamplerParams()
    faces = random_faces(np.random.default_rng(2024), 128)
    w = {k: np.array([v]) for k, v in report["worst_input"].items()}
    out = cube_sampler_model(p, w, ALL_BILINEAR, faces)
    ref = cube_sampler_reference(p, w, ALL_BILINEAR, faces)
    assert max(abs(out[k][0] - ref[k][0]) for k in p.output_fields) == pytest.approx(
        report["max_err_ulp"])


# (b) model properties


def test_model_direction_cube_orientation():
    """A cube whose texels show their own direction returns about 127.5 (1 + v/|v|) for
    every face (table, orientation and equi-angular addressing end to end): within
    1.1 (texel rounding 0.5, filter 0.5, curvature) between the outermost texel centres,
    and within 2.1 in the outer half texel, where the clamp repeats the edge texel
    (half a texel is 1.56 colour steps at face size 64)."""
    p = CubeSamplerParams(face_size=64)
    rng = np.random.default_rng(1)
    inputs = random_inputs(p, rng, 20_000)
    inputs["material"][:] = 0
    out = cube_sampler_model(p, inputs, ALL_BILINEAR, direction_cube(64))
    v = np.stack([inputs[k] for k in p.input_fields]).astype(np.float64)
    norm = np.linalg.norm(v, axis=0)
    ok = norm > 0
    ref = cube_face_reference(p.cube, dict(zip(AXES, v.astype(np.int64), strict=True)))
    edge = np.zeros(norm.size, dtype=bool)
    for k in ("s", "t"):
        edge |= np.abs(4 / np.pi * np.arctan(ref[k])) > 1 - 1 / 64
    assert edge[ok].any() and (~edge[ok]).any()
    for c, k in enumerate(p.output_fields):
        err = np.abs(out[k][ok] - 127.5 * (1 + v[c][ok] / norm[ok]))
        assert err[~edge[ok]].max() < 1.1
        assert err.max() < 2.1
    assert np.all([out[k][~ok] == 0 for k in p.output_fields])


def test_model_zero_disabled_black_and_scale_invariance():
    p = CubeSamplerParams(face_size=16)
    rng = np.random.default_rng(2)
    faces = random_faces(rng, 16)
    inputs = random_inputs(p, rng, 5000)
    inputs[p.input_fields[0]][:7] = 0
    inputs[p.input_fields[1]][:7] = 0
    inputs[p.input_fields[2]][:7] = 0
    out = cube_sampler_model(p, inputs, MIXED_STATE, faces)
    off = MIXED_STATE["enable"][inputs["material"]] == 0
    off[:7] = True
    for k in p.output_fields:
        assert np.all(out[k][off] == 0)
        assert out[k][~off].max() > 0
    # doubling a direction is bit-exact in the face selector: same colour
    half = {k: (inputs[k] >> 1) if k in p.input_fields else inputs[k] for k in inputs}
    double = {k: (half[k] << 1) if k in p.input_fields else half[k] for k in half}
    a = cube_sampler_model(p, half, MIXED_STATE, faces)
    b = cube_sampler_model(p, double, MIXED_STATE, faces)
    for k in p.output_fields:
        np.testing.assert_array_equal(a[k], b[k])


def test_model_axes_corners_and_clamp():
    """Each axis hits its face's centre (nearest: texel (S/2, S/2)); the corner (1, 1, 1)
    goes to +Z (ties z > y > x) at s' = +1, t' = -1, which clamps to texel (S-1, 0) and
    so returns that texel exactly, nearest and bilinear."""
    p = CubeSamplerParams(face_size=16)
    faces = random_faces(np.random.default_rng(3), 16)
    top = (1 << 17) - 1
    axes = [(top, 0, 0), (-top, 0, 0), (0, top, 0), (0, -top, 0), (0, 0, top), (0, 0, -top)]
    out = cube_sampler_model(p, dirs(p, axes), ALL_NEAREST, faces)
    for f in range(6):
        assert [out[k][f] for k in p.output_fields] == faces[f, 8, 8].tolist()
    for state in (ALL_NEAREST, ALL_BILINEAR):
        out = cube_sampler_model(p, dirs(p, [(5, 5, 5), (top, top, top)]), state, faces)
        for k, c in zip(p.output_fields, range(3), strict=True):
            assert out[k].tolist() == [faces[4, 0, 15, c]] * 2
    # beyond the last texel centre (s' = 1 - 1/(2S) + a little: x = S - 0.75) the clamp
    # gives weight 0 to the outside; t = 0 sits half way between rows S/2 - 1 and S/2
    a = np.tan(np.pi / 4 * (1 - 0.5 / 16))
    out = cube_sampler_model(p, dirs(p, [(int(a * top) + 3, 0, top)]), ALL_BILINEAR, faces)
    col = faces[4, 7:9, 15].astype(np.int64)
    assert [out[k][0] for k in p.output_fields] == ((col[0] + col[1] + 1) // 2).tolist()


def test_banks_layout():
    S = 8
    faces = random_faces(np.random.default_rng(4), S)
    banks = cube_banks(faces)
    q = (S // 2) ** 2
    assert [len(b) for b in banks] == [6 * q] * 4
    for f in range(6):
        for j in range(S):
            for i in range(S):
                word = banks[(i & 1) + 2 * (j & 1)][f * q + (j >> 1) * (S // 2) + (i >> 1)]
                assert [(word >> s) & 255 for s in (0, 8, 16)] == faces[f, j, i].tolist()
    with pytest.raises(ValueError, match=r"\(6, S, S, 3\)"):
        cube_banks(np.zeros((5, 8, 8, 3)))


def test_roles_and_state_from_scene():
    assert CubeSampler(role="diffuse").input_layout.members.keys() == {"nx", "ny", "nz",
                                                                       "material"}
    assert set(CubeSampler(role="specular").output_layout.members) == {"sr", "sg", "sb"}
    assert ROLES["environment"][1] == ("er", "eg", "eb")
    cube = CubeMap(np.zeros((6, 4, 4, 3), dtype=np.uint8))
    scene = scene_with({"a": Material(environment="sky"), "b": Material(filter="nearest")}, {})
    scene.cube_maps = {"sky": cube}
    env = cube_sampler_state(scene)
    assert env["enable"].tolist()[:3] == [1, 0, 0]
    assert env["bilinear"].tolist()[:3] == [1, 0, 0]
    assert cube_sampler_state(scene, "diffuse")["enable"].tolist()[:3] == [0, 0, 0]
    scene.lighting = "reflectance"
    assert cube_sampler_state(scene, "specular")["enable"].tolist()[:3] == [1, 1, 0]
    assert cube_sampler_map(scene).shape == (6, 4, 4, 3)
    with pytest.raises(ValueError, match="role must be one of"):
        cube_sampler_state(scene, "ambient")


def test_model_rejects_bad_inputs():
    p = CubeSamplerParams(face_size=4)
    faces = np.zeros((6, 4, 4, 3), dtype=np.uint8)
    with pytest.raises(ValueError, match="rz has codes"):
        cube_sampler_model(p, dirs(p, [(0, 0, 1 << 17)]), ALL_BILINEAR, faces)
    with pytest.raises(ValueError, match="built for"):
        cube_sampler_model(p, dirs(p, [(0, 0, 1)]), ALL_BILINEAR, faces[:, :2, :2])
    with pytest.raises(ValueError, match="coordinates must be"):
        cube_sampler_reference(p, dirs(p, [(0, 0, 1)]), ALL_BILINEAR, faces,
                               coordinates="float")


# (c) parameter validation


@pytest.mark.parametrize("kwargs, message", [
    ({"role": "ambient"}, "role must be one of"),
    ({"in_width": 3}, "in_width must be in"),
    ({"in_width": 19}, "in_width must be in"),
    ({"coord_frac": 5}, "coord_frac must be in"),
    ({"coord_frac": 17}, "coord_frac must be in"),
    ({"face_size": 96}, "face_size must be a power of two"),
    ({"face_size": 1}, "face_size must be in"),
    ({"coord_frac": 8, "face_size": 512}, "face_size must be in"),
    ({"face_size": 128.0}, "face_size must be an int"),
    ({"subtexel_bits": 10}, "subtexel_bits must be in"),
])
def test_init_wrong_params(kwargs, message):
    with pytest.raises((ValueError, TypeError), match=message):
        CubeSampler(**kwargs)


# (d) RTL against the model, cycle by cycle, with the banks in Memory


def run_rtl(dut, faces, inputs, state=MIXED_STATE, **kw):
    want = cube_sampler_model(dut.params, inputs, state, faces)
    return run_cycle_check(MapHarness(dut, cube_banks(faces), state), inputs, want, **kw)


@pytest.mark.parametrize("kwargs", [
    {},                                                     # F = 8 = Wb: no rounding
    {"face_size": 16},                                      # 11 bits rounded to 8
    {"coord_frac": 12, "face_size": 8, "subtexel_bits": 3},
    {"coord_frac": 6, "face_size": 2},
])
def test_rtl_cube_coordinate_every_code(kwargs):
    """The texel coordinate alone (``cube_coordinate``: the index and weight of one
    face axis, stage 21) against the model's ``cube_axis`` for every code of a' the
    arctan ROM gives, [-1.0, 1.0] in S1.C, and both filter modes: the clamp's compares
    on a' and the offset-and-round sum (one carry chain) give the model's
    clamp-then-round."""
    from amaranth.hdl import Module, Signal, signed
    from amaranth.sim import Simulator

    p = CubeSamplerParams(**kwargs)
    C = p.coord_frac
    a, bilinear = Signal(signed(C + 2)), Signal()
    m = Module()
    i0, f = cube_coordinate(m, a, frac=C, size_bits=p.size_bits,
                            weight_bits=p.weight_bits, bilinear=bilinear, name="s")
    codes = np.arange(-(1 << C), (1 << C) + 1)
    got = {}

    async def bench(ctx):
        for mode in (0, 1):
            ctx.set(bilinear, mode)
            rows = []
            for c in codes:
                ctx.set(a, int(c))
                rows.append((ctx.get(i0), ctx.get(f)))
            got[mode] = np.array(rows, dtype=np.int64)

    sim = Simulator(m)
    sim.add_testbench(bench)
    sim.run()
    for mode in (0, 1):
        want_i, want_f = cube_axis(p, codes, np.full(codes.size, mode))
        np.testing.assert_array_equal(got[mode][:, 0], want_i, err_msg=f"index, mode {mode}")
        np.testing.assert_array_equal(got[mode][:, 1], want_f, err_msg=f"weight, mode {mode}")


def test_rtl_cycle_exact_random_and_edges():
    """Face size 16 (11 coordinate bits rounded to 8), default widths: the edge
    directions (zero, axes, face edges and corners, ties, texel boundaries on every
    face) and 10,000 random directions, every material mode, random stalls; the embedded
    cube-face selector stays in lock step through the stalls."""
    dut = CubeSampler(face_size=16)
    assert dut.latency == CUBE_SAMPLER_LATENCY == CUBE_FACE_LATENCY + 18 == 32
    rng = np.random.default_rng(31)
    faces = random_faces(rng, 16)
    inputs = concat(edge_inputs(dut.params), random_inputs(dut.params, rng, 10_000))
    res = run_rtl(dut, faces, inputs, seed=32)
    assert res.transfers_out == inputs["material"].size >= 10_000
    assert res.stalled_cycles > 100


def test_rtl_cycle_exact_default_face_size():
    dut = CubeSampler()
    rng = np.random.default_rng(33)
    faces = random_faces(rng, 128)
    edges = edge_inputs(dut.params)
    inputs = concat({k: v[::6] for k, v in edges.items()}, random_inputs(dut.params, rng, 600))
    run_rtl(dut, faces, inputs, seed=34, p_valid=0.9, p_ready=0.6)


@pytest.mark.parametrize("kwargs", [
    {"role": "diffuse", "in_width": 16, "coord_frac": 12, "face_size": 8, "subtexel_bits": 3},
    {"role": "specular", "in_width": 10, "coord_frac": 6, "face_size": 2},
])
def test_rtl_cycle_exact_other_widths(kwargs):
    dut = CubeSampler(**kwargs)
    p = dut.params
    rng = np.random.default_rng(35)
    faces = random_faces(rng, p.face_size)
    inputs = concat(edge_inputs(p), random_inputs(p, rng, 600))
    state = {"enable": np.array([1] * 7 + [0]), "bilinear": np.arange(MATERIALS) % 2}
    run_rtl(dut, faces, inputs, state, seed=36, p_valid=0.9, p_ready=0.5)
