import numpy as np
import pytest

from model import maps
from model.cube_face import FACE_TABLE
from model.maps import SceneError
from model.reference import cube_coordinates, sample_cube
from model.scene import Camera, CubeMap, Light, Material, Scene


@pytest.mark.parametrize("fn, shape, dtype", [
    (lambda: maps.checker(64, 4), (64, 64, 3), np.uint8),
    (lambda: maps.grid_texture(32, 4), (32, 32, 3), np.uint8),
    (lambda: maps.bricks(128, 8, 4), (128, 128, 3), np.uint8),
    (lambda: maps.dimples(64, 4), (64, 64, 2), np.int8),
    (lambda: maps.ripples(32), (32, 32, 2), np.int8),
    (lambda: maps.noise(16, 2, 3), (16, 16, 2), np.int8),
])
def test_map_sizes(fn, shape, dtype):
    img = fn()
    assert img.shape == shape and img.dtype == dtype
    assert np.ptp(img.astype(np.int64)) > 0


@pytest.mark.parametrize("fn", [maps.sky_cube, maps.grid_cube])
@pytest.mark.parametrize("size", [8, 64])
def test_cube_sizes(fn, size):
    c = fn(size)
    assert isinstance(c, CubeMap)
    assert c.faces.shape == (6, size, size, 3) and c.faces.dtype == np.uint8


def test_checker_and_grid_texels():
    c = maps.checker(8, 2, color_a=1.0, color_b=0.0)
    assert (c[:4, :4] == 255).all() and (c[:4, 4:] == 0).all() and (c[4:, 4:] == 255).all()
    g = maps.grid_texture(16, 2, line_width=2, color=1.0, line_color=0.0)
    # lines on the cell borders (texel edges 0 and 8): texels 0, 7, 8, 15 are dark
    assert g[4, [0, 7, 8, 15], 0].tolist() == [0, 0, 0, 0]
    assert g[4, [2, 4, 11], 0].tolist() == [255] * 3


def test_to_uint8_rounds_half_away():
    x = np.array([0.0, 0.5, 1.5, 2.5, 254.5, 255.0, 300.0, -3.0]) / 255
    assert maps.to_uint8(x).tolist() == [0, 1, 2, 3, 255, 255, 255, 0]


def test_bump_from_height_sign_and_strength():
    """P = -k grad h: the perturbation points downhill, max |component| = strength."""
    n = 32
    x = (np.arange(n) + 0.5) / n
    h = np.sin(2 * np.pi * x)[None, :] * np.ones((n, 1))     # varies along s only
    p = maps.bump_from_height(h, 0.5)
    assert p.dtype == np.int8 and p.shape == (n, n, 2)
    assert np.abs(p[..., 0]).max() == 64 and not p[..., 1].any()
    dh = np.cos(2 * np.pi * x)                                # sign of dh/ds
    assert np.all(np.sign(p[0, :, 0]) == -np.sign(np.round(dh, 9)))
    full = maps.bump_from_height(h, 1.0)
    assert full.max() == 127 and full.min() == -128          # +1.0 clamps to 127/128
    assert not maps.bump_from_height(np.ones((4, 4)), 0.5).any()


def test_dimples_are_sunk():
    """Right of a dimple's centre (+s) the normal tilts back toward it: du < 0;
    below it (+t): dv < 0."""
    b = maps.dimples(64, 2, 0.4, 0.5).astype(np.int64)
    c = 16                                                    # centre of cell 0 at 16
    assert b[c, c + 6, 0] < 0 and b[c, c - 6, 0] > 0
    assert b[c + 6, c, 1] < 0 and b[c - 6, c, 1] > 0
    # the dimple centre lies between texels 15 and 16: du odd, dv even about it
    assert b[c, c + 6, 0] == -b[c, c - 7, 0] and b[c, c + 6, 1] == b[c, c - 7, 1]
    # tiles: the map is periodic with the cell
    assert np.array_equal(b[:32, :32], b[32:, 32:])


def test_bump_maps_tile():
    """Procedural bump maps are periodic: the wrap-around differences look like the
    interior ones (no seam)."""
    for b in (maps.ripples(64), maps.noise(64)):
        d = b.astype(np.int64)
        inner = np.abs(np.diff(d, axis=1)).max()
        seam = np.abs(d[:, 0] - d[:, -1]).max()
        assert seam <= inner


def forward_texel(d, size):
    """The hardware's address path in float: face, then (4/pi) atan, then texel."""
    face, a_s, a_t = cube_coordinates(d)
    to_texel = lambda a: (4 / np.pi * np.arctan(a) + 1) / 2 * size - 0.5  # noqa: E731
    return face, to_texel(a_s), to_texel(a_t)


@pytest.mark.parametrize("size", [4, 32, 128])
def test_cube_directions_are_equi_angular(size):
    """Texel (f, i, j) holds the direction whose arctan-corrected face coordinates are
    exactly the texel centre: through the lookup path it lands on (f, i, j)."""
    d = maps.cube_directions(size)
    assert np.allclose(np.linalg.norm(d, axis=-1), 1)
    face, s, t = forward_texel(d, size)
    j = np.arange(size)
    assert np.array_equal(face, np.broadcast_to(np.arange(6)[:, None, None], face.shape))
    assert np.abs(s - j[None, None, :]).max() < 1e-9
    assert np.abs(t - j[None, :, None]).max() < 1e-9
    # the face's major axis and sign
    for f, (major, *_rest) in enumerate(FACE_TABLE):
        comp = d[f, ..., major]
        assert np.all(comp > 0) if f % 2 == 0 else np.all(comp < 0)


def texel_solid_angles(corners):
    """Solid angles of quads given their corner directions (n, 4, 3)."""
    def tri(a, b, c):
        num = np.abs(np.einsum("nc,nc->n", a, np.cross(b, c)))
        den = 1 + np.einsum("nc,nc->n", a, b) + np.einsum("nc,nc->n", b, c) + \
            np.einsum("nc,nc->n", c, a)
        return 2 * np.arctan2(num, den)
    u = corners / np.linalg.norm(corners, axis=-1, keepdims=True)
    return tri(u[:, 0], u[:, 1], u[:, 2]) + tri(u[:, 0], u[:, 2], u[:, 3])


def test_equi_angular_texels_have_even_solid_angle():
    """Equi-angular texels: largest / smallest solid angle -> sqrt(2) (plain cube
    texels: 3 sqrt(3) = 5.2), measured on face +Z at 64 texels a side."""
    size = 64
    edges = np.linspace(-1, 1, size + 1)
    for corrected, lo, hi in ((True, 1.39, 1.42), (False, 5.0, 5.2)):
        a = np.tan(np.pi / 4 * edges) if corrected else edges
        x0, y0 = np.meshgrid(a[:-1], a[:-1])
        x1, y1 = np.meshgrid(a[1:], a[1:])
        quad = np.stack([np.stack([x0, y0], -1), np.stack([x1, y0], -1),
                         np.stack([x1, y1], -1), np.stack([x0, y1], -1)], 2)
        corners = np.concatenate([quad, np.ones((*quad.shape[:-1], 1))], -1).reshape(-1, 4, 3)
        sa = texel_solid_angles(corners)
        assert sa.sum() == pytest.approx(4 * np.pi / 6)
        assert lo < sa.max() / sa.min() < hi


def test_smooth_cube_round_trip():
    """A cube made from a smooth function of the direction reads back (bilinear,
    arctan-corrected lookup) within 2 8-bit steps everywhere (half a step of texel
    rounding plus the bilinear error of the curved function)."""
    fn = lambda d: 0.5 + 0.45 * d * np.array([1.0, -0.8, 0.6])  # noqa: E731
    cube = maps.cube_from_function(64, fn)
    rng = np.random.default_rng(4)
    d = rng.normal(size=(20000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    got = sample_cube(cube.faces.astype(np.float64) / 255, d, "bilinear")
    assert np.abs(got - fn(d)).max() < 2 / 255
    # the same texels read WITHOUT the arctan correction are visibly off
    face, a_s, a_t = cube_coordinates(d)
    x = np.clip((a_s + 1) / 2 * 64 - 0.5, 0, 63)
    y = np.clip((a_t + 1) / 2 * 64 - 0.5, 0, 63)
    plain = cube.faces[face, np.round(y).astype(int), np.round(x).astype(int)] / 255
    assert np.abs(plain - fn(d)).max() > 5 / 255


def test_grid_cube_lines_in_world_space():
    """The grid cube's lines of constant longitude and latitude are found where the
    corrected lookup looks for them, on every face; mid-cell directions are tint."""
    size, spacing = 128, 15.0
    cube = maps.grid_cube(size, spacing, 2.0, labels=False)
    faces = cube.faces.astype(np.float64) / 255
    line = np.array([0.12, 0.12, 0.2])
    rng = np.random.default_rng(5)
    # latitudes away from the equator (drawn in the axis colour)
    lat = np.radians(rng.uniform(4, 60, 4000) * rng.choice([-1, 1], 4000))
    lon_on = np.radians(spacing * rng.integers(1, 24, 4000) + 0.0)   # not the meridian 0
    lon_on = np.where(np.abs(lon_on - np.pi) < 1e-9, lon_on + np.radians(spacing), lon_on)

    def direction(lat, lon):
        return np.stack([np.cos(lat) * np.sin(lon), np.sin(lat), np.cos(lat) * np.cos(lon)], -1)

    on = sample_cube(faces, direction(lat, lon_on), "bilinear")
    assert np.abs(on - line).max() < 0.08
    off = sample_cube(faces, direction(np.radians(spacing) * (rng.integers(-3, 3, 4000) + 0.5),
                                       lon_on + np.radians(spacing / 2)), "nearest")
    assert np.abs(off - line).min(axis=-1).min() > 0.3          # far from the line colour
    lat_on = np.radians(spacing * rng.choice([-4, -3, -2, -1, 1, 2, 3, 4], 4000))
    lon = np.radians(rng.uniform(5, 355, 4000))               # off the red meridian 0
    on_lat = sample_cube(faces, direction(lat_on, lon), "bilinear")
    assert np.abs(on_lat - line).max() < 0.08
    # each face has its own tint
    tints = {tuple(maps.to_uint8(np.array(t))) for t in maps.GRID_TINTS}
    assert len(tints) == 6


def test_grid_cube_labels():
    cube = maps.grid_cube(64, labels=True)
    plain = maps.grid_cube(64, labels=False)
    changed = np.any(cube.faces != plain.faces, axis=-1)
    assert all(changed[f].sum() > 20 for f in range(6))
    # "+X" and "-X" differ only in the sign glyph: different label pixels
    assert not np.array_equal(changed[0], changed[1])


def test_sky_cube_content():
    sky = maps.sky_cube(32, sun_direction=(0, 0.5, -1))
    f = sky.faces.astype(np.int64)
    up, down = f[2, 16, 16], f[3, 16, 16]
    assert up[2] > up[0] and up[2] > down[2]                  # blue zenith, darker ground
    sun = sample_cube(sky.faces / 255.0, np.array([[0, 0.5, -1.0]]), "nearest")[0]
    assert np.abs(sun - [1.0, 0.93, 0.75]).max() < 0.01        # the sun disc


def test_reflectance_cubes():
    """D(d) = sum f (amb + max(d.L, 0) diff), S(d) = sum f max(d.L, 0)**n spec."""
    light = Light(position=np.array([0.0, 1.0, 0.0, 0.0]), ambient=np.full(3, 0.1),
                  diffuse=np.array([0.8, 0.6, 0.4]), specular=np.ones(3))
    local = Light(position=np.array([0.0, 0.0, 7.0, 1.0]), diffuse=np.full(3, 0.5),
                  specular=np.zeros(3), attenuation=(1.0, 0.0, 0.02))
    mesh_scene = Scene(camera=Camera(eye=np.array([0, 0, 5.0]), target=np.zeros(3),
                                     up=np.array([0, 1.0, 0])),
                       width=4, height=4, meshes=[], lights=[light, local],
                       materials={"a": Material(), "b": Material(specular=np.ones(3),
                                                                 shininess=10.0)})
    assert maps.reflectance_exponent(mesh_scene) == 10.0
    diff, spec = maps.reflectance_cubes(mesh_scene, 16)
    d = maps.cube_directions(16)
    cos_y = np.maximum(d[..., 1], 0)[..., None]
    cos_z = np.maximum(d[..., 2], 0)[..., None]
    f_local = 1 / (1 + 0.02 * 49)                             # at the scene centre (origin)
    want_d = 0.1 + cos_y * [0.8, 0.6, 0.4] + f_local * cos_z * 0.5
    want_s = cos_y ** 10
    assert np.abs(diff.faces - maps.to_uint8(want_d).astype(int)).max() == 0
    assert np.abs(spec.faces - maps.to_uint8(np.broadcast_to(want_s, d.shape))).max() == 0
    no_spec = Scene(camera=mesh_scene.camera, width=4, height=4, meshes=[],
                    lights=[light], materials={"a": Material()})
    assert maps.reflectance_exponent(no_spec) is None
    assert not maps.reflectance_cubes(no_spec, 8)[1].faces.any()


# ---------------------------------------------------------------------------------------
# PNG files


def test_png_round_trips(tmp_path):
    img = maps.bricks(32, 4, 2)
    assert np.array_equal(maps.load_png(maps.save_png(tmp_path / "a" / "b.png", img)), img)
    grey = np.arange(64, dtype=np.uint8).reshape(8, 8)
    assert np.array_equal(maps.load_png(maps.save_png(tmp_path / "g.png", grey)),
                          np.repeat(grey[..., None], 3, -1))
    f = maps.save_png(tmp_path / "f.png", np.full((2, 2, 3), 0.5))
    assert maps.load_png(f).tolist() == [[[128] * 3] * 2] * 2
    bump = maps.noise(16)
    assert np.array_equal(maps.load_bump_png(maps.save_bump_png(tmp_path / "n.png", bump)),
                          bump)
    cube = maps.sky_cube(8)
    paths = [maps.save_png(tmp_path / f"c{k}.png", cube.faces[k]) for k in range(6)]
    assert np.array_equal(maps.load_cube_pngs(paths).faces, cube.faces)
    cross = maps.load_png(maps.save_cube_png(tmp_path / "cross.png", cube))
    assert cross.shape == (24, 32, 3) and np.array_equal(cross[8:16, 8:16], cube.faces[4])


def test_png_errors(tmp_path):
    from PIL import Image
    with pytest.raises(SceneError, match=r"missing\.png: file not found"):
        maps.load_png(tmp_path / "missing.png")
    (tmp_path / "junk.png").write_bytes(b"\x89PNG\r\n\x1a\n but then nothing useful")
    with pytest.raises(SceneError, match=r"junk\.png: not a readable PNG image"):
        maps.load_png(tmp_path / "junk.png")
    Image.new("RGB", (4, 4)).save(tmp_path / "x.bmp", format="BMP")
    with pytest.raises(SceneError, match=r"x\.bmp: expected a PNG image, found BMP"):
        maps.load_png(tmp_path / "x.bmp")
    good = maps.save_png(tmp_path / "good.png", np.zeros((4, 4, 3), np.uint8))
    big = maps.save_png(tmp_path / "big.png", np.zeros((8, 8, 3), np.uint8))
    with pytest.raises(SceneError, match=r"big\.png: cube face \+Y is 8x8, face \+X is 4x4"):
        maps.load_cube_pngs([good, good, big, good, good, good])
    with pytest.raises(ValueError, match="6 files"):
        maps.load_cube_pngs([good])
    with pytest.raises(ValueError, match="encoding"):
        maps.load_bump_png(good, "normal")


@pytest.mark.parametrize("call, match", [
    (lambda: maps.checker(100), "power of two"),
    (lambda: maps.bricks(64, rows=3), "even"),
    (lambda: maps.dimples(64, radius=0.7), "radius"),
    (lambda: maps.bump_from_height(np.zeros((4, 4)), 0), "strength"),
    (lambda: maps.cube_directions(6), "cube size"),
    (lambda: maps.grid_cube(16, spacing_deg=0), "spacing_deg"),
    (lambda: maps.grid_cube(16, spacing_deg=10, line_width_deg=10), "line_width_deg"),
    (lambda: maps.save_bump_png("x.png", np.zeros((2, 2, 3), np.int8)), "int8"),
])
def test_wrong_arguments(call, match):
    with pytest.raises(ValueError, match=match):
        call()
