import math

import numpy as np
import pytest

from model.formats import BUMP_MATRIX, DEPTH, POSITION, TEXCOORD
from model.perspective import PerspectiveParams, perspective_model, perspective_state
from model.rasterizer import PLANE_FORMAT, PLANES, RasterizerParams, rasterize, rasterizer_state
from model.scene import ATTRIBUTES, Camera, Light, Material, Mesh, Scene
from model.setup import GUARD_BAND, look_at, plane_values, setup_frame

P = RasterizerParams()
PP = PerspectiveParams()


# Scenes built directly (the TOML loader is another unit's)


def mesh(positions, *, texcoords=None, tangents=None, normals=None, material="m"):
    pos = np.asarray(positions, dtype=np.float64).reshape(-1, 3, 3)
    T = pos.shape[0]
    if normals is None:
        n = np.cross(pos[:, 1] - pos[:, 0], pos[:, 2] - pos[:, 0])
        normals = np.repeat(n[:, None, :], 3, axis=1)
    corners = np.array([[0.0, 0], [1, 0], [0, 1]])
    axes = np.array([[1.0, 0], [0, 1], [0, 0]])
    tex = np.tile(corners, (T, 1, 1)) if texcoords is None else texcoords
    tan = np.tile(axes, (T, 1, 1)) if tangents is None else tangents
    return Mesh(positions=pos, normals=np.asarray(normals, float), texcoords=np.asarray(tex),
                bumpcoords=np.asarray(tex) * 2, tangents=np.asarray(tan, float),
                colors=np.full((T, 3, 3), 0.25) + 0.5 * np.eye(3)[None], material=material)


def scene(meshes, *, width=64, height=48, near=0.1, far=100.0, fov=60.0, eye=(0, 0, 0),
          target=(0, 0, -1), up=(0, 1, 0), modes=None, materials=None, lights=()):
    cam = Camera(eye=np.array(eye, float), target=np.array(target, float),
                 up=np.array(up, float), fov_y_deg=fov, near=near, far=far)
    return Scene(camera=cam, width=width, height=height, meshes=list(meshes),
                 materials=materials or {"m": Material(bump_amplitude=0.5)},
                 lights=list(lights),
                 interpolation=modes or dict.fromkeys(ATTRIBUTES, "homogeneous"))


def raycast(sc, tri, dx=0.0, dy=0.0):
    """Float64 reference of one *unclipped* world triangle: for each pixel centre (+ an
    offset in pixels), the eye ray's hit (Moller-Trumbore): (mask, b1, b2, w)."""
    view = look_at(sc.camera.eye, sc.camera.target, sc.camera.up)
    p = np.asarray(tri, float) @ view[:3, :3].T + view[:3, 3]
    fy = 1 / math.tan(math.radians(sc.camera.fov_y_deg) / 2)
    sx = fy * sc.height / sc.width
    xs = (np.arange(sc.width) + 0.5 + dx) * 2 / sc.width - 1
    ys = 1 - (np.arange(sc.height) + 0.5 + dy) * 2 / sc.height
    d = np.stack(np.broadcast_arrays((xs / sx)[None, :], (ys / fy)[:, None], -1.0), axis=-1)
    e1, e2 = p[1] - p[0], p[2] - p[0]
    h = np.cross(d, e2)
    a = h @ e1
    with np.errstate(divide="ignore", invalid="ignore"):
        f = 1.0 / a
        s = -p[0]
        b1 = f * (h @ s)
        q = np.cross(s, e1)
        b2 = f * (d @ q)
        t = f * (q @ e2)
    mask = ((b1 >= 0) & (b2 >= 0) & (b1 + b2 <= 1) & (t >= sc.camera.near)
            & (t <= sc.camera.far) & np.isfinite(t))
    return mask, b1, b2, t


def ambiguous(sc, tri, delta=1 / 64):
    """Pixels whose centre is within ~delta pixels of the reference triangle's boundary."""
    base = raycast(sc, tri)[0]
    amb = np.zeros_like(base)
    for ox, oy in ((delta, 0), (-delta, 0), (0, delta), (0, -delta)):
        amb |= raycast(sc, tri, ox, oy)[0] != base
    return amb


def render(sc):
    fs = setup_frame(sc, P)
    frags, tri = rasterize(P, fs.records, fs.state)
    return fs, frags, tri


def random_eye_triangles(rng, n):
    """Triangles in eye space (camera at the origin looking down -z): crossing the near
    plane (vertices behind the eye too), crossing the guard band, at every depth."""
    tris = []
    for k in range(n):
        kind = k % 4
        if kind == 0:    # crosses the near plane: one or two vertices behind
            z = rng.uniform(-6, -0.3, 3)
            z[rng.integers(0, 3, rng.integers(1, 3))] = rng.uniform(-0.09, 3, 1)
            xy = rng.uniform(-2, 2, (3, 2))
        elif kind == 1:  # huge on screen: beyond the guard band
            z = rng.uniform(-3, -0.11, 3)
            xy = rng.uniform(-400, 400, (3, 2)) * np.abs(z)[:, None] / 10
        elif kind == 2:  # ordinary, on screen
            z = rng.uniform(-30, -0.5, 3)
            xy = rng.uniform(-0.6, 0.6, (3, 2)) * np.abs(z)[:, None]
        else:            # near and far at once (ground-plane like), partly beyond far
            z = np.array([-0.2, rng.uniform(-150, -20), rng.uniform(-150, -20)])
            xy = np.array([[rng.uniform(-0.1, 0.1), -0.1], [rng.uniform(-30, 30), -3],
                           [rng.uniform(-30, 30), -3]])
        tris.append(np.column_stack([xy, z]))
    return np.array(tris)


# (a) coverage of the clipped triangles against the unclipped float64 triangle


def test_clipping_keeps_the_visible_part():
    """Random triangles crossing the near plane, the far plane and the guard band: the
    union of the clipped pieces' fragments is the ray-cast coverage of the unclipped
    triangle, except at pixels within 1/64 pixel of its boundary; no pixel twice."""
    rng = np.random.default_rng(1)
    tris = random_eye_triangles(rng, 160)
    sc = scene([mesh(tris)])
    fs, frags, tri = render(sc)
    src = fs.source[tri]
    assert fs.stats["clipped"] > 60 and fs.stats["clip_triangles"] > fs.stats["clipped"]
    checked = mismatched = 0
    for t in range(len(tris)):
        got = np.zeros((sc.height, sc.width), dtype=np.int64)
        sel = src == t
        np.add.at(got, (frags["y"][sel], frags["x"][sel]), 1)
        assert got.max() <= 1, f"triangle {t}: a pixel drawn twice"
        want = raycast(sc, tris[t])[0]
        bad = (got == 1) != want
        amb = ambiguous(sc, tris[t])
        assert not (bad & ~amb).any(), f"triangle {t}: {int((bad & ~amb).sum())} pixels"
        checked += int(want.sum())
        mismatched += int(bad.sum())
    assert checked > 20_000
    assert mismatched < 0.002 * checked


def test_near_crossing_triangle_renders_without_garbage():
    """A triangle with a vertex behind the eye, seen at a grazing angle: every
    fragment's perspective-corrected value is within a few ulps of the exact value for
    the snapped triangle (the setup's float data), and close to the ray cast of the
    unclipped, unsnapped triangle (snapping moves a vertex by up to 1/512 pixel, which
    at a grazing angle moves depth and P by up to ~1e-3 of their value)."""
    tri = np.array([[-1.0, -0.5, -3.0], [1.5, -0.4, -2.0], [0.2, -0.3, 1.5]])
    uv = np.array([[0.1, 0.2], [0.9, 0.3], [0.4, 0.95]])
    for modes in (None, {**dict.fromkeys(ATTRIBUTES, "homogeneous"), "depth": "linear"}):
        sc = scene([mesh([tri], texcoords=uv[None])], modes=modes)
        fs, frags, rtri = render(sc)
        assert fs.stats["clipped"] == 1 and len(frags["x"]) > 200
        out = perspective_model(PP, frags, perspective_state(sc))
        assert not out["persp_clamped"].any()
        exact = plane_values(fs, rtri, frags["x"], frags["y"])
        for pl in ("u", "v", "px", "py", "pz", "nx", "ex", "cr"):
            fmt = PLANE_FORMAT[pl]
            assert np.abs(out[pl] - exact[pl] * 2.0 ** fmt.frac).max() < 2, pl
        dmax = 256 if modes is None else 1   # homogeneous depth: 18-bit products
        assert np.abs(out["depth"] - exact["depth"] * 2.0 ** 24).max() < dmax
        # against the ray cast of the original triangle
        mask, b1, b2, t = raycast(sc, tri)
        amb = ambiguous(sc, tri)
        ok = mask[frags["y"], frags["x"]] & ~amb[frags["y"], frags["x"]]
        assert ok.mean() > 0.95
        y, x = frags["y"][ok], frags["x"][ok]
        bu, bv = b1[y, x], b2[y, x]
        for i, name in enumerate("uv"):
            want = (1 - bu - bv) * uv[0, i] + bu * uv[1, i] + bv * uv[2, i]
            got = out[name][ok] * TEXCOORD.ulp + fs.tex_offset[rtri[ok], i]
            assert np.abs(got - want).max() < 2e-3, name
        w, n, f = t[y, x], sc.camera.near, sc.camera.far
        want = (w - n) / (f - n) if modes is None else f * (w - n) / ((f - n) * w)
        assert np.abs(out["depth"][ok] * DEPTH.ulp - want).max() < 1e-4
        pz = out["pz"][ok] * POSITION.ulp * 2.0 ** -fs.position_shift
        assert np.abs(pz / -w - 1).max() < 2e-3


def test_shared_edges_through_clipping():
    """A floor mesh from behind the eye to beyond the far plane and far past the guard
    band sideways: every pixel at most once, and the union is the ray-cast union."""
    xs = np.linspace(-400, 400, 9)
    zs = np.array([5.0, 0.05, -0.3, -2, -10, -60, -300, -400])
    tris = []
    for i in range(len(xs) - 1):
        for j in range(len(zs) - 1):
            a, b = (xs[i], -1, zs[j]), (xs[i + 1], -1, zs[j])
            c, d = (xs[i + 1], -1, zs[j + 1]), (xs[i], -1, zs[j + 1])
            tris += [[a, b, c], [a, c, d]]
    tris = np.array(tris)
    sc = scene([mesh(tris)], far=100.0)
    fs, frags, _ = render(sc)
    got = np.zeros((sc.height, sc.width), dtype=np.int64)
    np.add.at(got, (frags["y"], frags["x"]), 1)
    assert got.max() == 1
    want = np.zeros_like(got, dtype=bool)
    amb = np.zeros_like(want)
    for t in tris:
        want |= raycast(sc, t)[0]
        amb |= ambiguous(sc, t)
    assert want.sum() > 1000
    assert not (((got == 1) != want) & ~amb).any()
    assert fs.stats["behind_near"] > 0 and fs.stats["beyond_far"] > 0


# (b) properties of the setup


def test_drops_and_counts():
    ok = [[-1, -1, -5], [1, -1, -5], [0, 1, -5]]
    behind = [[-1, -1, 5], [1, -1, 5], [0, 1, 5]]
    far = [[-1, -1, -500], [1, -1, -500], [0, 1, -500]]
    aside = [[-900, -1, -1], [-800, -1, -1], [-850, 1, -1]]   # beyond the guard band
    flat = [[-1, -1, -5], [0, 0, -5], [1, 1, -5]]             # zero area
    sc = scene([mesh([ok, behind, far, aside, flat])])
    fs = setup_frame(sc, P)
    s = fs.stats
    assert (s["behind_near"], s["beyond_far"], s["outside_guard_band"]) == (1, 1, 1)
    assert s["degenerate"] == 1 and s["records"] == 1 and s["triangles"] == 5
    assert fs.source.tolist() == [0]


def test_back_faces_drawn_both_windings():
    tri = np.array([[-1, -1, -5], [1.3, -0.8, -4], [0.1, 1.2, -6.0]])
    a = render(scene([mesh([tri])]))[1]
    b = render(scene([mesh([tri[::-1]])]))[1]
    assert len(a["x"]) > 100
    assert set(zip(a["x"], a["y"], strict=True)) == set(zip(b["x"], b["y"], strict=True))


def test_vertex_values_and_scales():
    """N unit length, E = -P / (largest |P| of the triangle), P scaled by the frame's
    power of two (fitting POSITION, lights scaled the same), q_hat = 1 at each record's
    nearest vertex, the bump matrix on world axes with the amplitude folded in."""
    tris = np.array([[[-3, -1, -20], [2, -1, -30], [0, 2, -250]],
                     [[-1, -1, -2], [1, -1, -2], [0, 1, -3]]])
    light = Light(position=np.array([0.0, 0.0, -2.0, 1.0]))
    sun = Light(position=np.array([0.0, 1.0, 0.0, 0.0]))
    sc = scene([mesh(tris, normals=np.full((2, 3, 3), [0.0, 0.0, 3.0]))], far=1000.0,
               eye=(0, 0, 0), target=(0, 0, -1), lights=[light, sun])
    fs = setup_frame(sc, P)
    v = fs.values
    n = np.sqrt(v["nx"] ** 2 + v["ny"] ** 2 + v["nz"] ** 2)
    e = np.sqrt(v["ex"] ** 2 + v["ey"] ** 2 + v["ez"] ** 2)
    np.testing.assert_allclose(n, 1)
    np.testing.assert_allclose(e.max(axis=1), 1)
    assert (e <= 1 + 1e-12).all()
    p_len = np.sqrt(v["px"] ** 2 + v["py"] ** 2 + v["pz"] ** 2)
    for a in "xyz":  # E points from P to the eye, with one scale per triangle
        np.testing.assert_allclose(v[f"e{a}"], -v[f"p{a}"] / p_len.max(axis=1, keepdims=True))
    pmax = max(np.abs(v[k]).max() for k in ("px", "py", "pz"))
    assert 255 < pmax <= POSITION.max_code * POSITION.ulp
    assert fs.position_shift == 1   # |P| up to 250 -> 500
    np.testing.assert_allclose(fs.lights_eye[0], [0, 0, -4, 1])
    np.testing.assert_allclose(fs.lights_eye[1], [0, 1, 0, 0])
    np.testing.assert_allclose(v["q"].max(axis=1), 1.0)
    np.testing.assert_allclose(fs.q_scale * (1 / fs.w).max(axis=1), 1.0)
    # a rotated camera: A = amplitude * tangents, on world axes whatever the camera
    side = np.array([[[5, -1, -1], [5, -1, 1], [5, 1, 0]]])
    sc = scene([mesh(side)], eye=(0, 0, 0), target=(1, 0, 0))
    fs = setup_frame(sc, P)
    want = BUMP_MATRIX.from_float(0.5 * np.array([[1, 0], [0, 1], [0, 0.0]]))
    got = np.array([[fs.records[f"a{r}{c}"][0] for c in range(2)] for r in range(3)])
    np.testing.assert_array_equal(got, want)
    sc = scene([mesh(tris[1:])], materials={"m": Material(bump_amplitude=5.0)})
    assert setup_frame(sc, P).stats["bump_matrix_clamped"] == 2


def test_texcoords_moved_by_integers():
    """Texcoords far outside TEXCOORD's range: each triangle moved by an integer, so
    the WC u, v are the exact ones modulo 1."""
    tri = np.array([[-1, -1, -5], [1.3, -0.8, -4], [0.1, 1.2, -6.0]])
    tex = np.array([[[1000.1, -2000.7], [1000.9, -2000.2], [1001.4, -1999.6]]])
    sc = scene([mesh([tri], texcoords=tex)])
    fs, frags, _ = render(sc)
    assert fs.stats["clamped_values"] == 0
    np.testing.assert_array_equal(fs.tex_offset[0, :2], [1001, -2000])
    out = perspective_model(PP, frags, perspective_state(sc))
    mask, b1, b2, _ = raycast(sc, tri)
    y, x = frags["y"], frags["x"]
    exact = (1 - b1[y, x] - b2[y, x]) * tex[0, 0, 0] + b1[y, x] * tex[0, 1, 0] \
        + b2[y, x] * tex[0, 2, 0]
    got = out["u"] * TEXCOORD.ulp + 1001
    inside = mask[y, x] & ~ambiguous(sc, tri)[y, x]
    assert np.abs(got - exact)[inside].max() < 1e-3


def test_depth_modes_and_rasterizer_state():
    """Linear depth is z_ndc mapped to [0, 1]; homogeneous depth is (w - n)/(f - n)."""
    tri = np.array([[-1, -1, -0.5], [1, -1, -80], [0, 1, -3.0]])
    for mode in ("linear", "homogeneous"):
        sc = scene([mesh([tri])], near=0.25, far=100,
                   modes={**dict.fromkeys(ATTRIBUTES, "homogeneous"), "depth": mode})
        fs = setup_frame(sc, P)
        w, n, f = fs.w, 0.25, 100.0
        want = f * (w - n) / ((f - n) * w) if mode == "linear" else (w - n) / (f - n)
        np.testing.assert_allclose(fs.values["depth"], want, rtol=1e-12)
        assert fs.homogeneous["depth"] == (mode == "homogeneous")
        assert fs.state == rasterizer_state(sc)


def test_every_plane_in_range_at_vertices():
    fs = setup_frame(scene([mesh(random_eye_triangles(np.random.default_rng(3), 40))]), P)
    for pl in PLANES:
        assert np.abs(fs.plane_vertex[pl]).max() <= 1.0, pl


def test_guard_band_holds_every_vertex():
    fs = setup_frame(scene([mesh(random_eye_triangles(np.random.default_rng(4), 80))]), P)
    assert np.abs(fs.subpixel).max() <= GUARD_BAND * 256 + 1


# (c) bad input


def _bad(**kw):
    tri = [[-1, -1, -5], [1, -1, -5], [0, 1, -5]]
    base = {"meshes": [mesh([tri])]}
    base.update(kw)
    return base


@pytest.mark.parametrize("change, error, message", [
    (lambda s: setattr(s, "width", 5000), ValueError, r"width 5000 is outside \[1, 4096\]"),
    (lambda s: setattr(s, "height", 0), ValueError, r"height 0 is outside \[1, 4096\]"),
    (lambda s: setattr(s, "width", 64.0), TypeError, "width must be an int"),
    (lambda s: setattr(s.camera, "near", 0.0), ValueError, "near must be > 0"),
    (lambda s: setattr(s.camera, "far", 0.1), ValueError, "far .* must be greater than near"),
    (lambda s: setattr(s.camera, "fov_y_deg", 180.0), ValueError, "fov_y_deg must be in"),
    (lambda s: setattr(s.camera, "far", math.inf), ValueError, "far must be finite"),
    (lambda s: setattr(s.camera, "target", np.zeros(3)), ValueError, "eye and target coincide"),
    (lambda s: setattr(s.camera, "up", np.array([0, 0, 2.0])), ValueError, "parallel"),
    (lambda s: setattr(s.camera, "eye", np.zeros(2)), ValueError, "camera eye must be 3"),
    (lambda s: setattr(s.meshes[0], "material", "gold"), ValueError, "unknown material 'gold'"),
    (lambda s: s.interpolation.update(eye="perspective"), ValueError,
     "must be 'homogeneous' or 'linear'"),
    (lambda s: s.interpolation.update(spin="linear"), ValueError, "unknown attribute 'spin'"),
    (lambda s: s.materials.update({f"m{k}": Material() for k in range(8)}), ValueError,
     "9 materials"),
    (lambda s: setattr(s.meshes[0], "texcoords", np.zeros((1, 3, 3))), ValueError,
     r"texcoords has shape \(1, 3, 3\)"),
    (lambda s: s.meshes[0].positions.__setitem__((0, 0, 0), np.nan), ValueError,
     "positions holds a non-finite"),
])
def test_setup_rejects_bad_scenes(change, error, message):
    sc = scene(**_bad())
    sc.source = "bad.toml"
    change(sc)
    with pytest.raises(error, match=message):
        setup_frame(sc, P)


def test_bad_scene_message_names_the_source():
    sc = scene(**_bad(), width=9999)
    sc.source = "levels/one.toml"
    with pytest.raises(ValueError, match=r"^levels/one\.toml: width 9999"):
        setup_frame(sc, P)
