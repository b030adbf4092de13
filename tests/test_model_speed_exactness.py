"""The model's fast paths give the same bits as the definitions they replace (issue 5).

* ``round_shift``'s int64 fast path against its general definition, edge and random
  values, every shift 0..62, per-element shifts, and the cases that fall back;
* ``bit_length`` against np.frexp's exponent and ``leading_zeros`` against the per-bit
  priority encoder, exhaustively over small widths and at every power of two;
* the facts the shortcuts rely on (non-negative interpolations);
* the frame: the chunked, threaded ``render_model`` (shading every fragment, or only
  those the frame buffer keeps) against one piece, and the ``*_unchecked`` chain
  against the stage models' public functions chained as before, field by field.
No timing here: ``python -m model.bench`` measures the speed.
"""

import numpy as np
import pytest

from model.arctan import ArctanParams, arctan_lookup, arctan_model
from model.blend import blend_model
from model.bump import bump_model, bump_prepare, bump_unchecked
from model.cube_sampler import (
    CubeSamplerParams,
    cube_sampler_model,
    cube_sampler_prepare,
    cube_sampler_unchecked,
)
from model.cube_sampler import random_inputs as cube_random_inputs
from model.depth_framebuffer import DepthFramebufferParams, depth_framebuffer_model
from model.formats import (
    PHONG_N,
    _round_shift_general,
    bit_length,
    leading_zeros,
    round_half_up,
    round_shift,
    round_shift_by,
)
from model.lighting import LightingParams, lighting_model
from model.normalize import NormalizeParams
from model.perspective import (
    perspective_checked_state,
    perspective_model,
    perspective_unchecked,
)
from model.phong import PhongParams, phong_model, phong_table
from model.rasterizer import (
    _wrap,
    _wrap_top,
    rasterize_fragments,
    rasterize_plan,
    rasterizer_model,
)
from model.reflect import reflect_model
from model.render import (
    PipelineParams,
    _Frame,
    frame_inputs,
    render_model,
    shade_fragments,
)
from model.scene_file import load_scene
from model.texture_sampler import (
    TextureSamplerParams,
    texture_sampler_model,
    texture_sampler_prepare,
    texture_sampler_unchecked,
)

I64 = np.iinfo(np.int64)


def _edge_values() -> np.ndarray:
    vals = {0, 1, -1, I64.max, I64.min, I64.max - 1, I64.min + 1}
    for k in range(63):
        for d in (-1, 0, 1):
            vals |= {(1 << k) + d, -(1 << k) + d, (3 << k) // 2 + d, -((3 << k) // 2) + d}
    vals = {v for v in vals if I64.min <= v <= I64.max}
    return np.array(sorted(vals), dtype=np.int64)


def _values() -> np.ndarray:
    rng = np.random.default_rng(5)
    bits = rng.integers(0, 64, 20_000)
    rand = rng.integers(I64.min, I64.max, 20_000, dtype=np.int64, endpoint=True)
    rand >>= 63 - np.minimum(bits, 63)  # every magnitude
    return np.concatenate([_edge_values(), np.arange(-4100, 4100), rand])


@pytest.mark.parametrize("shift", range(63))
def test_round_shift_fast_path_scalar_shift(shift):
    x = _values()
    with np.errstate(over="ignore"):
        want = _round_shift_general(x, shift)
    for s in (shift, np.int64(shift), np.int32(shift), np.array(shift)):
        got = round_shift(x, s)
        assert got.dtype == np.int64
        np.testing.assert_array_equal(got, want)


def test_round_shift_fast_path_array_shift():
    x = _values()
    rng = np.random.default_rng(6)
    for hi in (1, 2, 17, 63):
        s = rng.integers(0, hi, x.size)
        np.testing.assert_array_equal(round_shift(x, s), _round_shift_general(x, s))
    # every (value, shift) pair of the edge values
    e = _edge_values()
    xx, ss = np.meshgrid(e, np.arange(63))
    np.testing.assert_array_equal(round_shift(xx, ss), _round_shift_general(xx, ss))
    # broadcasting a row of shifts against a matrix of values
    m = x[:600].reshape(20, 30)
    row = np.arange(30) % 63
    np.testing.assert_array_equal(round_shift(m, row), _round_shift_general(m, row))


def test_round_shift_fast_path_leaves_inputs_alone():
    x = np.array([5, -5, 6], dtype=np.int64)
    y = round_shift(x, 0)
    y[0] = 99
    assert x.tolist() == [5, -5, 6]
    round_shift(x, np.array([1, 2, 0]))
    assert x.tolist() == [5, -5, 6]


def test_round_shift_falls_back_where_the_fast_path_does_not_apply():
    # object arrays, 0-d values, other dtypes, and shifts outside [0, 62]
    big = np.array([(1 << 70) + (1 << 9), -((1 << 70) + (1 << 9))], dtype=object)
    assert round_shift(big, 10).tolist() == [(1 << 60) + 1, -((1 << 60) + 1)]
    assert int(round_shift(np.int64(-6), 2)) == int(_round_shift_general(np.int64(-6), 2)) == -2
    x32 = np.array([5, -6, 7], dtype=np.int32)
    np.testing.assert_array_equal(round_shift(x32, 1), _round_shift_general(x32, 1))
    x = np.array([1 << 62, -(1 << 62), 3], dtype=np.int64)
    np.testing.assert_array_equal(round_shift(x, 63), _round_shift_general(x, 63))
    s = np.array([63, 1, 0])
    np.testing.assert_array_equal(round_shift(x, s), _round_shift_general(x, s))
    # a shift array larger than x broadcasts x: the general path
    np.testing.assert_array_equal(round_shift(np.int64(7), np.array([1, 2])), [4, 2])


def test_bit_length_is_frexp_exponent_everywhere():
    x = np.concatenate([_values(), np.arange(-(1 << 20), 1 << 20)])
    want = np.frexp(x.astype(np.float64))[1]
    np.testing.assert_array_equal(bit_length(x), want)
    # and the true bit length below 2**53 (exact in float64)
    small = x[np.abs(x) < (1 << 53)]
    np.testing.assert_array_equal(bit_length(small), [abs(int(v)).bit_length() for v in small])


def _leading_zeros_loop(v, width):
    """The per-bit priority encoder the models used before (the definition)."""
    lz = np.full(v.shape, width, dtype=np.int64)
    for k in range(width):
        lz = np.where((v >> k) & 1 == 1, width - 1 - k, lz)
    return lz


@pytest.mark.parametrize("width", range(1, 15))
def test_leading_zeros_exhaustive_small_widths(width):
    # every code, and codes with bits above the width and negative ones (low bits count)
    v = np.arange(-(1 << (width + 2)), 1 << (width + 2), dtype=np.int64)
    np.testing.assert_array_equal(leading_zeros(v, width), _leading_zeros_loop(v, width))


@pytest.mark.parametrize("width", [17, 18, 19, 24, 32, 39, 40, 47, 53])
def test_leading_zeros_edge_and_random_wide(width):
    rng = np.random.default_rng(width)
    v = np.concatenate([_edge_values(), rng.integers(0, 1 << width, 50_000),
                        rng.integers(I64.min, I64.max, 5_000, dtype=np.int64)])
    np.testing.assert_array_equal(leading_zeros(v, width), _leading_zeros_loop(v, width))


def test_leading_zeros_width_limit():
    with pytest.raises(ValueError, match=r"width must be in \[1, 53\]"):
        leading_zeros(np.array([1]), 54)


@pytest.mark.parametrize("p", [NormalizeParams(), NormalizeParams(width=18),
                               NormalizeParams(width=19, with_length=True),
                               *(LightingParams(norm_index_bits=k).norm_l for k in (6, 8, 10))])
def test_rsqrt_interpolation_is_non_negative(p):
    """unit_components and length_outputs round |v_i| y and m1c y half-up: y >= 0 for
    every row at its largest dx (the interpolation decreases along a row)."""
    c0, c1 = p.table
    D = p.dx_bits
    assert (((c0 << D) - c1 * ((1 << D) - 1)) >> p.y_shift).min() >= 0


def test_phong_exp_interpolation_is_non_negative():
    """phong's t = (d0 << DE) - d1 de >= 0 (so its rounding is half-up)."""
    p = PhongParams()
    d0, d1 = p.tables[2:]
    assert ((d0 << p.exp_dx_bits) - d1 * ((1 << p.exp_dx_bits) - 1)).min() >= 0


def _public_chain(fi, frags):
    """shade_fragments as it was: each stage's public model, checks and all."""
    sp, st, mp = fi.params.stage_params(), fi.states, fi.maps
    f = perspective_model(sp["perspective"], frags, st["perspective"])
    f.update(bump_model(sp["bump"], f, st["bump"], mp["bump"]))
    f.update(reflect_model(sp["reflect"], {k: f[k] for k in ("nx", "ny", "nz", "ex", "ey",
                                                            "ez")}))
    f.update(texture_sampler_model(sp["texture"], f, st["texture"], mp["texture"]))
    for role in ("environment", "diffuse", "specular"):
        f.update(cube_sampler_model(sp[role], f, st[role], mp[role]))
    f.update(lighting_model(sp["lighting"], f, st["lighting"]))
    f.update(blend_model(sp["blend"], f, st["blend"]))
    return f


@pytest.fixture(scope="module", params=["default", "spheres", "hemispheres"])
def frame(request):
    sc = load_scene(f"scenes/{request.param}.toml")
    fi = frame_inputs(sc, PipelineParams.for_scene(sc))
    frags = rasterizer_model(fi.params.stage_params()["rasterizer"], fi.setup.records,
                             fi.states["rasterizer"])
    return fi, frags


def test_unchecked_chain_equals_public_chain(frame):
    fi, frags = frame
    sub = {k: v[::5] for k, v in frags.items()}  # every fifth fragment: a third of the time
    want = _public_chain(fi, sub)
    got = shade_fragments(fi, sub)
    assert set(got) == set(want)
    for k in want:
        assert got[k].dtype == np.int64, k
        np.testing.assert_array_equal(got[k], want[k], err_msg=k)


def test_chunks_threads_and_visible_only_do_not_change_the_frame(frame):
    """Every fragment shaded in one piece (as the hardware does) against chunks,
    threads, and shading only the fragments the frame buffer keeps."""
    fi, _ = frame
    ref, stats = render_model(fi, workers=1, chunk=1 << 22, visible_only=False)
    for workers, chunk, visible in ((2, 1000, False), (3, 4099, True), (1, 32768, True),
                                    (2, 1 << 22, True)):
        img, st = render_model(fi, workers=workers, chunk=chunk, visible_only=visible)
        np.testing.assert_array_equal(img, ref)
        assert st == stats


def test_fragments_by_number_and_partial_fields(frame):
    """rasterize_fragments by index, or with some planes only, and perspective with
    some planes only, give those fragments' fields exactly."""
    fi, frags = frame
    sp = fi.params.stage_params()
    rp, pp = sp["rasterizer"], sp["perspective"]
    plan = rasterize_plan(rp, fi.setup.records, fi.states["rasterizer"])
    num = np.unique(np.random.default_rng(9).integers(0, plan["count"], 3000))
    by_number, _ = rasterize_fragments(rp, plan, index=num)
    assert set(by_number) == set(frags)
    for k, v in by_number.items():
        np.testing.assert_array_equal(v, frags[k][num], err_msg=k)
    some, _ = rasterize_fragments(rp, plan, 100, 5100, planes=("q", "depth"),
                                  constants=False)
    assert set(some) == {"x", "y", "q", "depth"}
    for k, v in some.items():
        np.testing.assert_array_equal(v, frags[k][100:5100], err_msg=k)
    modes = perspective_checked_state(fi.states["perspective"])
    full = perspective_model(pp, {k: v[100:5100] for k, v in frags.items()},
                             fi.states["perspective"])
    part = perspective_unchecked(pp, some, modes, planes=("depth",))
    assert set(part) == {"x", "y", "depth"}
    for k, v in part.items():
        np.testing.assert_array_equal(v, full[k], err_msg=k)


def _mixed_state(rng):
    enable = rng.integers(0, 2, 8)
    enable[:2] = [0, 1]
    return {"enable": enable, "bilinear": rng.integers(0, 2, 8)}


@pytest.mark.parametrize("on", ["none", "all", "some"])
def test_map_stages_subsets_equal_public_models(on):
    """The samplers and the bump engine read the map only where the material enables
    it: same bits as the public models for none, all and some materials enabled."""
    rng = np.random.default_rng(11)
    n = 3000
    mat = {"none": np.zeros(n, np.int64), "all": np.ones(n, np.int64),
           "some": rng.integers(0, 8, n)}[on]
    state = _mixed_state(rng)
    cp = CubeSamplerParams(face_size=16)
    faces = rng.integers(0, 256, (6, 16, 16, 3))
    cin = {**cube_random_inputs(cp, rng, n), "material": mat}
    want = cube_sampler_model(cp, cin, state, faces)
    got = cube_sampler_unchecked(cp, cin, cube_sampler_prepare(cp, state, faces))
    for k in want:
        np.testing.assert_array_equal(got[k], want[k])
    tp = TextureSamplerParams(map_width=32, map_height=16)
    image = rng.integers(0, 256, (16, 32, 3))
    tin = {"u": rng.integers(-(1 << 17), 1 << 17, n), "v": rng.integers(-(1 << 17), 1 << 17, n),
           "material": mat}
    want = texture_sampler_model(tp, tin, state, image)
    got = texture_sampler_unchecked(tp, tin, texture_sampler_prepare(tp, state, image))
    for k in want:
        np.testing.assert_array_equal(got[k], want[k])
    sc = load_scene("scenes/default.toml")
    fi = frame_inputs(sc, PipelineParams.for_scene(sc))
    bp = fi.params.stage_params()["bump"]
    frags = rasterizer_model(fi.params.stage_params()["rasterizer"], fi.setup.records,
                             fi.states["rasterizer"])
    wc = perspective_model(fi.params.stage_params()["perspective"],
                           {k: v[:n] for k, v in frags.items()}, fi.states["perspective"])
    wc["material"] = mat
    want = bump_model(bp, wc, state, fi.maps["bump"])
    got = bump_unchecked(bp, wc, bump_prepare(bp, state, fi.maps["bump"]))
    for k in want:
        np.testing.assert_array_equal(got[k], want[k])


def test_frame_prepare_checks_the_maps():
    sc = load_scene("scenes/hemispheres.toml")
    fi = frame_inputs(sc, PipelineParams.for_scene(sc))
    fi.maps["environment"] = fi.maps["environment"][:, :-1]
    with pytest.raises(ValueError, match="cube map has shape"):
        _Frame(fi)


def test_round_half_up_and_round_shift_by():
    """The two shortcuts of round_shift for callers that know more: non-negative x
    (round_half_up) and a shift array known to be in range, 2**s shared (round_shift_by)."""
    x = _values()
    nonneg = x[(x >= 0) & (x < I64.max - (1 << 62))]
    for s in range(63):
        np.testing.assert_array_equal(round_half_up(nonneg, s), round_shift(nonneg, s))
    rng = np.random.default_rng(7)
    s = rng.integers(0, 63, x.size)
    np.testing.assert_array_equal(round_shift_by(x, s, 1 << s), _round_shift_general(x, s))


def test_tables_equal_the_models_they_tabulate():
    ap = ArctanParams()
    fmt = ap.input_format
    a = np.arange(fmt.min_code, fmt.max_code + 1)
    np.testing.assert_array_equal(arctan_lookup(ap).take(a - fmt.min_code),
                                  arctan_model(ap, {"a": a})["y"])
    pp = LightingParams().phong
    x = np.arange(pp.x_one + 1)
    for n in (0, 1, 7, 16, 128, 768, 1536, pp.n_max, PHONG_N.max_code):
        np.testing.assert_array_equal(phong_table(pp, n),
                                      phong_model(pp, {"x": x, "n": np.full(x.size, n)})["y"])


def test_depth_sort_is_lexsort():
    """A stable sort by address is the (address, arrival) order of the old lexsort."""
    rng = np.random.default_rng(8)
    addr = rng.integers(0, 300, 50_000)
    np.testing.assert_array_equal(np.argsort(addr, kind="stable"),
                                  np.lexsort((np.arange(addr.size), addr)))


def test_depth_framebuffer_chunk_without_a_passing_fragment():
    """A chunk (or frame) whose fragments all fail leaves the buffers alone."""
    p = DepthFramebufferParams(x_bits=2, y_bits=2)
    depth = np.full(p.pixels, 100, np.int64)
    color = np.arange(p.pixels, dtype=np.int64)
    frags = {"x": np.array([0, 1, 1]), "y": np.array([0, 0, 3]), "depth": np.array([100, 200, 101]),
             "red": np.array([1, 2, 3]), "green": np.array([4, 5, 6]), "blue": np.array([7, 8, 9])}
    out = depth_framebuffer_model(p, frags, depth, color)
    assert out["passed"].tolist() == [0, 0, 0]
    assert (out["depth_buffer"] == 100).all() and out["color_buffer"].tolist() == list(range(16))


@pytest.mark.parametrize("bits", [8, 9, 24, 40, 47, 48])
def test_rasterizer_wrap_top_is_wrap_then_shift(bits):
    """The fragments' planes: the top F of A wrapped bits, by two shifts."""
    x = _values()
    for top in sorted({4, bits // 2, bits - 1, bits}):
        np.testing.assert_array_equal(_wrap_top(x, bits, top), _wrap(x, bits) >> (bits - top))


def test_bench_cli(tmp_path, capsys):
    """python -m model.bench: --help, and one render's figures as JSON (no timing
    assertions)."""
    import json

    from model.bench import main
    with pytest.raises(SystemExit) as e:
        main(["--help"])
    assert e.value.code == 0 and "--out" in capsys.readouterr().out
    out = tmp_path / "bench.json"
    assert main(["scenes/hemispheres.toml", "-n", "1", "--warmup", "0", "--out", str(out)]) == 0
    r = json.loads(out.read_text())
    assert r["pixels"] == r["width"] * r["height"] > 0 and r["fragments"] > 0
    assert len(r["seconds"]) == 1
    assert r["pixels_per_second"] == pytest.approx(r["pixels"] / r["best_seconds"])
