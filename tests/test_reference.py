import math
import time
from pathlib import Path

import numpy as np
import pytest

from model import maps, meshes
from model.reference import (
    COLOR_MAX,
    _shade,
    coverage,
    image_error,
    perspective_matrix,
    psnr,
    render_reference,
    sample_cube,
    to_uint8,
    view_matrix,
)
from model.scene import ATTRIBUTES, Camera, CubeMap, Light, Material, Scene
from model.scene_file import load_scene

SCENES = Path(__file__).resolve().parent.parent / "scenes"


def camera(eye, target=(0, 0, 0), up=(0, 1, 0), fov=60.0, near=0.5, far=100.0):
    return Camera(eye=np.array(eye, dtype=np.float64), target=np.array(target, np.float64),
                  up=np.array(up, np.float64), fov_y_deg=fov, near=near, far=far)


def scene(cam, mesh_list, materials, lights=(), size=(32, 32), **kw):
    return Scene(camera=cam, width=size[0], height=size[1], meshes=list(mesh_list),
                 materials=materials, lights=list(lights), **kw)


def unlit(color=(1, 1, 1), **kw):
    """base = emission only (no ambient, no diffuse)."""
    return Material(emission=np.array(color, np.float64), ambient=np.zeros(3),
                    diffuse=np.zeros(3), **kw)


TOP_DOWN = camera((0, 5, 0), up=(0, 0, -1), fov=60.0)


def test_flat_lit_plane_is_one_exact_colour():
    """Directional light, no specular: every pixel of the plane is the closed-form
    OpenGL colour, and the image is fully covered."""
    ldir = np.array([1.0, 2.0, 0.5])
    light = Light(position=np.append(ldir, 0.0), ambient=np.array([0.1, 0.05, 0.0]),
                  diffuse=np.array([0.9, 0.8, 0.7]))
    mat = Material(ambient=np.array([0.2, 0.3, 0.4]), diffuse=np.array([0.5, 0.6, 0.7]))
    ga = np.array([0.2, 0.1, 0.3])
    s = scene(TOP_DOWN, [meshes.plane(20, 3, material="m")], {"m": mat}, [light],
              global_ambient=ga, background=np.array([1, 2, 3], np.uint8))
    img, mask = render_reference(s)
    nl = ldir[1] / np.linalg.norm(ldir)
    want = ga * mat.ambient + light.ambient * mat.ambient + nl * light.diffuse * mat.diffuse
    assert mask.all()
    assert np.abs(img - want).max() < 1e-12
    assert (to_uint8(img) == to_uint8(want)).all()
    # nothing drawn: the background
    empty, none = render_reference(scene(TOP_DOWN, [], {"m": mat}, [light],
                                         background=np.array([1, 2, 3], np.uint8)))
    assert not none.any() and np.allclose(empty, np.array([1, 2, 3]) / 255)


def uniform_cube(colors, size=4):
    faces = np.empty((6, size, size, 3), dtype=np.uint8)
    for f, c in enumerate(colors):
        faces[f] = c
    return CubeMap(faces=faces)


FACE_COLOURS = [(200, 0, 0), (0, 200, 200), (10, 200, 30), (90, 60, 20), (0, 0, 250),
                (250, 0, 250)]


@pytest.mark.parametrize("filt", ["nearest", "bilinear"])
def test_mirror_plane_reflects_the_sky_face(filt):
    """Looking straight down at a perfect mirror (no lighting): every R has +y as its
    major axis (at most 39 degrees from the normal), so the image is the +Y face."""
    mat = Material(ambient=np.zeros(3), diffuse=np.zeros(3), environment="c",
                   reflectivity=1.0, filter=filt)
    s = scene(TOP_DOWN, [meshes.plane(20, 2, material="m")], {"m": mat},
              cube_maps={"c": uniform_cube(FACE_COLOURS)})
    img, mask = render_reference(s)
    assert mask.all()
    assert (to_uint8(img) == FACE_COLOURS[2]).all()
    # half reflective: half the colour
    mat.reflectivity = 0.5
    half, _ = render_reference(s)
    assert np.allclose(half, np.array(FACE_COLOURS[2]) / 255 / 2)


def tri_mesh(points, material, color=(1, 1, 1)):
    return meshes.triangles(points, material=material, color=color)


FRONT = camera((0, 0, 5), fov=40.0)


@pytest.mark.parametrize("order", [(0, 1), (1, 0)])
def test_depth_ordering(order):
    near = tri_mesh([[-1, -1, 0.5], [1, -1, 0.5], [0, 1, 0.5]], "red")
    far = tri_mesh([[-2, -0.5, -1], [2, -0.5, -1], [0, 2, -1]], "blue")
    mats = {"red": unlit((1, 0, 0)), "blue": unlit((0, 0, 1))}
    objs = [near, far]
    s = scene(FRONT, [objs[k] for k in order], mats, size=(48, 48))
    img, mask = render_reference(s)
    u8 = to_uint8(img)
    red = np.all(u8 == [255, 0, 0], axis=-1) & mask
    blue = np.all(u8 == [0, 0, 255], axis=-1) & mask
    assert red.sum() > 100 and blue.sum() > 100
    # the near triangle alone covers exactly the red pixels
    _, mask_near = render_reference(scene(FRONT, [near], mats, size=(48, 48)))
    assert np.array_equal(red, mask_near)
    assert np.array_equal(red | blue, mask)


def test_equal_depth_keeps_the_first_triangle():
    a = tri_mesh([[-1, -1, 0], [1, -1, 0], [0, 1, 0]], "a")
    b = tri_mesh([[-1, -1, 0], [1, -1, 0], [0, 1, 0]], "b")
    mats = {"a": unlit((1, 0, 0)), "b": unlit((0, 1, 0))}
    img, mask = render_reference(scene(FRONT, [a, b], mats))
    assert mask.sum() > 100 and np.all(to_uint8(img)[mask] == [255, 0, 0])


def count_cover(tris, w, h):
    count = np.zeros((h, w), dtype=np.int64)
    for t in tris:
        rows, cols, lam = coverage(t, w, h)
        np.add.at(count, (rows, cols), 1)
        if rows.size:
            assert np.allclose(lam.sum(axis=1), 1)
            assert lam.min() >= -1e-12
    return count


def test_fill_rule_top_left():
    """Square [2.5, 6.5]^2 (edges through pixel centres), two triangles: the left and
    top edges' pixels are in, the right and bottom ones out, the diagonal's once."""
    a, b, c, d = (2.5, 2.5), (6.5, 2.5), (6.5, 6.5), (2.5, 6.5)
    for tris in ([(a, b, c), (a, c, d)], [(a, c, b), (a, d, c)], [(a, b, d), (b, c, d)]):
        count = count_cover([np.array(t) for t in tris], 10, 10)
        want = np.zeros((10, 10), dtype=np.int64)
        want[2:6, 2:6] = 1
        assert np.array_equal(count, want)


def test_fill_rule_shared_edges_cover_once():
    """A jittered grid of vertices on the 1/256 sub-pixel grid, some exactly on pixel
    centres, triangulated with both diagonals: every pixel whose centre is inside the
    outer square is covered exactly once, none twice."""
    rng = np.random.default_rng(7)
    n, w = 9, 40
    xs = np.linspace(1.3, 37.7, n)
    gx, gy = np.meshgrid(xs, xs)
    jitter = rng.integers(-300, 300, size=(2, n, n)) / 256
    inner = np.zeros((n, n), dtype=bool)
    inner[1:-1, 1:-1] = True
    px = np.where(inner, np.round(gx + jitter[0] - 0.5) + 0.5, gx)   # pixel centres
    py = np.where(inner, gy + jitter[1], gy)
    snap = rng.random((n, n)) < 0.5
    px = np.where(inner & ~snap, np.round((gx + jitter[0]) * 256) / 256, px)
    tris = []
    for i in range(n - 1):
        for j in range(n - 1):
            p = [(px[i, j], py[i, j]), (px[i, j + 1], py[i, j + 1]),
                 (px[i + 1, j + 1], py[i + 1, j + 1]), (px[i + 1, j], py[i + 1, j])]
            if (i + j) % 2:
                tris += [(p[0], p[1], p[2]), (p[0], p[2], p[3])]
            else:
                tris += [(p[0], p[1], p[3]), (p[1], p[2], p[3])]
    count = count_cover([np.array(t) for t in tris], w, w)
    centres = np.arange(w) + 0.5
    inside = (centres > xs[0]) & (centres < xs[-1])
    assert count.max() == 1
    assert (count[np.ix_(inside, inside)] == 1).all()
    assert count[~inside, :].sum() == 0 and count[:, ~inside].sum() == 0


def pixel_rays(cam, w, h):
    """World-space ray directions through every pixel centre (h, w, 3)."""
    t = math.tan(math.radians(cam.fov_y_deg) / 2)
    x = ((np.arange(w) + 0.5) / w * 2 - 1) * t * w / h
    y = (1 - (np.arange(h) + 0.5) / h * 2) * t
    d = np.stack(np.broadcast_arrays(x[None, :], y[:, None], -np.ones((h, 1))), -1)
    rot = view_matrix(cam)[:3, :3]
    return d @ rot                       # eye-to-world rotation = transpose of view's


def test_homogeneous_interpolation_is_perspective_correct():
    """Vertex colours interpolated homogeneously equal the colour at the 3-D point where
    each pixel's ray meets the triangle; linear interpolation does not."""
    cam = camera((0.5, 1.0, 3.0), target=(0, 0, -2), fov=50.0)
    p = np.array([[-2.0, -1.0, 1.0], [2.0, -1.0, -6.0], [-1.0, 2.0, -4.0]])
    mesh = meshes.triangles(p, material="m", colors=np.eye(3))
    mat = Material(ambient=np.ones(3), diffuse=np.zeros(3))   # base = global ambient = 1
    s = scene(cam, [mesh], {"m": mat}, size=(64, 48), global_ambient=np.ones(3))
    img, mask = render_reference(s)
    assert mask.sum() > 500
    rays = pixel_rays(cam, 64, 48)[mask]
    n = np.cross(p[1] - p[0], p[2] - p[0])
    t = ((p[0] - cam.eye) @ n) / (rays @ n)
    hit = cam.eye + t[:, None] * rays
    # 3-D barycentrics of the hit points
    m = np.stack([p[0] - p[2], p[1] - p[2]], axis=1)
    ab = np.linalg.lstsq(m, (hit - p[2]).T, rcond=None)[0].T
    bary = np.stack([ab[:, 0], ab[:, 1], 1 - ab.sum(1)], axis=1)
    assert np.abs(img[mask] - bary).max() < 1e-9
    s.interpolation = dict.fromkeys(ATTRIBUTES, "homogeneous") | {"color": "linear"}
    lin, mask2 = render_reference(s)
    assert np.array_equal(mask, mask2)
    assert np.abs(lin[mask] - bary).max() > 0.05
    # linear = the screen-space barycentrics of the projected vertices
    clip = np.c_[p, np.ones(3)] @ (perspective_matrix(cam, 64 / 48) @ view_matrix(cam)).T
    xy = np.stack([(clip[:, 0] / clip[:, 3] + 1) * 32, (1 - clip[:, 1] / clip[:, 3]) * 24], 1)
    rows, cols, lam = coverage(xy, 64, 48)
    assert np.abs(lin[rows, cols] - lam).max() < 1e-9


def test_near_plane_clipping():
    """A textured floor running under the camera (crossing the near plane) looks the
    same drawn as 2 triangles (clipped) or as 32 x 32 quads (mostly not)."""
    cam = camera((0, 1, 0), target=(0, 0.2, -3), fov=60.0, near=0.5)
    mat = Material(ambient=np.ones(3), diffuse=np.zeros(3), texture="t", filter="nearest")
    tex = {"t": maps.checker(64, 8, 1.0, 0.0)}
    imgs = []
    for sub in (1, 32):
        floor = meshes.plane(40, sub, material="m", texcoord_scale=8)
        s = scene(cam, [floor], {"m": mat}, size=(64, 64), global_ambient=np.ones(3),
                  textures=tex)
        img, mask = render_reference(s)
        assert np.isfinite(img).all()
        assert mask[40:].all()                      # the floor fills the lower part
        imgs.append((to_uint8(img), mask))
    assert np.array_equal(imgs[0][1], imgs[1][1])
    err = image_error(imgs[0][0], imgs[1][0])
    assert err["differing_pixels"] <= 8          # texel-boundary rounding at most


def test_constant_bump_tilts_the_normal():
    """A bump map of constant (du, dv) = (0.5, -0.25) with amplitude 1 on a plane: N' =
    (0, 1, 0) + 0.5 (+x) - 0.25 (+z), so the diffuse term is N'^.L^ exactly."""
    bump = np.zeros((4, 4, 2), dtype=np.int8)
    bump[..., 0], bump[..., 1] = 64, -32
    ldir = np.array([1.0, 1.0, 0.3])
    light = Light(position=np.append(ldir, 0.0))
    for filt in ("nearest", "bilinear"):
        mat = Material(ambient=np.zeros(3), diffuse=np.ones(3), bump="b", bump_amplitude=1.0,
                       filter=filt)
        s = scene(TOP_DOWN, [meshes.plane(20, 1, material="m", bumpcoord_scale=3)],
                  {"m": mat}, [light], bump_maps={"b": bump}, global_ambient=np.zeros(3))
        img, mask = render_reference(s)
        nprime = np.array([0.5, 1.0, -0.25])
        want = nprime @ ldir / np.linalg.norm(nprime) / np.linalg.norm(ldir)
        assert mask.all() and np.abs(img - want).max() < 1e-12
        mat.bump_amplitude = 0.5
        img, _ = render_reference(s)
        nprime = np.array([0.25, 1.0, -0.125])
        want = nprime @ ldir / np.linalg.norm(nprime) / np.linalg.norm(ldir)
        assert np.abs(img - want).max() < 1e-12


def fragment(n, e, p):
    one = lambda v: np.array([v], dtype=np.float64)  # noqa: E731
    return {"n": one(n), "e": one(e), "p": one(p), "tex": np.zeros((1, 2)),
            "bump": np.zeros((1, 2)), "c": np.ones((1, 3)), "depth": np.zeros((1, 1))}


def by_hand(mat, lights, ga, n, e, p):
    """pipeline.md step 5 'directphong' and step 6, one fragment, plain Python."""
    def unit(v):
        v = np.asarray(v, dtype=np.float64)
        return v / math.sqrt(v @ v)
    nn, ee = np.asarray(n, np.float64), np.asarray(e, np.float64)
    r = 2 * nn * (nn @ ee) - (nn @ nn) * ee
    nh, rh = unit(nn), unit(r)
    base = mat.emission + ga * mat.ambient
    spec = np.zeros(3)
    for lt in lights:
        if lt.position[3] == 0:
            lh, att = unit(lt.position[:3]), 1.0
        else:
            lv = lt.position[:3] - np.asarray(p, np.float64)
            d = math.sqrt(lv @ lv)
            lh = lv / d
            k0, k1, k2 = lt.attenuation
            att = 1 / (k0 + k1 * d + k2 * d * d)
        spot = 1.0
        if lt.spot_cutoff_deg != 180:
            c = -(lh @ unit(lt.spot_direction))
            spot = c ** lt.spot_exponent if c >= math.cos(math.radians(lt.spot_cutoff_deg)) \
                else 0.0
        diff = max(nh @ lh, 0.0)
        sp = max(rh @ lh, 0.0) ** mat.shininess if diff > 0 else 0.0
        base = base + att * spot * (lt.ambient * mat.ambient + diff * lt.diffuse * mat.diffuse)
        spec = spec + att * spot * sp * lt.specular * mat.specular
    return np.clip(np.clip(base, 0, COLOR_MAX) + np.clip(spec, 0, COLOR_MAX), 0, 1)


def test_directphong_lighting_by_hand():
    mat = Material(emission=np.array([0.01, 0.02, 0.0]), ambient=np.array([0.2, 0.1, 0.3]),
                   diffuse=np.array([0.5, 0.4, 0.3]), specular=np.array([0.6, 0.7, 0.8]),
                   shininess=20.0)
    lights = [
        Light(position=np.array([1.0, 3.0, 2.0, 1.0]), ambient=np.full(3, 0.05),
              diffuse=np.array([0.9, 0.8, 0.7]), attenuation=(1.0, 0.1, 0.02)),
        Light(position=np.array([0.0, 1.0, 1.0, 0.0]), diffuse=np.full(3, 0.3),
              specular=np.full(3, 0.5)),
        Light(position=np.array([0.2, 4.0, 0.0, 1.0]), spot_direction=np.array([0, -1.0, 0]),
              spot_cutoff_deg=30.0, spot_exponent=5.0),
        Light(position=np.array([3.0, 0.5, 0.0, 1.0]), spot_direction=np.array([0, -1.0, 0]),
              spot_cutoff_deg=10.0, spot_exponent=2.0),                 # outside its cone
    ]
    ga = np.array([0.1, 0.1, 0.1])
    s = scene(TOP_DOWN, [], {"m": mat}, lights, global_ambient=ga)
    rng = np.random.default_rng(3)
    for _ in range(50):
        n = rng.normal(size=3) * 0.3 + [0, 1, 0]
        e = rng.normal(size=3) * 0.5 + [0, 1, 1]
        p = rng.normal(size=3) * 0.5
        got = _shade(s, mat, fragment(n, e, p), np.zeros((1, 3, 2)), None)[0]
        assert np.abs(got - by_hand(mat, lights, ga, n, e, p)).max() < 1e-12


def test_specular_needs_diffuse_and_zero_exponent():
    """spec_i = 0 where N.L <= 0 even if R.L > 0; shininess 0 gives 0**0 = 1."""
    light = Light(position=np.array([0.0, -1.0, 0.2, 0.0]), diffuse=np.zeros(3))
    mat = Material(ambient=np.zeros(3), diffuse=np.zeros(3), specular=np.ones(3),
                   shininess=0.0)
    s = scene(TOP_DOWN, [], {"m": mat}, [light], global_ambient=np.zeros(3))
    # N.L < 0 (light from below), R points down toward the light
    f = fragment([0, 1, 0], [0, -1, 0.1], [0, 0, 0])
    assert np.all(_shade(s, mat, f, np.zeros((1, 3, 2)), None) == 0)
    light.position = np.array([0.0, 1.0, 0.2, 0.0])
    f = fragment([0, 1, 0], [1, 0.01, 0], [0, 0, 0])             # R.L < 0 but N.L > 0
    assert np.all(_shade(s, mat, f, np.zeros((1, 3, 2)), None) == 1)


def test_reflectance_mode():
    """'reflectance': base = emission + ga ma + D md with D = diffcube(N'), spec =
    speccube(R) ms, the cubes of maps.reflectance_cubes."""
    light = Light(position=np.array([0.3, 1.0, 0.2, 0.0]), diffuse=np.full(3, 0.7),
                  specular=np.full(3, 0.9))
    mat = Material(ambient=np.full(3, 0.2), diffuse=np.array([0.9, 0.5, 0.2]),
                   specular=np.full(3, 0.4), shininess=8.0)
    ga = np.full(3, 0.1)
    s = scene(TOP_DOWN, [meshes.plane(20, 1, material="m")], {"m": mat}, [light],
              global_ambient=ga, lighting="reflectance")
    img, mask = render_reference(s, reflectance_size=32)
    diff, spec = maps.reflectance_cubes(s, 32)
    d = sample_cube(diff.faces / 255.0, np.array([[0, 1.0, 0]]), "bilinear")[0]
    base = ga * mat.ambient + d * mat.diffuse
    assert mask.all()
    # the plane's N' is +y everywhere: the base term is constant, spec varies with R
    sp = img - base
    assert sp.min() >= -1e-12 and sp.max() > 0.05
    # the pixel under the camera looks (nearly) straight down: R ~ +y
    want = base + sample_cube(spec.faces / 255.0, np.array([[0, 1.0, 0]]),
                              "bilinear")[0] * mat.specular
    assert np.abs(img[16, 16] - want).max() < 0.02


def test_subpixel_snapping_changes_only_edges():
    s = load_scene(SCENES / "default.toml")
    s.width = s.height = 96
    a, ma = render_reference(s)
    b, mb = render_reference(s, subpixel_bits=8)
    assert (ma != mb).sum() <= 10
    err = image_error(to_uint8(a), to_uint8(b))
    assert err["psnr_db"] > 35


def test_default_scene_full_size():
    """The main scene at its own size, in well under a minute; a busy image."""
    s = load_scene(SCENES / "default.toml")
    t0 = time.perf_counter()
    img, mask = render_reference(s)
    dt = time.perf_counter() - t0
    assert dt < 30
    assert img.shape == (s.height, s.width, 3) and s.width >= 512
    assert 0.4 < mask.mean() < 0.95
    u8 = to_uint8(img)
    assert len(np.unique(u8.reshape(-1, 3), axis=0)) > 5000
    # the mirror floor: no pixel of it is the flat background
    assert not np.all(u8[-1] == s.background)


def test_image_error_and_psnr():
    a = np.zeros((4, 5, 3), dtype=np.uint8)
    b = a.copy()
    assert psnr(a, b) == math.inf
    assert image_error(a, b) == {"psnr_db": math.inf, "max_abs": 0, "mean_abs": 0.0,
                                 "differing_pixels": 0, "pixels_over_4": 0,
                                 "pixels_over_16": 0}
    b[1, 2] = (10, 0, 3)
    b[3, 4, 1] = 255
    mse = (100 + 9 + 255 ** 2) / 60
    assert psnr(a, b) == pytest.approx(10 * math.log10(255 ** 2 / mse))
    err = image_error(a, b)
    assert err["max_abs"] == 255 and err["differing_pixels"] == 2
    assert err["pixels_over_4"] == 2 and err["pixels_over_16"] == 1  # (10,0,3) and 255
    assert err["mean_abs"] == pytest.approx((10 + 3 + 255) / 60)
    with pytest.raises(TypeError, match="uint8"):
        psnr(a, b.astype(np.float64))
    with pytest.raises(ValueError, match="shape"):
        image_error(a, b[:2])


def test_to_uint8():
    x = np.array([-0.1, 0.0, 0.5 / 255, 1.5 / 255, 0.5, 254.5 / 255, 1.0, 1.2])
    assert to_uint8(x).tolist() == [0, 0, 1, 2, 128, 255, 255, 255]


def test_zero_direction_reads_black():
    cube = uniform_cube(FACE_COLOURS).faces / 255.0
    out = sample_cube(cube, np.array([[0, 0, 0], [0, 0, 1.0]]), "bilinear")
    assert np.all(out[0] == 0) and np.allclose(out[1], np.array(FACE_COLOURS[4]) / 255)


def test_cube_space_eye_rotates_the_lookup():
    """Looking straight down (view up = -z): world +y is eye +z, so with eye-space
    lookups the mirror shows the +Z face instead of +Y."""
    mat = Material(ambient=np.zeros(3), diffuse=np.zeros(3), environment="c",
                   reflectivity=1.0)
    s = scene(TOP_DOWN, [meshes.plane(20, 2, material="m")], {"m": mat},
              cube_maps={"c": uniform_cube(FACE_COLOURS)})
    img, mask = render_reference(s, cube_space="eye")
    assert mask.all() and (to_uint8(img) == FACE_COLOURS[4]).all()
    with pytest.raises(ValueError, match="cube_space"):
        render_reference(s, cube_space="object")


@pytest.mark.parametrize("interp", ["homogeneous", "linear"])
def test_mirror_image_exact_only_with_triangle_scaled_eye_vectors(interp):
    """Paper Figure 3-2: a coarse mirror reflecting a grid cube. E = (eye - P) with
    one scale per triangle, interpolated homogeneously, gives every pixel the exact
    reflected ray; unit vertex E (or linear interpolation) does not."""
    cam = camera((0.3, 2.0, 2.5), target=(0, 0, -2), fov=60.0)
    mat = Material(ambient=np.zeros(3), diffuse=np.zeros(3), environment="g",
                   reflectivity=1.0)
    cube = maps.grid_cube(32, 15.0, 3.0, labels=False)
    s = scene(cam, [meshes.plane(16, 2, material="m")], {"m": mat}, size=(48, 48),
              cube_maps={"g": cube})
    s.interpolation = dict.fromkeys(ATTRIBUTES, "homogeneous") | {"eye": interp}
    rays = pixel_rays(cam, 48, 48)
    exact = rays * [1, -1, 1]                                 # mirrored about y = 0
    for mode in ("triangle", "vertex"):
        img, mask = render_reference(s, eye_vectors=mode)
        assert mask[30:].all()
        want = sample_cube(cube.faces / 255.0, exact[mask], "bilinear")
        err = np.abs(img[mask] - want).max()
        if mode == "triangle" and interp == "homogeneous":
            assert err < 1e-9
        else:
            assert err > 0.05
