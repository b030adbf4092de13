"""Triangle setup on the host: Scene -> per-frame scale factors and rasterizer records.

``setup_frame(scene)`` does, per frame:

1. *Eye space.* The camera's look-at matrix (OpenGL: the camera looks along -z, x right,
   y up) takes positions to eye space for clipping and projection. The shading
   attributes are on world-aligned axes with the eye at the origin (the paper's WC, so
   that cube maps stay fixed in the world while the camera turns): P = P_world - eye,
   N in world space normalised to unit length (a zero normal stays zero), and the eye
   vector E = -P / max_j |P_j| (from the surface to the eye, scaled per triangle by its
   farthest vertex: E stays affine over the triangle, so homogeneous interpolation of it
   is exact, and only R's direction is used). Per vertex also texcoord (u, v),
   bumpcoord (s, t), vertex colour C. Per triangle: the bump matrix
   A = amplitude * Mesh.tangents (world), saturated to BUMP_MATRIX (counted), and the
   material index (the position of the mesh's material in ``scene.materials``; at most
   2**material_bits materials).
2. *Clipping,* in eye space (clip coordinates are linear in it), Sutherland-Hodgman on
   each triangle against the near plane (w = -z_e >= near), the far plane (w <= far:
   depth stays in [0, 1]) and the four guard-band planes |x_win|, |y_win| <= 8128
   pixels (``GUARD_BAND``, inside SUBPIXEL's +-8192), then re-triangulated as a fan.
   Nothing beyond the guard band is rejected: it is clipped, so every vertex fits
   SUBPIXEL and every edge fits the rasterizer's DDA. Triangles wholly outside one plane
   (behind the eye, beyond the far plane, outside the guard band) are dropped (counted).
   A new vertex interpolates every attribute linearly in eye space (as OpenGL clips in
   clip space, for either interpolation mode), computed from the inside vertex towards
   the outside one so that two triangles sharing an edge get the same point.
   N and E of new vertices are re-derived (N normalised, E from P as above).
3. *Projection and viewport.* OpenGL perspective (fov_y, aspect = width/height); window
   x = (x_ndc + 1) W / 2, y = (1 - y_ndc) H / 2 (row 0 at the top, y down); snapped to
   SUBPIXEL (1/256 pixel, round half up). Pixel (x, y) has its centre at
   (x + 0.5, y + 0.5). Back faces are not culled: both windings are drawn.
   Triangles of zero area after snapping are dropped (counted: ``degenerate``);
   triangles with no row centre inside them on the screen, or left or right of it,
   are dropped (``empty``).
4. *Records* (``setup_triangles``): vertices sorted by y (ties by x); rows clipped to
   the screen; for the long and the two short edges the exact integer DDA of
   ``model/rasterizer.py`` (the top-left fill rule: left edges and top edges include
   centres exactly on them, right and bottom edges do not); per plane the exact plane
   through the three snapped vertices, quantised to A-bit codes.

Interpolated planes (``scene.interpolation`` per attribute: texcoord -> u, v;
bumpcoord -> s, t; normal -> N; eye -> E; light -> P (the light vectors are Lpos - P);
color -> C; depth -> depth). With R = 2**int_bits of the attribute's WC format
(``rasterizer.PLANE_FORMAT``) and q_hat = q * q_scale:

* q = 1/w. ``q_scale`` is chosen *per triangle* so that the triangle's largest vertex
  q_hat is exactly 1.0, the top of the q accumulator (2**(A-2)). This is the per-frame
  scale of the paper taken one step further: every homogeneous attribute is
  (A q_hat) / q_hat, so any positive factor per triangle cancels and the lead bits of
  q are never wasted on a far triangle. (``frame_q_max`` keeps the frame's largest
  1/w; nothing downstream needs w itself.)
* homogeneous mode: the plane interpolates V_norm = V q_hat / R, and Perspective
  divides by q_hat; linear mode: V_norm = V / R (screen-space linear).
* depth: linear mode: z_ndc mapped to [0, 1], f (w - n) / ((f - n) w), which is affine
  in 1/w and so exactly linear in screen space (what a z-buffer wants); homogeneous
  mode: the eye-space depth w, perspective-correct, mapped to [0, 1] as
  (w - n) / (f - n) (a w-buffer).
* P: P_world - eye times 2**``position_shift``, the largest power of two that keeps
  every vertex component of the frame and every local light within POSITION
  (|P| <= 511); ``lights_eye``
  holds the lights' positions relative to the eye with the same scale (directional
  lights: their world direction, w = 0), on the same world-aligned axes.
* u, v, s, t: each triangle's values are moved by an integer (``tex_offset``) to centre
  them on 0: the maps wrap at integers, so lookups do not change, and TEXCOORD's
  +-16 range is a range *within one triangle*.
* Vertex values outside their WC format's range are clamped first (``clamped_values``).

Every plane is fitted through the snapped vertices (the triangle the rasterizer draws)
in exact integer arithmetic: the vertex values are rounded to the accumulator's LSB
2**-(A-2), then the slopes and the value at an anchor (the pixel holding the centroid,
moved onto the visible rows and the screen's columns) are exact rationals, rounded once
each. So a covered pixel's plane value is off the exact plane by at most
2**-(A-1) (2 + |dx| + |dy|), (dx, dy) its distance from the anchor (< width + height);
half a fragment LSB is added so that the rasterizer's truncation rounds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from model.formats import BUMP_MATRIX, POSITION
from model.rasterizer import (
    EDGE_FIELDS,
    MATRIX_FIELDS,
    PLANE_ATTRIBUTE,
    PLANE_FORMAT,
    PLANES,
    RasterizerParams,
    rasterizer_state,
)
from model.scene import ATTRIBUTES

__all__ = [
    "GUARD_BAND",
    "FrameSetup",
    "edge_screen_triangles",
    "look_at",
    "plane_values",
    "random_screen_triangles",
    "setup_frame",
    "setup_triangles",
]

#: Half-width of the guard band in pixels: every vertex after clipping has
#: |x_win|, |y_win| <= GUARD_BAND, inside SUBPIXEL's +-8192 with room for rounding.
GUARD_BAND = 8128

MODES = ("homogeneous", "linear")
#: Largest magnitude of a world coordinate (vertex, camera eye and target): the
#: clipper computes a + t (b - a) in float64, whose error grows with |a|; measured
#: exact to the guard band up to 1e16, wrong from about 1e17 (tests/test_robustness.py).
MAX_COORDINATE = 1e15


@dataclass
class FrameSetup:
    """The host's result for one frame: rasterizer records plus the float data behind them.

    Per record t (arrays have one row per record, vertices sorted by y as in the record):
    ``subpixel`` (T, 3, 2) SUBPIXEL codes; ``w`` (T, 3) eye depth -z_e; ``q_scale`` (T,);
    ``values[plane]`` (T, 3) vertex values in WC units (u after ``tex_offset``, P scaled,
    q: q_hat); ``plane_vertex[plane]`` (T, 3) what the plane interpolates linearly
    (V_norm, or q_hat); ``source`` (T,) index of the scene triangle (meshes in order).
    """

    width: int
    height: int
    records: dict
    state: dict
    modes: dict
    subpixel: np.ndarray
    w: np.ndarray
    q_scale: np.ndarray
    values: dict
    plane_vertex: dict
    homogeneous: dict
    source: np.ndarray
    tex_offset: np.ndarray
    position_shift: int = 0
    frame_q_max: float = 0.0
    view: np.ndarray = field(default_factory=lambda: np.eye(4))
    lights_eye: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))
    spot_directions_eye: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    stats: dict = field(default_factory=dict)


# ---------------------------------------------------------------------------------------
# Helpers


def _wrap(v, bits):
    half = np.int64(1 << (bits - 1))
    return ((np.asarray(v, dtype=np.int64) + half) & np.int64((1 << bits) - 1)) - half


def _obj(a):
    """int64 array -> object array of Python ints (exact arithmetic beyond 64 bits)."""
    return np.asarray(a, dtype=np.int64).astype(object)


def _round_div(n, d):
    """n / d rounded to nearest, ties away from zero, on object arrays of Python ints
    (d != 0)."""
    neg = (n < 0) != (d < 0)
    an, ad = np.abs(n), np.abs(d)
    q = (2 * an + ad) // (2 * ad)
    return np.where(neg, -q, q)


def _objwrap(a, bits):
    """Object array of Python ints -> int64, wrapped to ``bits`` two's complement."""
    half = 1 << (bits - 1)
    return (((np.asarray(a, dtype=object) + half) % (1 << bits)) - half).astype(np.int64)


def _ceil_div(a, b):
    return -((-a) // b)


def look_at(eye, target, up) -> np.ndarray:
    """OpenGL's gluLookAt view matrix (4x4): world -> eye space."""
    eye, target, up = (np.asarray(v, dtype=np.float64).reshape(3) for v in (eye, target, up))
    f = target - eye
    if np.linalg.norm(f) == 0:
        raise ValueError("camera eye and target coincide")
    f = f / np.linalg.norm(f)
    s = np.cross(f, up)
    if np.linalg.norm(s) < 1e-12 * max(np.linalg.norm(up), 1e-300):
        raise ValueError("camera up vector is parallel to the view direction (or zero)")
    s = s / np.linalg.norm(s)
    u = np.cross(s, f)
    view = np.eye(4)
    view[0, :3], view[1, :3], view[2, :3] = s, u, -f
    view[:3, 3] = -view[:3, :3] @ eye
    return view


def _fail(scene, msg):
    raise ValueError(f"{getattr(scene, 'source', '<memory>')}: {msg}")


# ---------------------------------------------------------------------------------------
# Screen-space setup: snapped vertices -> records


def _edge_dda(xa, ya, xb, yb, y, left):
    """Per-edge DDA state at row y (arrays): x, k, e, m, md (see model/rasterizer.py)."""
    dx, dy = xb - xa, yb - ya
    ok = dy > 0
    dys = np.where(ok, dy, 1)
    d = 256 * dys
    n = dx * (256 * y + 128 - ya) + xa * dys
    mm = n + np.where(left, 128 * dys - 1, -128 * dys - 1)
    x = mm // d
    e = mm - x * d - d
    k = dx // dys
    m = 256 * (dx - k * dys)
    return {"x": np.where(ok, x, 0), "k": np.where(ok, k, 0), "e": np.where(ok, e, -1),
            "m": np.where(ok, m, 0), "md": np.where(ok, m - d, -1)}


def setup_triangles(sub, w, values, modes, width, height, constants, *,
                    source=None, p: RasterizerParams | None = None, stats=None,
                    **extra) -> FrameSetup:
    """Records of triangles given in screen space.

    sub : (T, 3, 2) int SUBPIXEL codes of the vertices (any order and winding).
    w : (T, 3) positive eye depths (q = 1/w).
    values : plane -> (T, 3) vertex values in WC units (every plane of PLANES but q).
    modes : attribute -> "homogeneous" | "linear" (ATTRIBUTES keys).
    constants : MATRIX_FIELDS and "material" -> (T,) integer codes.
    Drops zero-area triangles and those with no screen row or column (counted in
    ``stats``: ``degenerate``, ``empty``).
    """
    p = p or RasterizerParams()
    stats = dict(stats or {})
    sub = np.asarray(sub, dtype=np.int64).reshape(-1, 3, 2)
    T = sub.shape[0]
    w = np.asarray(w, dtype=np.float64).reshape(T, 3)
    source = np.arange(T) if source is None else np.asarray(source)
    if T and (not np.all(np.isfinite(w)) or w.min() <= 0):
        raise ValueError("every vertex needs a finite w > 0 (clip against the near plane)")
    lim = GUARD_BAND * 256 + 256
    if T and np.abs(sub).max() > lim:
        raise ValueError(f"a vertex lies outside the guard band (|code| > {lim}): clip first")
    # sort by (y, x)
    key = (sub[:, :, 1] + (1 << 23)) * (1 << 24) + sub[:, :, 0] + (1 << 23)
    order = np.argsort(key, axis=1, kind="stable")
    take = np.take_along_axis
    sub = take(sub, order[:, :, None], axis=1)
    w = take(w, order, axis=1)
    values = {k: take(np.asarray(v, dtype=np.float64).reshape(T, 3), order, axis=1)
              for k, v in values.items()}
    X, Y = sub[:, :, 0], sub[:, :, 1]
    area2 = (X[:, 1] - X[:, 0]) * (Y[:, 2] - Y[:, 0]) - (X[:, 2] - X[:, 0]) * (Y[:, 1] - Y[:, 0])
    ytop = np.clip(_ceil_div(Y[:, 0] - 128, 256), 0, height)
    ymid = np.clip(_ceil_div(Y[:, 1] - 128, 256), 0, height)
    ybot = np.clip(_ceil_div(Y[:, 2] - 128, 256), 0, height)
    off = (ybot == ytop) | (X.max(axis=1) < 128) | (X.min(axis=1) > 256 * (width - 1) + 128)
    degenerate = area2 == 0
    keep = ~degenerate & ~off
    stats["degenerate"] = stats.get("degenerate", 0) + int(degenerate.sum())
    stats["empty"] = stats.get("empty", 0) + int((off & ~degenerate).sum())
    sel = np.nonzero(keep)[0]
    sub, w, X, Y, area2 = sub[sel], w[sel], X[sel], Y[sel], area2[sel]
    values = {k: v[sel] for k, v in values.items()}
    constants = {k: np.asarray(v, dtype=np.int64).reshape(-1)[sel] for k, v in constants.items()}
    source = source[sel]
    ys, ym, ye = ytop[sel], ymid[sel], ybot[sel]
    T = sel.size

    rec = {"y_start": ys, "rows_upper": ym - ys, "rows_lower": ye - ym}
    # long edge on the left (dir 0) when V1 is right of it
    d = ((X[:, 1] - X[:, 0]) * (Y[:, 2] - Y[:, 0]) - (X[:, 2] - X[:, 0]) * (Y[:, 1] - Y[:, 0]) <= 0)
    d = d.astype(np.int64)
    rec["dir"] = d
    edges = {"l": _edge_dda(X[:, 0], Y[:, 0], X[:, 2], Y[:, 2], ys, d == 0),
             "u": _edge_dda(X[:, 0], Y[:, 0], X[:, 1], Y[:, 1], ys, d == 1),
             "b": _edge_dda(X[:, 1], Y[:, 1], X[:, 2], Y[:, 2], ym, d == 1)}
    unused = {"u": rec["rows_upper"] == 0, "b": rec["rows_lower"] == 0}
    dummy = {"x": 0, "k": 0, "e": -1, "m": 0, "md": -1}
    for e, dda in edges.items():
        for f in EDGE_FIELDS:
            v = dda[f]
            if e in unused:
                v = np.where(unused[e], dummy[f], v)
            rec[f"{e}_{f}"] = _wrap(v, p.x_bits) if f == "k" else v
    hmax = 1 << (p.x_bits - 1)
    if T and max(np.abs(rec[f"{e}_x"]).max() for e in ("l", "u", "b")) >= hmax:
        raise ValueError(f"an edge's first x does not fit {p.x_bits} bits: guard band too wide")

    # planes: q_hat per triangle, V_norm per plane
    q = 1.0 / w
    q_scale = 1.0 / q.max(axis=1) if T else np.zeros(0)
    q_hat = q * q_scale[:, None]
    homogeneous = {pl: (PLANE_ATTRIBUTE[pl] is not None and modes[PLANE_ATTRIBUTE[pl]]
                        == "homogeneous") for pl in PLANES}
    tex_offset = np.zeros((T, 4))
    for i, pl in enumerate(("u", "v", "s", "t")):
        v = values[pl]
        tex_offset[:, i] = np.floor((v.min(axis=1) + v.max(axis=1)) / 2 + 0.5) if T else 0
        values[pl] = v - tex_offset[:, i:i + 1]
    clamped = 0
    for pl, fmt in PLANE_FORMAT.items():
        # V_norm = V / R in [-1, 1] (signed) or [0, 1]: R itself is allowed (it
        # saturates in Perspective); the accumulators keep one more bit of headroom
        hi = float(1 << fmt.int_bits)
        lo = -hi if fmt.signed else 0.0
        v = values[pl]
        clamped += int(((v < lo) | (v > hi)).sum())
        values[pl] = np.clip(v, lo, hi)
    stats["clamped_values"] = stats.get("clamped_values", 0) + clamped
    plane_vertex = {"q": q_hat}
    for pl, fmt in PLANE_FORMAT.items():
        vn = values[pl] / float(1 << fmt.int_bits)
        plane_vertex[pl] = vn * q_hat if homogeneous[pl] else vn
    values = {"q": q_hat, **values}

    A = p.acc_bits
    scale = float(1 << (A - 2))
    bias = (1 << (A - p.frag_bits - 1)) if A > p.frag_bits else 0
    # anchor: the pixel whose cell holds the centroid, moved onto the triangle's
    # visible rows and the screen's columns (so no covered pixel is far from it)
    xa = np.clip(np.floor(X.sum(axis=1) / (3 * 256)), 0, width - 1).astype(np.int64)
    ya = np.clip(np.floor(Y.sum(axis=1) / (3 * 256)), ys, ye - 1).astype(np.int64)
    xc, yc = 256 * xa + 128, 256 * ya + 128
    # integer edge functions at the anchor centre: barycentrics are E_i / area2
    ea = [_obj((X[:, (i + 2) % 3] - X[:, (i + 1) % 3]) * (yc - Y[:, (i + 1) % 3])
               - (Y[:, (i + 2) % 3] - Y[:, (i + 1) % 3]) * (xc - X[:, (i + 1) % 3]))
          for i in range(3)]
    dx1, dx2, dy1, dy2 = (_obj(v) for v in (X[:, 1] - X[:, 0], X[:, 2] - X[:, 0],
                                             Y[:, 1] - Y[:, 0], Y[:, 2] - Y[:, 0]))
    den = _obj(area2)
    x_clip = np.where(d == 0, 0, width - 1)
    k_long = _obj(edges["l"]["k"])  # unwrapped
    for pl in PLANES:
        # vertex values rounded to the accumulator's LSB; then the plane through them
        # in exact rational arithmetic (Python ints), each coefficient rounded once
        vc = [_obj(np.floor(plane_vertex[pl][:, i] * scale + 0.5).astype(np.int64))
              for i in range(3)]
        dv1, dv2 = vc[1] - vc[0], vc[2] - vc[0]
        cdx = _round_div((dv1 * dy2 - dv2 * dy1) * 256, den)
        cdy = _round_div((dv2 * dx1 - dv1 * dx2) * 256, den)
        anchor = _round_div(ea[0] * vc[0] + ea[1] * vc[1] + ea[2] * vc[2], den)
        col = anchor + bias + _obj(x_clip - xa) * cdx + _obj(ys - ya) * cdy
        rec[f"{pl}_col"] = _objwrap(col, A)
        rec[f"{pl}_edge"] = _objwrap(col + _obj(rec["l_x"] - x_clip) * cdx, A)
        rec[f"{pl}_step"] = _objwrap(np.where(d == 0, cdx, -cdx), A)
        rec[f"{pl}_dy"] = _objwrap(cdy, A)
        rec[f"{pl}_inc0"] = _objwrap(cdy + k_long * cdx, A)
        rec[f"{pl}_inc1"] = _objwrap(cdy + (k_long + 1) * cdx, A)
    for c in (*MATRIX_FIELDS, "material"):
        rec[c] = constants[c]
    for k, fmt in p.record_formats.items():
        rec[k] = fmt.check_codes(np.asarray(rec[k], dtype=np.int64), f"setup record {k}")
    stats["records"] = int(T)
    return FrameSetup(
        width=int(width), height=int(height), records=rec, state={"x_max": int(width) - 1},
        modes=dict(modes), subpixel=sub, w=w, q_scale=q_scale, values=values,
        plane_vertex=plane_vertex, homogeneous=homogeneous, source=source,
        tex_offset=tex_offset, stats=stats, **extra)


def plane_values(fs: FrameSetup, tri, x, y, *, normalised: bool = False) -> dict:
    """Exact value of every plane at pixel centres (x + 0.5, y + 0.5) of records ``tri``,
    in float64 from the setup's float data and its snapped vertices: homogeneous planes
    perspective-correct, sum(l_i q_i V_i) / sum(l_i q_i) with screen barycentrics l_i,
    linear ones sum(l_i V_i). WC units, or (``normalised``) what the plane itself holds
    (q_hat, V_norm)."""
    tri = np.asarray(tri, dtype=np.int64)
    X = fs.subpixel[tri, :, 0].astype(np.float64)
    Y = fs.subpixel[tri, :, 1].astype(np.float64)
    xc = 256.0 * np.asarray(x) + 128.0
    yc = 256.0 * np.asarray(y) + 128.0
    lam = []
    for i in range(3):
        a, b = (i + 1) % 3, (i + 2) % 3
        lam.append((X[:, b] - X[:, a]) * (yc - Y[:, a]) - (Y[:, b] - Y[:, a]) * (xc - X[:, a]))
    total = lam[0] + lam[1] + lam[2]
    lam = [v / total for v in lam]
    out = {}
    src = fs.plane_vertex if normalised else fs.values
    q = fs.values["q"][tri]
    for pl in PLANES:
        V = src[pl][tri]
        if normalised or not fs.homogeneous[pl]:
            out[pl] = lam[0] * V[:, 0] + lam[1] * V[:, 1] + lam[2] * V[:, 2]
        else:
            den = lam[0] * q[:, 0] + lam[1] * q[:, 1] + lam[2] * q[:, 2]
            out[pl] = (lam[0] * q[:, 0] * V[:, 0] + lam[1] * q[:, 1] * V[:, 1]
                       + lam[2] * q[:, 2] * V[:, 2]) / den
    return out


# ---------------------------------------------------------------------------------------
# Scene -> eye space -> clip -> screen


def _validate_scene(scene, p: RasterizerParams) -> dict:
    limit = 1 << p.pixel_bits
    for name in ("width", "height"):
        v = getattr(scene, name)
        if not isinstance(v, int | np.integer) or isinstance(v, bool):
            raise TypeError(f"{scene.source}: {name} must be an int, not {v!r}")
        if not 1 <= v <= limit:
            _fail(scene, f"{name} {v} is outside [1, {limit}]: pixel coordinates are "
                         f"{p.pixel_bits}-bit (PIXEL)")
    cam = scene.camera
    for name in ("near", "far", "fov_y_deg"):
        if not math.isfinite(float(getattr(cam, name))):
            _fail(scene, f"camera {name} must be finite, not {getattr(cam, name)!r}")
    if not cam.near > 0:
        _fail(scene, f"camera near must be > 0, not {cam.near}")
    if not cam.far > cam.near:
        _fail(scene, f"camera far ({cam.far}) must be greater than near ({cam.near})")
    if not 0 < cam.fov_y_deg < 180:
        _fail(scene, f"camera fov_y_deg must be in (0, 180), not {cam.fov_y_deg}")
    for name in ("eye", "target", "up"):
        v = np.asarray(getattr(cam, name), dtype=np.float64)
        if v.shape != (3,) or not np.all(np.isfinite(v)):
            _fail(scene, f"camera {name} must be 3 finite numbers, not {getattr(cam, name)!r}")
        if np.abs(v).max() > MAX_COORDINATE:
            _fail(scene, f"camera {name} has a coordinate above {MAX_COORDINATE:g}")
    modes = {}
    for k, v in scene.interpolation.items():
        if k not in ATTRIBUTES:
            _fail(scene, f"interpolation has unknown attribute {k!r} "
                         f"(known: {', '.join(ATTRIBUTES)})")
        if v not in MODES:
            _fail(scene, f"interpolation mode of {k!r} must be 'homogeneous' or 'linear', "
                         f"not {v!r}")
        modes[k] = v
    for k in ATTRIBUTES:
        modes.setdefault(k, "homogeneous")
    if len(scene.materials) > 1 << p.material_bits:
        _fail(scene, f"{len(scene.materials)} materials, but the material index has "
                     f"{p.material_bits} bits (at most {1 << p.material_bits})")
    shapes = {"positions": 3, "normals": 3, "texcoords": 2, "bumpcoords": 2, "tangents": 2,
              "colors": 3}
    for i, mesh in enumerate(scene.meshes):
        if mesh.material not in scene.materials:
            _fail(scene, f"mesh {i} uses unknown material {mesh.material!r}")
        t = np.asarray(mesh.positions).shape[0] if np.ndim(mesh.positions) == 3 else -1
        for name, k in shapes.items():
            a = np.asarray(getattr(mesh, name), dtype=np.float64)
            if a.shape != (t, 3, k):
                _fail(scene, f"mesh {i} {name} has shape {a.shape}, expected "
                             f"({max(t, 0)}, 3, {k})")
            if not np.all(np.isfinite(a)):
                _fail(scene, f"mesh {i} {name} holds a non-finite value")
            if name == "positions" and a.size and np.abs(a).max() > MAX_COORDINATE:
                _fail(scene, f"mesh {i} positions hold a coordinate of magnitude "
                             f"{np.abs(a).max():g}, above {MAX_COORDINATE:g}: clipping in "
                             "float64 would lose the triangle")
    return modes


def _clip_planes(scene) -> np.ndarray:
    """Rows (a, b, c, d): inside when a x_e + b y_e + c z_e + d >= 0."""
    cam, W, H, G = scene.camera, scene.width, scene.height, GUARD_BAND
    fy = 1.0 / math.tan(math.radians(cam.fov_y_deg) / 2)
    sx = fy * H / W
    return np.array([
        [0.0, 0.0, -1.0, -cam.near],          # w >= near
        [0.0, 0.0, 1.0, cam.far],             # w <= far
        [sx, 0.0, -(1 + 2 * G / W), 0.0],     # x_win >= -G
        [-sx, 0.0, -(2 * G / W - 1), 0.0],    # x_win <= G
        [0.0, -fy, -(1 + 2 * G / H), 0.0],    # y_win >= -G
        [0.0, fy, 1 - 2 * G / H, 0.0],        # y_win <= G
    ])


def _clip_polygon(poly: list, planes: np.ndarray) -> list:
    """Sutherland-Hodgman; a new point is computed from the inside vertex outwards."""
    for pl in planes:
        if not poly:
            break
        dist = [float(pl[:3] @ v[:3] + pl[3]) for v in poly]
        out = []
        for i, a in enumerate(poly):
            j = (i + 1) % len(poly)
            b, da, db = poly[j], dist[i], dist[j]
            if da >= 0:
                out.append(a)
            if (da >= 0) != (db >= 0):
                if da >= 0:
                    out.append(a + (da / (da - db)) * (b - a))
                else:
                    out.append(b + (db / (db - da)) * (a - b))
        poly = out
    return poly


def setup_frame(scene, p: RasterizerParams | None = None) -> FrameSetup:
    """Transform, clip, project and set up every triangle of ``scene`` (see the module
    docstring). Raises ValueError (TypeError for wrong types) naming the scene source
    and the offending value for bad input."""
    p = p or RasterizerParams()
    modes = _validate_scene(scene, p)
    cam, W, H = scene.camera, int(scene.width), int(scene.height)
    view = look_at(cam.eye, cam.target, cam.up)
    rot, trans = view[:3, :3], view[:3, 3]
    names = list(scene.materials)
    parts = {k: [] for k in ("pos", "nrm", "tex", "bmp", "col", "tan", "mat")}
    for mesh in scene.meshes:
        t = np.asarray(mesh.positions).shape[0]
        material = scene.materials[mesh.material]
        parts["pos"].append(np.asarray(mesh.positions, dtype=np.float64) @ rot.T + trans)
        parts["nrm"].append(np.asarray(mesh.normals, dtype=np.float64) @ rot.T)
        parts["tex"].append(np.asarray(mesh.texcoords, dtype=np.float64))
        parts["bmp"].append(np.asarray(mesh.bumpcoords, dtype=np.float64))
        parts["col"].append(np.asarray(mesh.colors, dtype=np.float64))
        parts["tan"].append(float(material.bump_amplitude) * np.asarray(mesh.tangents, float))
        parts["mat"].append(np.full(t, names.index(mesh.material)))
    cat = {k: (np.concatenate(v) if v else np.zeros((0, 3, 3 if k not in ("tex", "bmp")
                                                      else 2)))
           for k, v in parts.items() if k not in ("tan", "mat")}
    tangents = np.concatenate(parts["tan"]) if parts["tan"] else np.zeros((0, 3, 2))
    material = np.concatenate(parts["mat"]) if parts["mat"] else np.zeros(0, np.int64)
    # per vertex: P (3), N (3), u v (2), s t (2), C (3)
    attr = np.concatenate([cat["pos"], cat["nrm"], cat["tex"], cat["bmp"], cat["col"]], axis=2)
    n_in = attr.shape[0]
    planes = _clip_planes(scene)
    dist = np.einsum("tvk,pk->tvp", attr[:, :, :3], planes[:, :3]) + planes[:, 3]
    inside = dist >= 0
    all_out = (~inside).all(axis=1)            # (T, planes): wholly outside one plane
    dropped = all_out.any(axis=1)
    partial = ~dropped & ~inside.all(axis=(1, 2))
    stats = {"triangles": int(n_in),
             "behind_near": int(all_out[:, 0].sum()),
             "beyond_far": int((all_out[:, 1] & ~all_out[:, 0]).sum()),
             "outside_guard_band": int((all_out[:, 2:].any(axis=1) & ~all_out[:, :2].any(
                 axis=1)).sum()),
             "clipped": int(partial.sum())}
    whole = np.nonzero(~dropped & ~partial)[0]
    tris, src = [attr[whole]], [whole]
    made = 0
    for t in np.nonzero(partial)[0]:
        poly = _clip_polygon([attr[t, i].copy() for i in range(3)], planes)
        for i in range(1, len(poly) - 1):
            tris.append(np.stack([poly[0], poly[i], poly[i + 1]])[None])
            src.append(np.array([t]))
            made += 1
    stats["clip_triangles"] = made
    attr = np.concatenate(tris)
    source = np.concatenate(src).astype(np.int64)

    P = attr[:, :, 0:3]
    w = -P[:, :, 2]
    fy = 1.0 / math.tan(math.radians(cam.fov_y_deg) / 2)
    sx = fy * H / W
    x_win = (sx * P[:, :, 0] / w + 1) * W / 2
    y_win = (1 - fy * P[:, :, 1] / w) * H / 2
    sub = np.floor(np.stack([x_win, y_win], axis=2) * 256 + 0.5).astype(np.int64)
    # Shading happens on world-aligned axes with the eye at the origin ("WC" of the
    # paper), so that cube maps stay fixed in the world: P_rel = P_world - eye, which is
    # the eye-space position rotated back (rot is orthonormal).
    P_rel = P @ rot
    nrm = attr[:, :, 3:6] @ rot
    length = np.linalg.norm(nrm, axis=2, keepdims=True)
    nrm = np.where(length > 0, nrm / np.where(length > 0, length, 1), 0.0)
    # E = eye - P, scaled per triangle by its largest vertex distance: E stays an affine
    # function over the triangle (so homogeneous interpolation is exact), |E| <= 1, and
    # only R's direction, which the scale does not change, is used.
    dist = np.linalg.norm(P_rel, axis=2, keepdims=True)
    eye = -P_rel / np.maximum(dist.max(axis=1, keepdims=True), 1e-300)
    # the scale must also hold every local light: a far light would not fit otherwise
    eye_w = np.asarray(cam.eye, dtype=np.float64)
    local = [np.asarray(lt.position, dtype=np.float64).reshape(4) for lt in scene.lights]
    local = [pos[:3] / pos[3] - eye_w for pos in local if pos[3] != 0]
    big = max([float(np.abs(P_rel).max()) if P_rel.size else 0.0,
               *(float(np.abs(v).max()) for v in local)])
    shift = math.floor(math.log2(511.0 / big)) if big > 0 else 0
    shift = max(-60, min(60, shift))
    if big * 2.0 ** shift > POSITION.max_code * POSITION.ulp:
        shift -= 1
    n, f = float(cam.near), float(cam.far)
    if modes["depth"] == "linear":
        depth = f * (w - n) / ((f - n) * w)
    else:
        depth = (w - n) / (f - n)
    depth = np.clip(depth, 0.0, 1.0)  # clipped vertices may sit a rounding error outside
    values = {"depth": depth, "u": attr[:, :, 6], "v": attr[:, :, 7], "s": attr[:, :, 8],
              "t": attr[:, :, 9]}
    for i, a in enumerate("xyz"):
        values[f"n{a}"] = nrm[:, :, i]
        values[f"e{a}"] = eye[:, :, i]
        values[f"p{a}"] = P_rel[:, :, i] * 2.0 ** shift
    for i, a in enumerate("rgb"):
        values[f"c{a}"] = attr[:, :, 10 + i]
    mat_codes = BUMP_MATRIX.from_float(tangents, clamp=True)
    lim = (BUMP_MATRIX.min_code * BUMP_MATRIX.ulp, BUMP_MATRIX.max_code * BUMP_MATRIX.ulp)
    stats["bump_matrix_clamped"] = int(((tangents < lim[0]) | (tangents > lim[1])).sum())
    consts = {"material": material[source] if source.size else np.zeros(0, np.int64)}
    for name in MATRIX_FIELDS:
        r, c = int(name[1]), int(name[2])
        consts[name] = mat_codes[source, r, c] if source.size else np.zeros(0, np.int64)
    lights, spots = [], []
    for light in scene.lights:
        pos = np.asarray(light.position, dtype=np.float64).reshape(4)
        if pos[3] != 0:
            lights.append(np.append((pos[:3] / pos[3] - eye_w) * 2.0 ** shift, 1.0))
        else:
            lights.append(np.append(pos[:3], 0.0))
        spots.append(np.asarray(light.spot_direction, dtype=np.float64))
    fs = setup_triangles(
        sub, w, values, modes, W, H, consts, source=source, p=p, stats=stats,
        position_shift=shift, frame_q_max=float((1.0 / w).max()) if w.size else 0.0,
        view=view, lights_eye=np.array(lights).reshape(-1, 4),
        spot_directions_eye=np.array(spots).reshape(-1, 3))
    assert fs.state == rasterizer_state(scene)
    return fs


# ---------------------------------------------------------------------------------------
# Screen-space test triangles (used by the rasterizer's random and edge inputs)


def _random_values(rng, T):
    vals = {}
    for pl, fmt in PLANE_FORMAT.items():
        r = float(1 << fmt.int_bits)
        lo = -0.95 * r if fmt.signed else 0.0
        vals[pl] = rng.uniform(lo, 0.95 * r, (T, 3))
    return vals


def _random_constants(rng, T, p):
    c = {a: rng.integers(-(1 << (p.matrix_bits - 1)), 1 << (p.matrix_bits - 1), T)
         for a in MATRIX_FIELDS}
    c["material"] = rng.integers(0, 1 << p.material_bits, T)
    return c


def random_screen_triangles(rng: np.random.Generator, n: int, width: int, height: int, *,
                            p: RasterizerParams | None = None, modes=None) -> FrameSetup:
    """Setup of ``n`` random screen-space triangles on a width x height screen: a mix
    of small, screen-sized and guard-band-sized ones, slivers, sub-pixel ones, vertices
    on pixel centres, corners and half-pixels, axis-aligned edges and pairs sharing an
    edge; random w (log-uniform in [1, 2**16]), attribute values and modes."""
    p = p or RasterizerParams()
    G = GUARD_BAND
    kind = rng.integers(0, 9, n)
    centre = np.stack([rng.uniform(-2, width + 2, n), rng.uniform(-2, height + 2, n)], axis=1)
    pts = centre[:, None, :] + rng.uniform(-4, 4, (n, 3, 2))
    big = rng.uniform([-width / 2, -height / 2], [1.5 * width, 1.5 * height], (n, 3, 2))
    pts = np.where((kind == 1)[:, None, None], big, pts)
    pts = np.where((kind == 2)[:, None, None], rng.uniform(-G, G, (n, 3, 2)), pts)
    # slivers: the third vertex a few subpixels off the line of the first two
    a, b = big[:, 0], big[:, 1]
    t = rng.uniform(-0.5, 1.5, (n, 1))
    normal = np.stack([a[:, 1] - b[:, 1], b[:, 0] - a[:, 0]], axis=1)
    normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-9)
    sliver = np.stack([a, b, a + t * (b - a) + normal * rng.uniform(-0.08, 0.08, (n, 1))], 1)
    pts = np.where((kind == 3)[:, None, None], sliver, pts)
    sub = np.floor(pts * 256 + 0.5).astype(np.int64)
    centres = (np.floor(pts[:, :, :] * rng.choice([1, 0.25], (n, 1, 1))) / 1) * 256 + 128
    sub = np.where((kind == 4)[:, None, None], centres.astype(np.int64), sub)
    grid = (np.floor(pts * 2) * 128).astype(np.int64)          # corners and half-pixels
    sub = np.where((kind == 5)[:, None, None], grid, sub)
    tiny = (centre[:, None, :] * 256 + rng.integers(-200, 200, (n, 3, 2))).astype(np.int64)
    sub = np.where((kind == 6)[:, None, None], tiny, sub)
    # axis-aligned right triangles with on-centre corners
    c0 = (np.floor(centre) * 256 + 128).astype(np.int64)
    dxy = rng.integers(-6, 7, (n, 2)) * 256
    right = np.stack([c0, c0 + np.stack([dxy[:, 0], 0 * dxy[:, 0]], 1),
                      c0 + np.stack([0 * dxy[:, 1], dxy[:, 1]], 1)], axis=1)
    sub = np.where((kind == 7)[:, None, None], right, sub)
    # pairs sharing an edge: triangle i+1 = (b, a, c') with c' across the edge
    pair = np.nonzero(kind == 8)[0]
    pair = pair[pair + 1 < n]
    if pair.size:
        a, b = sub[pair, 0], sub[pair, 1]
        mid = (a + b) // 2
        sub[pair + 1] = np.stack([b, a, 2 * mid - sub[pair, 2] + rng.integers(-300, 300, (
            pair.size, 2))], axis=1)
    sub = np.clip(sub, -G * 256, G * 256)
    w = np.exp2(rng.uniform(0, 16, (n, 3)))
    if modes is None:
        modes = {k: ("homogeneous", "linear")[int(rng.integers(0, 2))] for k in ATTRIBUTES}
    return setup_triangles(sub, w, _random_values(rng, n), modes, width, height,
                           _random_constants(rng, n, p), p=p)


def edge_screen_triangles(width: int = 16, height: int = 12, *,
                          p: RasterizerParams | None = None) -> FrameSetup:
    """Hand-made triangles (pixel units, then SUBPIXEL) for the fill-rule corner cases
    and the DDA's exact carry (error term reaching exactly zero)."""
    p = p or RasterizerParams()
    c = 0.5  # pixel centre offset
    tris = [
        [(0 + c, 0 + c), (5 + c, 0 + c), (0 + c, 5 + c)],     # every vertex on a centre
        [(0 + c, 5 + c), (5 + c, 0 + c), (5 + c, 5 + c)],     # its partner (shared edge)
        [(8, 1 + c), (12, 1 + c), (10, 4)],                   # horizontal top edge on centres
        [(8, 6), (12, 8 + c), (8, 8 + c)],                    # horizontal bottom edge
        [(3 + c - 0.6, 7), (3 + c + 0.6, 7), (3 + c, 8.2)],   # one pixel
        [(6.1, 9.1), (6.4, 9.2), (6.2, 9.4)],                 # sub-pixel, no row: dropped
        [(6.6, 8.9), (6.9, 9.2), (6.7, 9.8)],                 # one row, no centre covered
        [(1, 1), (15, 11.3), (1.2, 1.3)],                     # sliver
        [(13 + c, 2), (13 + c, 9), (15, 5)],                  # vertical left edge on centres
        [(15 + c, 2), (15 + c, 9), (14, 5)],                  # vertical right edge on centres
        [(-5, -3), (4, 2 + c), (-2, 11)],                     # off the left edge
        [(12, 3), (25, 0), (20, 13)],                         # off the right edge
        [(4, -9), (11, -2), (7, 3 + c)],                      # off the top
        [(-8000, -8000), (8100, -7900), (100, 8100)],         # guard-band giant
        [(2 + c, 9 + c), (5 + c, 9 + c), (2 + c, 11 + c)],    # fan around a centre ...
        [(5 + c, 9 + c), (5 + c, 11 + c), (2 + c, 11 + c)],
        # the long edge (129, 128) -> (895, 897) in subpixels passes the centre of pixel
        # (1, 1) at edge function -1 (255 * 769 - 766 * 256): the DDA's error term hits
        # e + m = 0 exactly, once as a left and once as a right edge
        [(129 / 256, 0.5), (1500 / 256, 500 / 256), (895 / 256, 897 / 256)],
        [(129 / 256, 0.5), (-300 / 256, 500 / 256), (895 / 256, 897 / 256)],
    ]
    sub = np.floor(np.array(tris) * 256 + 0.5).astype(np.int64)
    T = sub.shape[0]
    rng = np.random.default_rng(5)
    w = np.exp2(rng.uniform(0, 8, (T, 3)))
    modes = dict.fromkeys(ATTRIBUTES, "homogeneous")
    return setup_triangles(sub, w, _random_values(rng, T), modes, width, height,
                           _random_constants(rng, T, p), p=p)
