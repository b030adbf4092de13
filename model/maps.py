"""Maps of a scene: procedural textures, bump maps and cube maps, PNG files, and VISA's
reflectance cubes.

Conventions (the samplers and ``model/reference.py`` read the maps this way)
--------------------------------------------------------------------------
* A colour map is uint8 (H, W, 3); texel ``img[row, col]``. The map coordinate u runs
  along the columns and v along the rows, one repeat per map: texel centres are at
  u = (col + 0.5) / W, v = (row + 0.5) / H; row 0 is the PNG's top row.
* A bump map is int8 (H, W, 2) holding the perturbation P = (du, dv) in ``formats.BUMP``
  (S0.7: code / 128, range [-1, 127/128]); du (channel 0) goes with the bump coordinate s
  (columns), dv (channel 1) with t (rows). The procedural maps derive P from a periodic
  height field h(s, t) as P = -k grad h, with k chosen so that the largest component of
  |P| over the map is the ``strength`` asked for: with A's columns the world directions
  of +s and +t, N' = N + A P tilts the normal away from the peaks of h, so positive h
  looks raised and negative h (dimples) sunk.
* A cube map is :class:`model.scene.CubeMap`: six (S, S, 3) uint8 faces in OpenGL order
  +X, -X, +Y, -Y, +Z, -Z with OpenGL's face table (``model.cube_face.FACE_TABLE``):
  column j goes with s, row i with t. The faces are stored EQUI-ANGULAR, as the
  hardware's arctan correction expects (pipeline.md step 4): texel (i, j) of face f
  holds the colour of the direction whose corrected face coordinates
  s' = (4/pi) atan(sc/|ma|), t' = (4/pi) atan(tc/|ma|) are the texel centre
  ((j + 0.5) / S * 2 - 1, (i + 0.5) / S * 2 - 1), i.e. sc/|ma| = tan(pi/4 s'):
  :func:`cube_directions`. Procedural cubes are functions of the direction evaluated
  there, so world-space patterns (the grid cube's lines of constant longitude and
  latitude) come out right through the corrected lookup. Cube PNG files are taken as
  already equi-angular.
* Colours given as floats are in [0, 1] and become 8 bits by round(255 x), ties away
  from zero (:func:`to_uint8`).

Errors about files raise :class:`SceneError` (a ``ValueError``; ``model.scene_file``
re-exports it) with a one-line message that names the file.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from model.cube_face import FACE_NAMES, FACE_TABLE
from model.formats import BUMP

__all__ = [
    "SceneError",
    "bricks",
    "bump_from_height",
    "checker",
    "cube_directions",
    "cube_from_function",
    "dimples",
    "grid_cube",
    "grid_texture",
    "is_power_of_two",
    "load_bump_png",
    "load_cube_pngs",
    "load_png",
    "noise",
    "reflectance_cubes",
    "reflectance_exponent",
    "ripples",
    "save_bump_png",
    "save_cube_png",
    "save_png",
    "scene_centre",
    "sky_cube",
    "to_uint8",
]


class SceneError(ValueError):
    """A scene file, or a file it names, is wrong: the message is one line naming the
    file, the field and what was expected."""


# ---------------------------------------------------------------------------------------
# Helpers


def is_power_of_two(n) -> bool:
    return isinstance(n, int) and not isinstance(n, bool) and n >= 1 and n & (n - 1) == 0


def _check_size(size, what="size", lo=1, hi=4096) -> int:
    if not is_power_of_two(size) or not lo <= size <= hi:
        raise ValueError(f"{what} must be a power of two in [{lo}, {hi}], not {size!r}")
    return size


def to_uint8(img) -> np.ndarray:
    """Float image in [0, 1] (values outside are clamped) to uint8 by round(255 x), ties
    away from zero."""
    x = np.clip(np.asarray(img, dtype=np.float64), 0.0, 1.0) * 255.0
    return np.floor(x + 0.5).astype(np.uint8)


def _rgb(color) -> np.ndarray:
    c = np.asarray(color, dtype=np.float64).reshape(-1)
    if c.size == 1:
        c = np.repeat(c, 3)
    if c.shape != (3,):
        raise ValueError(f"a colour is 3 numbers, not {color!r}")
    return c


def _centres(size: int) -> np.ndarray:
    """Texel-centre coordinates (k + 0.5) / size, k = 0 .. size-1."""
    return (np.arange(size) + 0.5) / size


def _aa(distance, half_width, pixel):
    """Coverage of a line of ``half_width`` at ``distance`` from a texel centre, for a
    texel of size ``pixel`` (all in the same unit): a one-texel linear ramp."""
    return np.clip((half_width - distance) / pixel + 0.5, 0.0, 1.0)


def _mix(a, b, t):
    t = np.asarray(t)[..., None]
    return a * (1.0 - t) + b * t


# ---------------------------------------------------------------------------------------
# Colour textures (size x size, one repeat of the pattern; all tile seamlessly)


def checker(size: int = 256, squares: int = 8, color_a=(0.9, 0.9, 0.9),
            color_b=(0.2, 0.2, 0.2)) -> np.ndarray:
    """``squares`` x ``squares`` checkerboard; the square at (0, 0) has ``color_a``."""
    _check_size(size)
    k = np.floor(_centres(size) * squares).astype(np.int64)
    odd = (k[:, None] + k[None, :]) % 2 == 1
    return to_uint8(_mix(_rgb(color_a), _rgb(color_b), odd.astype(np.float64)))


def grid_texture(size: int = 256, cells: int = 8, line_width: float = 2.0,
                 color=(0.95, 0.95, 0.9), line_color=(0.1, 0.1, 0.3)) -> np.ndarray:
    """Lines of ``line_width`` texels on the borders of ``cells`` x ``cells`` cells
    (antialiased over one texel)."""
    _check_size(size)
    pos = _centres(size) * cells                     # in cells
    dist = np.abs((pos + 0.5) % 1.0 - 0.5) * size / cells   # texels to the nearest line
    cov = np.maximum(_aa(dist[:, None], line_width / 2, 1.0),
                     _aa(dist[None, :], line_width / 2, 1.0))
    return to_uint8(_mix(_rgb(color), _rgb(line_color), cov))


def bricks(size: int = 256, rows: int = 8, columns: int = 4, mortar: float = 0.1,
           brick_color=(0.62, 0.27, 0.18), mortar_color=(0.8, 0.78, 0.72),
           variation: float = 0.15, seed: int = 1) -> np.ndarray:
    """Running-bond bricks: ``rows`` courses (even, so that the half-brick offset of
    alternate courses tiles), ``columns`` bricks per course, mortar joints of ``mortar``
    times a course's height, each brick's brightness varied by up to +-``variation``."""
    _check_size(size)
    if rows % 2:
        raise ValueError(f"rows must be even so that the bricks tile, not {rows}")
    y = _centres(size) * rows                        # in courses
    course = np.floor(y).astype(np.int64)
    fy = y - course
    x = _centres(size)[None, :] * columns + 0.5 * (course[:, None] % 2)
    col = np.floor(x).astype(np.int64) % columns
    fx = x - np.floor(x)
    # joint distance in units of a course height (a brick is rows/columns courses wide)
    aspect = rows / columns
    dist = np.minimum(np.minimum(fy, 1 - fy)[:, None], np.minimum(fx, 1 - fx) * aspect)
    cov = _aa(dist, mortar / 2, rows / size)
    rng = np.random.default_rng(seed)
    shade = 1.0 + variation * (2 * rng.random((rows, columns)) - 1)
    brick = _rgb(brick_color) * shade[course[:, None], col][..., None]
    return to_uint8(brick * (1 - cov[..., None]) + _rgb(mortar_color) * cov[..., None])


# ---------------------------------------------------------------------------------------
# Bump maps: perturbation P = -k grad h of periodic height fields


def bump_from_height(height, strength: float) -> np.ndarray:
    """int8 (H, W, 2) perturbation from a periodic height field (H, W): P = -k grad h
    (central differences with wrap-around; d/ds along columns, d/dt along rows), k such
    that max |P component| = ``strength`` (in (0, 1]; a flat field gives P = 0); codes
    round(128 P) clamped to S0.7 ([-128, 127])."""
    h = np.asarray(height, dtype=np.float64)
    if h.ndim != 2:
        raise ValueError(f"a height field is 2-D, not of shape {h.shape}")
    if not 0 < strength <= 1:
        raise ValueError(f"strength must be in (0, 1], not {strength!r}")
    ds = (np.roll(h, -1, axis=1) - np.roll(h, 1, axis=1)) / 2
    dt = (np.roll(h, -1, axis=0) - np.roll(h, 1, axis=0)) / 2
    p = -np.stack([ds, dt], axis=-1)
    peak = np.abs(p).max()
    if peak > 0:
        p *= strength / peak
    codes = BUMP.from_float(p, clamp=True)
    return codes.astype(np.int8)


def dimples(size: int = 256, count: int = 8, radius: float = 0.4,
            strength: float = 0.5) -> np.ndarray:
    """``count`` x ``count`` round dimples (a golf ball): h = -(1 - (r/R)^2)^2 inside
    radius R = ``radius`` cell widths (in (0, 0.5]) of each cell centre, 0 outside."""
    _check_size(size)
    if not 0 < radius <= 0.5:
        raise ValueError(f"radius must be in (0, 0.5], not {radius!r}")
    f = (_centres(size) * count) % 1.0 - 0.5
    r2 = (f[:, None] ** 2 + f[None, :] ** 2) / radius ** 2
    h = -np.where(r2 < 1, (1 - r2) ** 2, 0.0)
    return bump_from_height(h, strength)


def ripples(size: int = 256, waves: int = 6, frequency: int = 6, strength: float = 0.3,
            seed: int = 7) -> np.ndarray:
    """Water-like ripples: the sum of ``waves`` sine waves with random integer wave
    vectors of length about ``frequency`` (so they tile), amplitude 1/|k|, random
    phases."""
    _check_size(size)
    rng = np.random.default_rng(seed)
    x = _centres(size)
    h = np.zeros((size, size))
    for _ in range(waves):
        ang = rng.uniform(0, 2 * np.pi)
        mag = frequency * rng.uniform(0.6, 1.4)
        k = np.round(mag * np.array([np.cos(ang), np.sin(ang)]))
        if not k.any():
            k = np.array([1.0, 0.0])
        phase = rng.uniform(0, 2 * np.pi)
        h += np.sin(2 * np.pi * (k[0] * x[None, :] + k[1] * x[:, None]) + phase) / np.hypot(*k)
    return bump_from_height(h, strength)


def noise(size: int = 256, cells: int = 8, octaves: int = 4, strength: float = 0.3,
          seed: int = 3) -> np.ndarray:
    """Periodic value noise (fBm): ``octaves`` layers, layer o on a lattice of
    cells * 2**o cells a side, amplitude 2**-o, quintic interpolation."""
    _check_size(size)
    rng = np.random.default_rng(seed)
    x = _centres(size)
    h = np.zeros((size, size))
    for o in range(octaves):
        n = cells << o
        lattice = rng.random((n, n))
        p = x * n
        i0 = np.floor(p).astype(np.int64)
        f = p - i0
        w = f * f * f * (f * (f * 6 - 15) + 10)
        i0 %= n
        i1 = (i0 + 1) % n
        top = lattice[i0[:, None], i0[None, :]] * (1 - w[None, :]) + \
            lattice[i0[:, None], i1[None, :]] * w[None, :]
        bot = lattice[i1[:, None], i0[None, :]] * (1 - w[None, :]) + \
            lattice[i1[:, None], i1[None, :]] * w[None, :]
        h += (top * (1 - w[:, None]) + bot * w[:, None]) * 0.5 ** o
    return bump_from_height(h, strength)


# ---------------------------------------------------------------------------------------
# Cube maps (equi-angular)


def cube_directions(size: int) -> np.ndarray:
    """(6, S, S, 3) unit directions of the texel centres of an equi-angular cube map:
    face f, row i, column j hold the direction whose arctan-corrected face coordinates
    are ((j + 0.5)/S * 2 - 1, (i + 0.5)/S * 2 - 1) (see the module docstring)."""
    _check_size(size, "cube size")
    c = np.tan(np.pi / 4 * (_centres(size) * 2 - 1))    # sc/|ma| of the texel centres
    out = np.empty((6, size, size, 3))
    for f, (major, s_axis, s_neg, t_axis, t_neg) in enumerate(FACE_TABLE):
        d = np.empty((size, size, 3))
        d[..., major] = -1.0 if f % 2 else 1.0
        d[..., s_axis] = (-c if s_neg else c)[None, :]
        d[..., t_axis] = (-c if t_neg else c)[:, None]
        out[f] = d / np.linalg.norm(d, axis=-1, keepdims=True)
    return out


def cube_from_function(size: int, fn):
    """A :class:`~model.scene.CubeMap` whose texel (f, i, j) is ``fn(d)`` (colours in
    [0, 1], shape (..., 3)) at the equi-angular texel direction d."""
    from model.scene import CubeMap
    d = cube_directions(size)
    return CubeMap(faces=to_uint8(fn(d)))


def sky_cube(size: int = 128, zenith=(0.10, 0.28, 0.68), horizon=(0.78, 0.86, 0.95),
             ground=(0.28, 0.24, 0.20), ground_checker: float = 2.0,
             sun_direction=(0.5, 0.45, -0.75), sun_color=(1.0, 0.93, 0.75),
             sun_radius_deg: float = 3.0):
    """Gradient sky (``horizon`` at elevation 0 to ``zenith`` straight up), a ground
    below the horizon (a checkerboard of period ``ground_checker`` on the plane one unit
    below the centre, fading into haze with distance; 0 = plain), and a sun disc of
    ``sun_radius_deg`` with a glow around it."""
    zen, hor, gnd, sun_c = (_rgb(c) for c in (zenith, horizon, ground, sun_color))
    sun = np.asarray(sun_direction, dtype=np.float64)
    sun = sun / np.linalg.norm(sun)
    pixel = (np.pi / 2) / size                        # angle of one texel, radians

    def fn(d):
        y = d[..., 1]
        up = np.clip(y, 0, 1)
        sky = _mix(hor, zen, np.sqrt(up))
        down = np.clip(-y, 1e-6, 1)
        g = gnd
        if ground_checker > 0:
            gx = d[..., 0] / down / ground_checker
            gz = d[..., 2] / down / ground_checker
            odd = (np.floor(gx) + np.floor(gz)) % 2
            g = _mix(gnd, gnd * 0.55, odd)
        dist = 1.0 / down                              # distance along the ray to the ground
        haze = 1 - np.exp(-dist / 25.0)
        ground_col = _mix(g, hor * 0.8, haze)
        # a soft horizon line: one texel of blending
        t = np.clip(0.5 + y / (2 * pixel), 0, 1)
        col = _mix(ground_col, sky, t)
        ang = np.arccos(np.clip(d @ sun, -1, 1))
        disc = _aa(ang, np.radians(sun_radius_deg), pixel)
        glow = 0.45 * np.exp(-ang / np.radians(6.0)) * (y > -pixel)
        col = col + sun_c * glow[..., None]
        return _mix(col, sun_c, disc)

    return cube_from_function(size, fn)


#: Face tints of the grid cube, in face order +X, -X, +Y, -Y, +Z, -Z.
GRID_TINTS = ((0.98, 0.80, 0.78), (0.76, 0.95, 0.95), (0.80, 0.85, 1.00),
              (0.90, 0.84, 0.70), (0.80, 0.97, 0.78), (0.96, 0.80, 0.96))

#: 5x7 glyphs for the face labels.
_GLYPHS = {
    "+": ("00000", "00100", "00100", "11111", "00100", "00100", "00000"),
    "-": ("00000", "00000", "00000", "11111", "00000", "00000", "00000"),
    "X": ("10001", "10001", "01010", "00100", "01010", "10001", "10001"),
    "Y": ("10001", "10001", "01010", "00100", "00100", "00100", "00100"),
    "Z": ("11111", "00001", "00010", "00100", "01000", "10000", "11111"),
}


def _label_mask(text: str, size: int) -> np.ndarray:
    """(size, size) bool: ``text`` in the 5x7 font, centred on the point a quarter of
    the face from its top-left corner (off the poles of the +-Y faces and off the
    equator), as it lies in the image."""
    scale = max(1, size // 32)
    glyphs = [np.array([[c == "1" for c in row] for row in _GLYPHS[ch]]) for ch in text]
    spaced = []
    for g in glyphs:
        spaced += [g, np.zeros((7, 1), dtype=bool)]
    bitmap = np.concatenate(spaced[:-1], axis=1).repeat(scale, 0).repeat(scale, 1)
    mask = np.zeros((size, size), dtype=bool)
    h, w = bitmap.shape
    if h > size or w > size:
        return mask
    r0, c0 = max(0, size // 4 - h // 2), max(0, size // 4 - w // 2)
    mask[r0:r0 + h, c0:c0 + w] = bitmap
    return mask


def grid_cube(size: int = 128, spacing_deg: float = 15.0, line_width_deg: float = 1.0,
              labels: bool = True, line_color=(0.12, 0.12, 0.2),
              axis_color=(0.75, 0.1, 0.1)):
    """World-space grid: lines of constant longitude atan2(x, z) and latitude asin(y)
    every ``spacing_deg`` degrees, ``line_width_deg`` wide (angular width, antialiased
    over one texel; the equator and the meridian through +Z in ``axis_color``); each
    face has its own tint (``GRID_TINTS``) and, with ``labels``, its name (+X ...) in
    its top-left quarter, drawn in texel space so that it shows the face's orientation
    in memory."""
    if not 0 < spacing_deg <= 90:
        raise ValueError(f"spacing_deg must be in (0, 90], not {spacing_deg!r}")
    if not 0 < line_width_deg < spacing_deg:
        raise ValueError(f"line_width_deg must be in (0, spacing_deg), not {line_width_deg!r}")
    sp = np.radians(spacing_deg)
    half = np.radians(line_width_deg) / 2
    pixel = (np.pi / 2) / size
    lc, ac = _rgb(line_color), _rgb(axis_color)

    def fn(d):
        lat = np.arcsin(np.clip(d[..., 1], -1, 1))
        lon = np.arctan2(d[..., 0], d[..., 2])
        dlat = np.abs((lat / sp + 0.5) % 1.0 - 0.5) * sp
        dlon = np.abs((lon / sp + 0.5) % 1.0 - 0.5) * sp * np.cos(lat)
        cov = np.maximum(_aa(dlat, half, pixel), _aa(dlon, half, pixel))
        axis = np.maximum(_aa(np.abs(lat), half * 1.5, pixel),
                          _aa(np.abs(lon) * np.cos(lat), half * 1.5, pixel))
        tint = np.empty(d.shape)
        for f in range(6):
            tint[f] = GRID_TINTS[f]
        col = _mix(tint, lc, cov)
        return _mix(col, ac, axis)

    cube = cube_from_function(size, fn)
    if labels:
        for f, name in enumerate(FACE_NAMES):
            cube.faces[f][_label_mask(name, size)] = to_uint8(lc)
    return cube


# ---------------------------------------------------------------------------------------
# VISA reflectance cubes


def scene_centre(scene) -> np.ndarray:
    """Centre of the bounding box of every mesh's vertices (the origin if none)."""
    pts = [m.positions.reshape(-1, 3) for m in scene.meshes if m.positions.size]
    if not pts:
        return np.zeros(3)
    allp = np.concatenate(pts)
    return (allp.min(axis=0) + allp.max(axis=0)) / 2


def reflectance_exponent(scene) -> float | None:
    """VISA mode's single exponent: the shininess of the first material (in the
    scene's order) with a non-zero specular colour; None if there is none."""
    for m in scene.materials.values():
        if np.any(np.asarray(m.specular) > 0):
            return float(m.shininess)
    return None


def _light_at(light, centre):
    """(unit L from the centre, attenuation * spot at the centre) of one light."""
    pos = np.asarray(light.position, dtype=np.float64)
    if pos[3] == 0:
        return pos[:3] / np.linalg.norm(pos[:3]), 1.0
    vec = pos[:3] / pos[3] - centre
    dist = np.linalg.norm(vec)
    if dist == 0:
        raise ValueError("a local light sits at the scene centre: no direction for the "
                         "reflectance cubes")
    lhat = vec / dist
    k0, k1, k2 = light.attenuation
    factor = 1.0 / (k0 + k1 * dist + k2 * dist * dist)
    if light.spot_cutoff_deg != 180:
        sdir = np.asarray(light.spot_direction, dtype=np.float64)
        c = float(-lhat @ (sdir / np.linalg.norm(sdir)))
        factor *= c ** light.spot_exponent if c >= math.cos(
            math.radians(light.spot_cutoff_deg)) else 0.0
    return lhat, factor


def reflectance_cubes(scene, size: int = 128):
    """VISA's diffuse and specular reflectance cubes (pipeline.md step 5 "reflectance")
    for the scene's lights: ``(diffuse, specular)``, two :class:`~model.scene.CubeMap`.

    For each equi-angular texel direction d (:func:`cube_directions`):

        D(d) = sum_i f_i (light_ambient_i + max(d.L_i, 0) light_diffuse_i)
        S(d) = sum_i f_i max(d.L_i, 0)**n light_specular_i      (0**0 = 1)

    Directional lights: L_i = their normalised direction, f_i = 1. Local lights are
    treated as directional lights seen from the scene centre c (:func:`scene_centre`):
    L_i = unit(Lpos - c), and f_i = attenuation * spot factor evaluated at c (the cube
    cannot know the surface point). n = :func:`reflectance_exponent` (S = 0 when no
    material has a specular colour). Each channel is clamped to [0, 1] and stored in 8
    bits (round(255 x)). Since base = ... + D mat_diffuse in this mode, a light's
    ambient term is scaled by the material's diffuse colour, not its ambient one (one
    cube holds both)."""
    from model.scene import CubeMap
    dirs = cube_directions(size)
    centre = scene_centre(scene)
    n = reflectance_exponent(scene)
    diff = np.zeros(dirs.shape)
    spec = np.zeros(dirs.shape)
    for light in scene.lights:
        lhat, f = _light_at(light, centre)
        cos = np.maximum(dirs @ lhat, 0.0)[..., None]
        diff += f * (np.asarray(light.ambient) + cos * np.asarray(light.diffuse))
        if n is not None:
            spec += f * np.power(cos, n) * np.asarray(light.specular)
    return CubeMap(faces=to_uint8(diff)), CubeMap(faces=to_uint8(spec))


# ---------------------------------------------------------------------------------------
# PNG files


def load_png(path) -> np.ndarray:
    """uint8 (H, W, 3) RGB from a PNG file (grey, palette and alpha images are converted
    to RGB; alpha is dropped). Raises :class:`SceneError` naming the file."""
    from PIL import Image, UnidentifiedImageError
    path = Path(path)
    try:
        with Image.open(path) as im:
            if im.format != "PNG":
                raise SceneError(f"{path}: expected a PNG image, found {im.format or 'unknown'}")
            im.load()
            rgb = im.convert("RGB")
    except FileNotFoundError:
        raise SceneError(f"{path}: file not found") from None
    except (UnidentifiedImageError, OSError, SyntaxError, ValueError) as exc:
        if isinstance(exc, SceneError):
            raise
        reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise SceneError(f"{path}: not a readable PNG image ({reason})") from None
    return np.asarray(rgb, dtype=np.uint8).copy()


def save_png(path, img) -> Path:
    """Write uint8 (H, W, 3) or (H, W), or float in [0, 1] (rounded by
    :func:`to_uint8`), as a PNG; creates the directory. Returns the path."""
    from PIL import Image
    a = np.asarray(img)
    if a.dtype != np.uint8:
        a = to_uint8(a)
    if a.ndim not in (2, 3) or (a.ndim == 3 and a.shape[2] != 3):
        raise ValueError(f"an image is (H, W) or (H, W, 3), not {a.shape}")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(a).save(path, format="PNG")
    return path


def load_bump_png(path, encoding: str = "perturbation", strength: float = 0.5) -> np.ndarray:
    """int8 (H, W, 2) bump map from a PNG. ``encoding``: "perturbation" (red = du + 128,
    green = dv + 128, as :func:`save_bump_png` writes) or "height" (the grey level is a
    periodic height field, turned into a perturbation by :func:`bump_from_height` with
    ``strength``)."""
    img = load_png(path).astype(np.int64)
    if encoding == "perturbation":
        return (img[..., :2] - 128).astype(np.int8)
    if encoding == "height":
        return bump_from_height(img.mean(axis=-1), strength)
    raise ValueError(f"encoding must be 'perturbation' or 'height', not {encoding!r}")


def save_bump_png(path, bump) -> Path:
    """Write an int8 (H, W, 2) bump map as a PNG: red = du + 128, green = dv + 128,
    blue = 128."""
    b = np.asarray(bump)
    if b.dtype != np.int8 or b.ndim != 3 or b.shape[2] != 2:
        raise ValueError(f"a bump map is int8 (H, W, 2), not {b.dtype} {b.shape}")
    img = np.full((*b.shape[:2], 3), 128, dtype=np.int64)
    img[..., :2] += b
    return save_png(path, img.astype(np.uint8))


def load_cube_pngs(paths):
    """A :class:`~model.scene.CubeMap` from six PNG files in face order +X, -X, +Y, -Y,
    +Z, -Z (each square, all the same power-of-two size, taken as equi-angular)."""
    from model.scene import CubeMap
    paths = list(paths)
    if len(paths) != 6:
        raise ValueError(f"a cube map needs 6 files (+X, -X, +Y, -Y, +Z, -Z), not {len(paths)}")
    faces = []
    for p, name in zip(paths, FACE_NAMES, strict=True):
        img = load_png(p)
        h, w = img.shape[:2]
        if h != w or not is_power_of_two(h):
            raise SceneError(f"{p}: cube face {name} must be square with a power-of-two "
                             f"side, not {w}x{h}")
        if faces and faces[0].shape != img.shape:
            raise SceneError(f"{p}: cube face {name} is {w}x{h}, face +X is "
                             f"{faces[0].shape[1]}x{faces[0].shape[0]}")
        faces.append(img)
    return CubeMap(faces=np.stack(faces))


def save_cube_png(path, cube) -> Path:
    """Write a cube map as one PNG in the horizontal cross layout (for viewing):
    row 0: . +Y . . ; row 1: -X +Z +X -Z ; row 2: . -Y . . (unused cells black).
    The faces are copied as stored (texel row i at image row i)."""
    f = np.asarray(cube.faces)
    s = f.shape[1]
    img = np.zeros((3 * s, 4 * s, 3), dtype=np.uint8)
    cells = {2: (0, 1), 1: (1, 0), 4: (1, 1), 0: (1, 2), 5: (1, 3), 3: (2, 1)}
    for face, (r, c) in cells.items():
        img[r * s:(r + 1) * s, c * s:(c + 1) * s] = f[face]
    return save_png(path, img)
