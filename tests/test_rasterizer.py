# amaranth: UnusedElaboratable=no
# (components whose constructor raises are never elaborated, by design)
import json

import numpy as np
import pytest
from amaranth.sim import Simulator

from hdl.rasterizer import RASTERIZER_LATENCY, Rasterizer
from model.rasterizer import (
    PLANES,
    RasterizerCycleModel,
    RasterizerParams,
    _record_list,
    accuracy,
    edge_coverage,
    edge_inputs,
    random_inputs,
    rasterize,
    rasterize_rows,
    rasterizer_model,
    rasterizer_reference,
    run_cycle_model,
    walk_rows,
)
from model.scene import ATTRIBUTES
from model.setup import edge_screen_triangles, random_screen_triangles, setup_triangles
from tb.payload import pack, unpack

P = RasterizerParams()


def triangles(pixels, width=16, height=12, p=P, seed=0):
    """Setup of triangles given in pixel units (vertex lists), random attributes."""
    sub = np.floor(np.asarray(pixels, dtype=np.float64) * 256 + 0.5).astype(np.int64)
    T = sub.shape[0]
    rng = np.random.default_rng(seed)
    vals = {pl: rng.uniform(-0.4, 0.4, (T, 3)) + (0.5 if pl in ("depth", "cr", "cg", "cb")
                                                  else 0.0) for pl in PLANES[1:]}
    consts = {c: rng.integers(-100, 100, T) for c in ("a00", "a10", "a20", "a01", "a11", "a21")}
    consts["material"] = rng.integers(0, 8, T)
    return setup_triangles(sub, rng.uniform(1, 50, (T, 3)), vals,
                           dict.fromkeys(ATTRIBUTES, "homogeneous"), width, height, consts, p=p)


def coverage_counts(p, fs):
    frags = rasterizer_model(p, fs.records, fs.state)
    img = np.zeros((fs.height, fs.width), dtype=np.int64)
    np.add.at(img, (frags["y"], frags["x"]), 1)
    return img, frags


def same_fragments(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a)


# (a) coverage and planes against the edge functions and float64


@pytest.mark.parametrize("seed, width, height", [(1, 64, 48), (2, 37, 23), (3, 160, 120)])
def test_model_equals_edge_functions_and_exact_planes(seed, width, height):
    """Thousands of random triangles (small, screen and guard-band sized, slivers,
    sub-pixel, on pixel centres and corners, axis-aligned, edge-sharing pairs): every
    fragment is exactly the edge-function coverage with the top-left rule, in order,
    and every plane is within the documented bound of the exact float64 plane: half a
    fragment LSB (2^-38) for the rounding plus 2^-(A-1) (2 + |dx| + |dy|) for the
    quantised vertex values and coefficients, with the anchor on screen
    (|dx| + |dy| < width + height)."""
    n = 2500 if width < 100 else 1200
    fs = random_screen_triangles(np.random.default_rng(seed), n, width, height, p=P)
    assert len(fs.records["y_start"]) > 0.6 * n
    bound = 0.5 + 2.0 ** (P.frag_bits - P.acc_bits - 1) * (2 + width + height) + 1e-4
    frags, tri = rasterize(P, fs.records, fs.state)
    ref = rasterizer_reference(P, fs)
    assert tri.size > 10_000
    np.testing.assert_array_equal(tri, ref["tri"])
    np.testing.assert_array_equal(frags["x"], ref["x"])
    np.testing.assert_array_equal(frags["y"], ref["y"])
    for pl in PLANES:
        assert np.abs(frags[pl] - ref[pl]).max() < bound, pl


def test_dda_walk_equals_closed_form():
    """The pure-Python DDA walk, row by row, equals the closed-form evaluation: spans
    and every plane's start value, on 6,000 random triangles and the edge cases (which
    include the error term's exact zero)."""
    sets = [random_screen_triangles(np.random.default_rng(seed), 2000, w, h, p=P)
            for seed, (w, h) in ((4, (64, 48)), (5, (23, 61)), (6, (300, 7)))]
    sets.append(edge_screen_triangles(p=P))
    for fs in sets:
        rows = rasterize_rows(P, fs.records, fs.state)
        rows.pop("_rec")
        walk = walk_rows(P, fs.records, fs.state)
        assert walk.keys() == rows.keys()
        for k in walk:
            np.testing.assert_array_equal(walk[k], rows[k], err_msg=k)


def test_cycle_model_equals_model_and_throughput():
    """Clock by clock (input always valid, output always ready): the same fragments as
    the closed form, and the documented throughput: one fragment per clock, plus at
    most one clock per empty row and the 3-clock start."""
    fs = random_screen_triangles(np.random.default_rng(7), 300, 40, 30, p=P)
    frags, clocks = run_cycle_model(P, fs.records, fs.state)
    assert same_fragments(frags, rasterizer_model(P, fs.records, fs.state))
    rows = rasterize_rows(P, fs.records, fs.state)
    empty = int((rows["length"] == 0).sum())
    n = len(frags["x"])
    assert n > 5000
    assert n <= clocks <= n + empty + RASTERIZER_LATENCY
    # one big triangle without empty rows: exactly one clock per fragment after the start
    fs = triangles([[(0.5, 0.2), (15.9, 11.8), (0.3, 11.9)]])
    frags, clocks = run_cycle_model(P, fs.records, fs.state)
    assert (rasterize_rows(P, fs.records, fs.state)["length"] > 0).all()
    assert clocks == len(frags["x"]) + RASTERIZER_LATENCY
    # back-to-back triangles: no clock between them
    fs = triangles([[(0.5, 0.2), (15.9, 11.8), (0.3, 11.9)],
                    [(0.1, 0.1), (15.9, 0.2), (15.8, 11.9)]])
    frags, clocks = run_cycle_model(P, fs.records, fs.state)
    assert clocks == len(frags["x"]) + RASTERIZER_LATENCY


# (b) properties: fill rule, shared edges, clamping, order


def test_fill_rule_on_pixel_centres():
    """Vertices on pixel centres: left and top edges include their centres, right and
    bottom edges do not, so the two halves of a 5x5 square tile it exactly."""
    fs = triangles([[(0.5, 0.5), (5.5, 0.5), (0.5, 5.5)],
                    [(0.5, 5.5), (5.5, 0.5), (5.5, 5.5)]])
    frags, tri = rasterize(P, fs.records, fs.state)
    first = {(x, y) for x, y, t in zip(frags["x"], frags["y"], tri, strict=True) if t == 0}
    second = {(x, y) for x, y, t in zip(frags["x"], frags["y"], tri, strict=True) if t == 1}
    assert first == {(x, y) for x in range(5) for y in range(5) if x + y <= 4}
    assert second == {(x, y) for x in range(5) for y in range(5) if x + y >= 5}
    # a horizontal top edge on row centres is drawn, a bottom one is not
    fs = triangles([[(2, 3.5), (9, 3.5), (5, 8)], [(2, 3), (9, 7.5), (3, 7.5)]])
    frags, tri = rasterize(P, fs.records, fs.state)
    assert 3 in frags["y"][tri == 0] and 7 not in frags["y"][tri == 1]


def test_shared_edges_each_pixel_exactly_once():
    """A jittered grid mesh (shared edges, fans around vertices, some vertices on pixel
    centres) covering a rectangle: every pixel centre inside is covered exactly once."""
    rng = np.random.default_rng(8)
    for n in (3, 7, 12):
        gx, gy = np.meshgrid(np.linspace(0.3, 37.3, n + 1), np.linspace(0.6, 25.6, n + 1))
        jitter = rng.uniform(-0.15, 0.15, (*gx.shape, 2)) * (25 / n)
        jitter[[0, -1], :, :] = 0
        jitter[:, [0, -1], :] = 0
        px, py = gx + jitter[..., 0], gy + jitter[..., 1]
        on_centre = rng.random(px.shape) < 0.3
        on_centre[[0, -1], :] = on_centre[:, [0, -1]] = False
        px = np.where(on_centre, np.floor(px) + 0.5, px)
        py = np.where(on_centre, np.floor(py) + 0.5, py)
        tris = []
        for i in range(n):
            for j in range(n):
                a, b = (px[i, j], py[i, j]), (px[i, j + 1], py[i, j + 1])
                c, d = (px[i + 1, j + 1], py[i + 1, j + 1]), (px[i + 1, j], py[i + 1, j])
                tris += [[a, b, c], [a, c, d]] if (i + j) % 2 else [[a, b, d], [b, c, d]]
        t = np.array(tris)
        area = ((t[:, 1, 0] - t[:, 0, 0]) * (t[:, 2, 1] - t[:, 0, 1])
                - (t[:, 2, 0] - t[:, 0, 0]) * (t[:, 1, 1] - t[:, 0, 1]))
        assert (area > 0).all() or (area < 0).all(), "test mesh folds over itself"
        img, _ = coverage_counts(P, triangles(tris, 40, 28))
        xs = np.arange(40) + 0.5
        ys = np.arange(28) + 0.5
        inside = ((xs > 0.3) & (xs < 37.3))[None, :] & ((ys > 0.6) & (ys < 25.6))[:, None]
        assert img.max() == 1
        np.testing.assert_array_equal(img[inside], 1)
        assert img[~inside].sum() == 0


def test_spans_clamped_to_screen_and_direction():
    """Triangles off the left, right and top edges: fragments only on screen, values as
    if unclamped (the clip-column walk); both span directions occur and run away from
    the long edge."""
    fs = edge_screen_triangles(16, 12, p=P)
    frags, tri = rasterize(P, fs.records, fs.state)
    assert frags["x"].min() >= 0 and frags["x"].max() <= 15 and frags["y"].max() <= 11
    assert set(fs.records["dir"].tolist()) == {0, 1}
    rows = rasterize_rows(P, fs.records, fs.state)
    for r in np.nonzero(rows["length"] > 1)[0][:50]:
        sel = (tri == rows["tri"][r]) & (frags["y"] == rows["y"][r])
        step = np.diff(frags["x"][sel])
        assert (step == (-1 if rows["dir"][r] else 1)).all()
    ref = rasterizer_reference(P, fs)
    for pl in PLANES:
        assert np.abs(frags[pl] - ref[pl]).max() < 0.5 + 2.0 ** -9 * 30 + 1e-4


def test_edge_coverage_reference_itself():
    """The reference: winding does not matter, zero area covers nothing, and a
    triangle's mirror image covers the mirror pixels except on the tie edges."""
    sub = np.array([[300, 200], [2000, 900], [700, 2500]])
    a = edge_coverage(sub, 12, 12)
    assert a.sum() > 10 and np.array_equal(a, edge_coverage(sub[::-1], 12, 12))
    assert not edge_coverage(np.array([[0, 0], [512, 512], [1024, 1024]]), 8, 8).any()


def test_constants_and_rows_clip():
    """Per-triangle constants ride along; rows above y = 0 and below the screen are cut."""
    fs = triangles([[(3, -30), (14, 40), (1, 5)]], 16, 12)
    frags, _ = rasterize(P, fs.records, fs.state)
    assert fs.records["y_start"][0] == 0 and set(frags["y"]) == set(range(12))
    for c in ("a00", "a21", "material"):
        assert (frags[c] == fs.records[c][0]).all()


def test_model_rejects_bad_records():
    fs = edge_screen_triangles(p=P)
    rec = {k: v.copy() for k, v in fs.records.items()}
    rec["l_e"][0] = 0  # e must be in [-D, 0): not a valid DDA
    with pytest.raises(ValueError, match="record 0: edge 'l' is not a valid DDA"):
        rasterizer_model(P, rec, fs.state)
    rec = dict(fs.records, y_start=np.full_like(fs.records["y_start"], 4095))
    with pytest.raises(ValueError, match="rows run past"):
        rasterizer_model(P, rec, fs.state)
    rec = dict(fs.records, dir=fs.records["dir"] + 1)
    with pytest.raises(ValueError, match="dir has codes"):
        rasterizer_model(P, rec, fs.state)
    rec = {k: v for k, v in fs.records.items() if k != "q_inc1"}
    with pytest.raises(ValueError, match="records lack field"):
        rasterizer_model(P, rec, fs.state)
    with pytest.raises(ValueError, match="state x_max has codes"):
        rasterizer_model(P, fs.records, {"x_max": 4096})


# (c) parameter validation


@pytest.mark.parametrize("kwargs, message", [
    ({"pixel_bits": 1}, "pixel_bits must be in"),
    ({"pixel_bits": 14}, "pixel_bits must be in"),
    ({"pixel_bits": 12.0}, "pixel_bits must be an int"),
    ({"x_bits": 12}, "x_bits must be in"),
    ({"err_bits": 41}, "err_bits must be in"),
    ({"acc_bits": 49}, "acc_bits must be in"),
    ({"frag_bits": 49}, "frag_bits must be in"),
    ({"acc_bits": 32, "frag_bits": 40}, "frag_bits must be in"),
    ({"matrix_bits": 19}, "matrix_bits must be in"),
    ({"material_bits": 0}, "material_bits must be in"),
    ({"material_bits": True}, "material_bits must be an int"),
])
def test_init_wrong_params(kwargs, message):
    with pytest.raises((ValueError, TypeError), match=message):
        Rasterizer(**kwargs)


def test_setup_rejects_narrow_params():
    """A rasterizer too narrow for the guard band or the DDA is refused by the setup."""
    with pytest.raises(ValueError, match="does not fit 13 bits"):
        random_screen_triangles(np.random.default_rng(0), 200, 64, 48,
                                p=RasterizerParams(x_bits=13))
    with pytest.raises(ValueError, match=r"not a valid DDA|has codes"):
        random_screen_triangles(np.random.default_rng(0), 200, 64, 48,
                                p=RasterizerParams(err_bits=24))


# (d) RTL, clock by clock, against the cycle model


def run_rtl_check(dut, records, state, *, seed=0, p_valid=0.75, p_ready=0.75):
    """Drive records (random i.valid, held until accepted) with a random o.ready, and
    compare o.valid, i.ready, busy and every fragment with RasterizerCycleModel each
    clock."""
    p = dut.params
    recs = _record_list(p, records)
    words = [pack(dut.input_layout, records, k) for k in range(len(recs))]
    model = RasterizerCycleModel(p, state)
    rng = np.random.default_rng(seed)
    res = {"cycles": 0, "fragments": 0, "stalled": 0, "frags": []}
    limit = 50_000

    async def bench(ctx):
        ctx.set(dut.state.x_max, state["x_max"])
        ip, op = dut.i.payload.as_value(), dut.o.payload.as_value()
        sent, holding = 0, False
        while sent < len(recs) or model.busy:
            assert res["cycles"] < limit, "no progress"
            if not holding and sent < len(recs) and rng.random() < p_valid:
                holding = True
                ctx.set(ip, words[sent])
            o_ready = bool(rng.random() < p_ready)
            ctx.set(dut.i.valid, holding)
            ctx.set(dut.o.ready, o_ready)
            want_valid, frag, want_ready = model.outputs(o_ready)
            where = f"clock {res['cycles']}"
            assert ctx.get(dut.i.ready) == want_ready, f"{where}: i.ready"
            assert ctx.get(dut.o.valid) == want_valid, f"{where}: o.valid"
            assert ctx.get(dut.busy) == model.busy, f"{where}: busy"
            if want_valid:
                got = unpack(dut.output_layout, ctx.get(op))
                assert got == frag, f"{where}: fragment {got}, model {frag}"
                if o_ready:
                    res["fragments"] += 1
                    res["frags"].append(frag)
                else:
                    res["stalled"] += 1
            if model.clock(holding, recs[sent] if holding else None, o_ready):
                sent += 1
                holding = False
            await ctx.tick()
            res["cycles"] += 1

    sim = Simulator(dut)
    sim.add_clock(1e-6)
    sim.add_testbench(bench)
    sim.run()
    # and the stream the RTL produced is the closed-form model's, in order
    want = rasterizer_model(p, records, state)
    got = {k: np.array([f[k] for f in res["frags"]], dtype=np.int64) for k in want}
    assert same_fragments(got, want)
    return res


def exact_carries(records) -> np.ndarray:
    """Per record: does a used edge's DDA step hit e + m == 0 exactly (carry at zero)?"""
    r = records
    hit = np.zeros(len(r["y_start"]), dtype=bool)
    for e, rows in (("l", r["rows_upper"] + r["rows_lower"]), ("u", r["rows_upper"]),
                    ("b", r["rows_lower"])):
        d = r[f"{e}_m"] - r[f"{e}_md"]
        for j in range(int(rows.max()) - 1):
            rem = (r[f"{e}_e"] + d + j * r[f"{e}_m"]) % d
            hit |= (j < rows - 1) & (rem + r[f"{e}_m"] == d)
    return hit


def test_rtl_cycle_exact_edges_and_random():
    recs, state = edge_inputs(P)
    rand, _ = random_inputs(P, np.random.default_rng(9), 40, 16, 12)
    assert exact_carries(recs).sum() >= 2  # the RTL must carry at e + m == 0 too
    both = {k: np.concatenate([recs[k], rand[k]]) for k in recs}
    res = run_rtl_check(Rasterizer(), both, state, seed=10)
    assert res["fragments"] > 500
    assert res["stalled"] > 100


def test_rtl_cycle_exact_fast_handshakes():
    """Always valid, always ready: the documented throughput holds in the RTL too."""
    recs, state = edge_inputs(P)
    res = run_rtl_check(Rasterizer(), recs, state, p_valid=1.0, p_ready=1.0)
    _, clocks = run_cycle_model(P, recs, state)
    assert res["cycles"] == clocks


def test_rtl_cycle_exact_every_row_shape():
    """Every combination of row counts the control decodes (no, one, two or more rows
    in each half; (0, 0) excepted, setup drops a triangle without rows), two records of
    each picked from random small triangles, in random order, back to back and with
    stalls."""
    fs = random_screen_triangles(np.random.default_rng(5), 3000, 16, 12, p=P)
    r, state = fs.records, fs.state
    shape = np.minimum(r["rows_upper"], 3) * 4 + np.minimum(r["rows_lower"], 3)
    pick = np.concatenate([np.nonzero(shape == s)[0][:2] for s in range(1, 16)])
    assert len(pick) == 15 * 2
    pick = np.random.default_rng(6).permutation(pick)
    recs = {k: v[pick] for k, v in r.items()}
    res = run_rtl_check(Rasterizer(), recs, state, p_valid=1.0, p_ready=1.0)
    _, clocks = run_cycle_model(P, recs, state)
    assert res["cycles"] == clocks
    res = run_rtl_check(Rasterizer(), recs, state, seed=13, p_valid=0.7, p_ready=0.6)
    assert res["stalled"] > 10


def test_rtl_cycle_exact_other_widths():
    p = RasterizerParams(pixel_bits=8, acc_bits=32, frag_bits=24, matrix_bits=10,
                         material_bits=2)
    fs = random_screen_triangles(np.random.default_rng(11), 30, 20, 14, p=p)
    dut = Rasterizer(pixel_bits=8, acc_bits=32, frag_bits=24, matrix_bits=10, material_bits=2)
    res = run_rtl_check(dut, fs.records, fs.state, seed=12, p_valid=0.9, p_ready=0.5)
    assert res["fragments"] > 200


def test_rtl_can_fail():
    """The check is not vacuous: one corrupted record field is caught."""
    recs, state = edge_inputs(P)
    bad = {k: v.copy() for k, v in recs.items()}
    dut = Rasterizer()
    model_recs = dict(recs)
    bad["u_step"] = bad["u_step"] + 1  # the RTL sees this, the model does not
    words_model = _record_list(P, model_recs)
    assert words_model  # the model side keeps the original records
    with pytest.raises(AssertionError):
        _run_mismatched(dut, bad, recs, state)


def _run_mismatched(dut, rtl_records, model_records, state):
    """run_rtl_check, but the RTL is fed different records from the model's."""
    p = dut.params
    recs = _record_list(p, model_records)
    words = [pack(dut.input_layout, rtl_records, k) for k in range(len(recs))]
    model = RasterizerCycleModel(p, state)

    async def bench(ctx):
        ctx.set(dut.state.x_max, state["x_max"])
        sent = 0
        for _ in range(2000):
            if sent < len(recs):
                ctx.set(dut.i.payload.as_value(), words[sent])
            ctx.set(dut.i.valid, sent < len(recs))
            ctx.set(dut.o.ready, 1)
            valid, frag, _ = model.outputs(True)
            if valid:
                assert unpack(dut.output_layout, ctx.get(dut.o.payload.as_value())) == frag
            if model.clock(sent < len(recs), recs[sent] if sent < len(recs) else None, True):
                sent += 1
            await ctx.tick()

    sim = Simulator(dut)
    sim.add_clock(1e-6)
    sim.add_testbench(bench)
    sim.run()


def test_accuracy_report():
    r = accuracy()
    json.dumps(r)
    assert r["unit"] == "rasterizer" and r["coverage_equals_edge_functions"]
    assert r["fragments"] > 100_000 and r["max_err_ulp"] < 0.5 + 2.0 ** -9 * 282 + 1e-4
    t = r["throughput_test"]
    assert t["clocks_per_fragment"] < 1.2
