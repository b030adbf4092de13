"""Mesh generators: plane, UV sphere, tessellated hemisphere, explicit triangles; rigid
transforms; per-triangle tangent frames (the bump alignment matrix before amplitude).

Every generator returns a :class:`model.scene.Mesh` (triangle soup: per-triangle vertex
arrays of shape (T, 3, k)) with

* counter-clockwise winding seen from the side the normals point to (front faces;
  the reference renderer does not cull, so this is informational);
* unit vertex normals (exact surface normals, or the hemisphere's tilted ones);
* base map coordinates in [0, 1] times ``texcoord_scale`` for the texture
  coordinates (u, v) and times ``bumpcoord_scale`` for the bump coordinates (s, t):
  a scale of k repeats the map k times across the object;
* vertex colours ``color`` (default white);
* tangents from :func:`tangent_frames`.

Tangent frames (``Mesh.tangents``, (T, 3, 2))
---------------------------------------------
Standard per-triangle tangent computation from the bump coordinates: with edges
e1 = p1 - p0, e2 = p2 - p0 and coordinate differences (ds1, dt1), (ds2, dt2),
det = ds1 dt2 - ds2 dt1,

    dP/ds = (e1 dt2 - e2 dt1) / det,    dP/dt = (e2 ds1 - e1 ds2) / det,

each projected into the triangle's plane (its component along the face normal
removed) and normalised: column 0 is the world direction of +du (increasing s), column
1 that of +dv (increasing t). They are unit length but not forced orthogonal, so a
sheared mapping stays sheared. Where the bump coordinates are degenerate (|det| tiny)
or a projected direction vanishes, the frame is an arbitrary orthonormal pair in the
triangle's plane, (b1, n x b1).
"""

from __future__ import annotations

import math

import numpy as np

from model.scene import Mesh

__all__ = [
    "face_normals",
    "hemisphere",
    "plane",
    "rotation_matrix",
    "tangent_frames",
    "transform",
    "triangles",
    "uv_sphere",
]

_EPS = 1e-12


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.where(n > _EPS, n, 1.0)


def _pair(x, what: str) -> np.ndarray:
    a = np.asarray(x, dtype=np.float64).reshape(-1)
    if a.size == 1:
        a = np.repeat(a, 2)
    if a.shape != (2,):
        raise ValueError(f"{what} is one number or two, not {x!r}")
    return a


def _color(color) -> np.ndarray:
    c = np.asarray(color, dtype=np.float64).reshape(-1)
    if c.size == 1:
        c = np.repeat(c, 3)
    if c.shape != (3,):
        raise ValueError(f"color is one number or three, not {color!r}")
    return c


def face_normals(positions: np.ndarray) -> np.ndarray:
    """(T, 3) unit normals (p1 - p0) x (p2 - p0) of (T, 3, 3) triangles (0 if
    degenerate)."""
    p = np.asarray(positions, dtype=np.float64)
    return _unit(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]))


def tangent_frames(positions: np.ndarray, bumpcoords: np.ndarray) -> np.ndarray:
    """(T, 3, 2) unit directions of +s and +t in each triangle's plane (module
    docstring)."""
    p = np.asarray(positions, dtype=np.float64)
    b = np.asarray(bumpcoords, dtype=np.float64)
    n = face_normals(p)
    e1, e2 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
    d1, d2 = b[:, 1] - b[:, 0], b[:, 2] - b[:, 0]
    det = d1[:, 0] * d2[:, 1] - d2[:, 0] * d1[:, 1]
    # scale-aware threshold: det relative to the coordinate differences' sizes
    size = np.maximum(np.abs(d1).max(axis=1) * np.abs(d2).max(axis=1), _EPS)
    ok = np.abs(det) > 1e-9 * size
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)[:, None]
    ts = (e1 * d2[:, 1:2] - e2 * d1[:, 1:2]) * inv
    tt = (e2 * d1[:, 0:1] - e1 * d2[:, 0:1]) * inv

    def in_plane(v):
        v = v - np.sum(v * n, axis=1, keepdims=True) * n
        length = np.linalg.norm(v, axis=1)
        return v / np.where(length > _EPS, length, 1.0)[:, None], length > _EPS

    ts, ok_s = in_plane(ts)
    tt, ok_t = in_plane(tt)
    good = ok & ok_s & ok_t
    if not good.all():
        # any direction not parallel to n, made orthogonal to it
        helper = np.where(np.abs(n[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
        b1 = _unit(helper - np.sum(helper * n, axis=1, keepdims=True) * n)
        b2 = np.cross(n, b1)
        ts = np.where(good[:, None], ts, b1)
        tt = np.where(good[:, None], tt, b2)
    return np.stack([ts, tt], axis=-1)


def _mesh(positions, normals, base, *, material, texcoord_scale, bumpcoord_scale, color,
          colors=None, bumpbase=None) -> Mesh:
    positions = np.asarray(positions, dtype=np.float64)
    t = positions.shape[0]
    texcoords = np.asarray(base, dtype=np.float64) * _pair(texcoord_scale, "texcoord_scale")
    bb = base if bumpbase is None else bumpbase
    bumpcoords = np.asarray(bb, dtype=np.float64) * _pair(bumpcoord_scale, "bumpcoord_scale")
    if colors is None:
        colors = np.broadcast_to(_color(color), (t, 3, 3)).copy()
    return Mesh(positions=positions, normals=np.asarray(normals, dtype=np.float64),
                texcoords=texcoords, bumpcoords=bumpcoords,
                tangents=tangent_frames(positions, bumpcoords),
                colors=np.asarray(colors, dtype=np.float64), material=material)


def _quads_to_triangles(grid_p, grid_n, grid_uv):
    """Split a (R+1, C+1) vertex grid into 2 R C triangles: (a, b, c), (a, c, d) with
    a = [r, k], b = [r+1, k], c = [r+1, k+1], d = [r, k+1]."""
    a = (slice(0, -1), slice(0, -1))
    b = (slice(1, None), slice(0, -1))
    c = (slice(1, None), slice(1, None))
    d = (slice(0, -1), slice(1, None))
    out = []
    for g in (grid_p, grid_n, grid_uv):
        t1 = np.stack([g[a], g[b], g[c]], axis=2)
        t2 = np.stack([g[a], g[c], g[d]], axis=2)
        both = np.stack([t1, t2], axis=2)          # (R, C, 2, 3, k)
        out.append(both.reshape(-1, 3, g.shape[-1]))
    return out


def plane(size=2.0, subdivisions=1, *, material: str, texcoord_scale=1.0,
          bumpcoord_scale=1.0, color=1.0) -> Mesh:
    """A plane in y = 0, centred at the origin, normal +y: ``size`` = (width along x,
    depth along z) (one number: square), ``subdivisions`` quads a side (one number or
    (along x, along z)), 2 triangles a quad. u runs 0..1 along +x, v 0..1 along +z
    (so seen from above with -z at the top of the image, the map is upright)."""
    sx, sz = _pair(size, "size")
    if not (sx > 0 and sz > 0):
        raise ValueError(f"size must be positive, not {size!r}")
    nx, nz = (int(v) for v in np.broadcast_to(np.asarray(subdivisions), (2,)))
    if nx < 1 or nz < 1:
        raise ValueError(f"subdivisions must be >= 1, not {subdivisions!r}")
    u = np.linspace(0, 1, nx + 1)
    v = np.linspace(0, 1, nz + 1)
    vv, uu = np.meshgrid(v, u, indexing="ij")        # rows: z, columns: x
    p = np.stack([(uu - 0.5) * sx, np.zeros_like(uu), (vv - 0.5) * sz], axis=-1)
    n = np.broadcast_to([0.0, 1.0, 0.0], p.shape)
    uv = np.stack([uu, vv], axis=-1)
    # rows go +z (down, seen from +y with -z up), columns +x (right): a -> b -> c
    # goes down then right, counter-clockwise seen from +y
    tp, tn, tuv = _quads_to_triangles(p, n, uv)
    return _mesh(tp, tn, tuv, material=material, texcoord_scale=texcoord_scale,
                 bumpcoord_scale=bumpcoord_scale, color=color)


def _sphere_point(theta, phi):
    """Unit direction at polar angle theta from +y and longitude phi from +z toward +x."""
    theta, phi = np.broadcast_arrays(np.asarray(theta, np.float64), np.asarray(phi, np.float64))
    st = np.sin(theta)
    return np.stack([st * np.sin(phi), np.cos(theta), st * np.cos(phi)], axis=-1)


def _sphere_band(radius, thetas, segments, vmax):
    """Triangles of the latitude bands between consecutive ``thetas``, (u, v) =
    (phi / 2 pi, theta / vmax). A band that touches a pole (theta = 0 or pi) is a fan
    whose pole vertex is exactly (0, +-1, 0) and gets the middle u of its segment."""
    thetas = np.asarray(thetas, dtype=np.float64)
    phis = np.linspace(0, 2 * np.pi, segments + 1)
    k = np.arange(segments)
    mid_u = (k + 0.5) / segments
    pos, nor, uv = [], [], []

    def add(d, uvs):
        pos.append(d * radius)
        nor.append(d)
        uv.append(uvs)

    def ring(theta, kk):
        return _sphere_point(theta, phis[kk]), np.stack(
            [phis[kk] / (2 * np.pi), np.full(segments, theta / vmax)], -1)

    north = thetas[0] == 0
    south = thetas[-1] == np.pi
    if north:
        t1 = thetas[1]
        pole = np.broadcast_to([0.0, 1.0, 0.0], (segments, 3))
        (pl, ul), (pr, ur) = ring(t1, k), ring(t1, k + 1)
        # pole, lower left, lower right: counter-clockwise seen from outside
        add(np.stack([pole, pl, pr], axis=1),
            np.stack([np.stack([mid_u, np.zeros(segments)], -1), ul, ur], axis=1))
    inner = thetas[1 if north else 0:len(thetas) - 1 if south else len(thetas)]
    if inner.size >= 2:
        tt, pp = np.meshgrid(inner, phis, indexing="ij")
        d = _sphere_point(tt, pp)
        g_uv = np.stack([pp / (2 * np.pi), tt / vmax], axis=-1)
        # rows: theta increasing (down), columns: phi increasing (toward +x seen from
        # +z, i.e. right): a -> b -> c goes down then right, counter-clockwise
        tp, tn, tuv = _quads_to_triangles(d * radius, d, g_uv)
        pos.append(tp)
        nor.append(tn)
        uv.append(tuv)
    if south:
        t0 = thetas[-2]
        pole = np.broadcast_to([0.0, -1.0, 0.0], (segments, 3))
        (pl, ul), (pr, ur) = ring(t0, k), ring(t0, k + 1)
        # upper left, pole, upper right: counter-clockwise seen from outside
        add(np.stack([pl, pole, pr], axis=1),
            np.stack([ul, np.stack([mid_u, np.full(segments, np.pi / vmax)], -1), ur],
                     axis=1))
    return np.concatenate(pos), np.concatenate(nor), np.concatenate(uv)


def uv_sphere(radius=1.0, rings=16, segments=32, *, material: str, texcoord_scale=1.0,
              bumpcoord_scale=1.0, color=1.0) -> Mesh:
    """A closed UV sphere centred at the origin: ``rings`` latitude bands (>= 2) times
    ``segments`` longitude segments (>= 3), fans at the poles, exact unit normals.
    u = longitude / 2 pi (0 at +z, increasing toward +x), v = polar angle / pi (0 at the
    north pole +y); the seam at u = 0/1 duplicates its vertices."""
    if rings < 2 or segments < 3:
        raise ValueError(f"a sphere needs rings >= 2 and segments >= 3, not {rings}, {segments}")
    if not radius > 0:
        raise ValueError(f"radius must be positive, not {radius!r}")
    thetas = np.linspace(0, np.pi, rings + 1)
    p, n, uv = _sphere_band(radius, thetas, segments, np.pi)
    return _mesh(p, n, uv, material=material, texcoord_scale=texcoord_scale,
                 bumpcoord_scale=bumpcoord_scale, color=color)


def hemisphere(radius=1.0, rings=4, segments=8, *, normal_tilt_deg=None, material: str,
               texcoord_scale=1.0, bumpcoord_scale=1.0, color=1.0) -> Mesh:
    """The upper half (y >= 0) of a sphere centred at the origin, open at the equator:
    ``rings`` bands (>= 1) from the pole to the equator, ``segments`` (>= 3) around;
    u = longitude / 2 pi, v = polar angle / (pi/2) (1 at the equator).

    Vertex normals: the exact sphere normals, or, with ``normal_tilt_deg`` = a (in
    [0, 90]), the paper's simulated curvature (Figure 3-5, Table 1): each vertex normal
    of a triangle is the triangle's face normal rotated by exactly a degrees toward that
    vertex's sphere normal (in the plane of the two; where they coincide the face normal
    itself). a = 0 gives flat shading."""
    if rings < 1 or segments < 3:
        raise ValueError(f"a hemisphere needs rings >= 1 and segments >= 3, not "
                         f"{rings}, {segments}")
    if not radius > 0:
        raise ValueError(f"radius must be positive, not {radius!r}")
    thetas = np.linspace(0, np.pi / 2, rings + 1)
    p, n, uv = _sphere_band(radius, thetas, segments, np.pi / 2)
    if normal_tilt_deg is not None:
        if not 0 <= normal_tilt_deg <= 90:
            raise ValueError(f"normal_tilt_deg must be in [0, 90], not {normal_tilt_deg!r}")
        n = tilted_normals(p, n, normal_tilt_deg)
    return _mesh(p, n, uv, material=material, texcoord_scale=texcoord_scale,
                 bumpcoord_scale=bumpcoord_scale, color=color)


def tilted_normals(positions, target_normals, tilt_deg) -> np.ndarray:
    """(T, 3, 3): each triangle's face normal rotated by ``tilt_deg`` toward each
    vertex's ``target_normals`` (Rodrigues, axis f x n; the face normal where the two
    are parallel). The face normal is oriented to the targets' side."""
    f = face_normals(positions)
    tn = np.asarray(target_normals, dtype=np.float64)
    flip = np.sum(f * tn.mean(axis=1), axis=1) < 0
    f = np.where(flip[:, None], -f, f)
    fb = np.broadcast_to(f[:, None, :], tn.shape)
    axis = np.cross(fb, tn)
    s = np.linalg.norm(axis, axis=-1, keepdims=True)
    toward = np.cross(axis / np.where(s > _EPS, s, 1.0), fb)   # unit, in the plane, toward n
    a = math.radians(tilt_deg)
    out = fb * math.cos(a) + toward * math.sin(a)
    return np.where(s > _EPS, out, fb)


def triangles(vertices, indices=None, *, material: str, normals=None, texcoords=None,
              bumpcoords=None, colors=None, texcoord_scale=1.0, bumpcoord_scale=1.0,
              color=1.0) -> Mesh:
    """Explicit triangles: ``vertices`` (V, 3); ``indices`` (T, 3) into them (default:
    consecutive triples, V a multiple of 3). Optional per-vertex ``normals`` (V, 3;
    default: each triangle's face normal, flat), ``texcoords`` (V, 2; default 0),
    ``bumpcoords`` (V, 2; default the texcoords, before scaling), ``colors`` (V, 3;
    default ``color``). Normals are normalised. Degenerate (zero-area) triangles raise
    ``ValueError``."""
    v = np.asarray(vertices, dtype=np.float64)
    if v.ndim != 2 or v.shape[1] != 3 or v.shape[0] < 3:
        raise ValueError(f"vertices must be at least 3 points [x, y, z], not shape {v.shape}")
    if indices is None:
        if v.shape[0] % 3:
            raise ValueError(f"without indices the vertex count must be a multiple of 3, "
                             f"not {v.shape[0]}")
        idx = np.arange(v.shape[0]).reshape(-1, 3)
    else:
        idx = np.asarray(indices)
        if idx.ndim != 2 or idx.shape[1] != 3 or not np.issubdtype(idx.dtype, np.integer):
            raise ValueError(f"indices must be integer triples, not shape {idx.shape}")
        if idx.min() < 0 or idx.max() >= v.shape[0]:
            raise ValueError(f"indices must be in [0, {v.shape[0] - 1}]")
    pos = v[idx]
    area = np.linalg.norm(np.cross(pos[:, 1] - pos[:, 0], pos[:, 2] - pos[:, 0]), axis=1)
    if np.any(area <= 1e-12 * max(1.0, float(np.abs(v).max()) ** 2)):
        raise ValueError(f"triangle {int(np.argmax(area <= 1e-12))} is degenerate (zero area)")

    def per_vertex(arr, k, what):
        a = np.asarray(arr, dtype=np.float64)
        if a.shape != (v.shape[0], k):
            raise ValueError(f"{what} must be one [{k} numbers] per vertex, "
                             f"{v.shape[0]} in all, not shape {a.shape}")
        return a[idx]

    if normals is None:
        nor = np.repeat(face_normals(pos)[:, None, :], 3, axis=1)
    else:
        nor = per_vertex(normals, 3, "normals")
        if np.any(np.linalg.norm(nor, axis=-1) <= _EPS):
            raise ValueError("normals must be non-zero")
        nor = _unit(nor)
    base = np.zeros((idx.shape[0], 3, 2)) if texcoords is None else per_vertex(
        texcoords, 2, "texcoords")
    bbase = None if bumpcoords is None else per_vertex(bumpcoords, 2, "bumpcoords")
    cols = None if colors is None else per_vertex(colors, 3, "colors")
    return _mesh(pos, nor, base, material=material, texcoord_scale=texcoord_scale,
                 bumpcoord_scale=bumpcoord_scale, color=color, colors=cols, bumpbase=bbase)


def rotation_matrix(rotate_deg=(0.0, 0.0, 0.0)) -> np.ndarray:
    """(3, 3) rotation about the world x axis, then y, then z (degrees, right-handed):
    R = Rz @ Ry @ Rx."""
    ax, ay, az = (math.radians(a) for a in rotate_deg)
    cx, sx, cy, sy, cz, sz = (math.cos(ax), math.sin(ax), math.cos(ay), math.sin(ay),
                              math.cos(az), math.sin(az))
    rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return rz @ ry @ rx


def transform(mesh: Mesh, *, translate=(0.0, 0.0, 0.0), scale=1.0,
              rotate_deg=(0.0, 0.0, 0.0)) -> Mesh:
    """A new mesh: p' = R (S p) + translate (scale, then rotate x, y, z, then move);
    normals by the inverse transpose, R S^-1 n, renormalised; tangents recomputed.
    ``scale`` is one number or three, all positive (a mirror would flip the winding)."""
    s = np.asarray(scale, dtype=np.float64).reshape(-1)
    if s.size == 1:
        s = np.repeat(s, 3)
    if s.shape != (3,) or np.any(s <= 0):
        raise ValueError(f"scale must be one positive number or three, not {scale!r}")
    r = rotation_matrix(rotate_deg)
    t = np.asarray(translate, dtype=np.float64).reshape(3)
    pos = (mesh.positions * s) @ r.T + t
    nor = _unit((mesh.normals / s) @ r.T)
    return Mesh(positions=pos, normals=nor, texcoords=mesh.texcoords.copy(),
                bumpcoords=mesh.bumpcoords.copy(),
                tangents=tangent_frames(pos, mesh.bumpcoords),
                colors=mesh.colors.copy(), material=mesh.material)
