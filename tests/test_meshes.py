import math

import numpy as np
import pytest

from model import meshes
from model.meshes import face_normals, tangent_frames

GENERATED = {
    "plane": lambda: meshes.plane((3, 2), (4, 3), material="m", texcoord_scale=(2, 5)),
    "sphere": lambda: meshes.uv_sphere(1.5, 7, 11, material="m"),
    "hemisphere": lambda: meshes.hemisphere(2.0, 3, 9, material="m"),
    "tilted": lambda: meshes.hemisphere(1.0, 3, 8, normal_tilt_deg=20, material="m"),
    "triangles": lambda: meshes.triangles([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0.5]],
                                          [[0, 1, 2], [1, 3, 2]], material="m"),
}


def angle_deg(a, b):
    """Angle between vectors along the last axis, accurate near 0 (atan2 form)."""
    a, b = np.broadcast_arrays(a, b)
    return np.degrees(np.arctan2(np.linalg.norm(np.cross(a, b), axis=-1), np.sum(a * b, -1)))


def edges_of(mesh, decimals=9):
    """Undirected edges between welded vertices -> count of triangles using them."""
    keys = np.round(mesh.positions, decimals).reshape(-1, 3)
    _, ids = np.unique(keys, axis=0, return_inverse=True)
    ids = ids.reshape(-1, 3)
    count = {}
    for tri in ids:
        for k in range(3):
            e = tuple(sorted((int(tri[k]), int(tri[(k + 1) % 3]))))
            count[e] = count.get(e, 0) + 1
    return count, int(ids.max()) + 1


@pytest.mark.parametrize("name", list(GENERATED))
def test_mesh_properties(name):
    m = GENERATED[name]()
    t = m.positions.shape[0]
    for arr, k in ((m.positions, 3), (m.normals, 3), (m.texcoords, 2), (m.bumpcoords, 2),
                   (m.colors, 3)):
        assert arr.shape == (t, 3, k) and arr.dtype == np.float64
    assert m.tangents.shape == (t, 3, 2)
    assert np.allclose(np.linalg.norm(m.normals, axis=-1), 1, atol=1e-12)
    assert np.allclose(np.linalg.norm(m.tangents, axis=1), 1, atol=1e-12)
    f = face_normals(m.positions)
    assert np.all(np.linalg.norm(f, axis=1) > 0.99)          # no degenerate triangles
    # counter-clockwise seen from the normals' side
    assert np.all(np.einsum("tc,tvc->tv", f, m.normals) > 0)
    # tangents lie in the triangle's plane
    assert np.abs(np.einsum("tc,tck->tk", f, m.tangents)).max() < 1e-12
    assert np.all(m.colors == 1)


def test_sphere_closed_and_exact():
    r = 1.5
    m = meshes.uv_sphere(r, 7, 11, material="m")
    assert m.positions.shape[0] == 2 * 11 + 2 * 11 * 5
    assert np.allclose(np.linalg.norm(m.positions, axis=-1), r)
    assert np.allclose(m.normals, m.positions / r)           # exact sphere normals
    count, v = edges_of(m)
    assert set(count.values()) == {2}                         # closed, manifold
    assert v - len(count) + m.positions.shape[0] == 2         # Euler: a sphere
    # u: longitude from +z toward +x; v: polar angle from +y
    p, uv = m.positions.reshape(-1, 3), m.texcoords.reshape(-1, 2)
    side = np.abs(p[:, 1]) < r * 0.999
    lon = np.arctan2(p[side, 0], p[side, 2]) % (2 * np.pi)
    u = uv[side, 0] % 1.0
    assert np.allclose(np.minimum(np.abs(lon / (2 * np.pi) - u),
                                  1 - np.abs(lon / (2 * np.pi) - u)), 0, atol=1e-12)
    assert np.allclose(np.arccos(p[:, 1] / r) / np.pi, uv[:, 1])


def test_hemisphere_open_at_equator():
    m = meshes.hemisphere(2.0, 3, 9, material="m")
    assert m.positions[..., 1].min() >= -1e-12
    assert m.positions.shape[0] == 9 + 2 * 9 * 2
    count, _ = edges_of(m)
    keys = np.unique(np.round(m.positions, 9).reshape(-1, 3), axis=0)
    boundary = [e for e, c in count.items() if c == 1]
    assert set(count.values()) == {1, 2}
    assert len(boundary) == 9
    for a, b in boundary:                                      # boundary = the equator
        assert abs(keys[a][1]) < 1e-9 and abs(keys[b][1]) < 1e-9
    assert np.allclose(m.normals, m.positions / 2.0)
    assert m.texcoords[..., 1].max() == pytest.approx(1.0)


@pytest.mark.parametrize("tilt", [0.0, 5.0, 10.0, 20.0, 30.0, 45.0])
def test_hemisphere_normal_tilt(tilt):
    """Each vertex normal is the face normal rotated by exactly ``tilt`` toward the
    vertex's sphere normal (the paper's simulated curvature)."""
    exact = meshes.hemisphere(1.0, 3, 8, material="m")
    m = meshes.hemisphere(1.0, 3, 8, normal_tilt_deg=tilt, material="m")
    assert np.array_equal(m.positions, exact.positions)
    f = face_normals(m.positions)[:, None, :]
    s = exact.normals
    assert np.allclose(angle_deg(f, m.normals), tilt, atol=1e-9)
    # in the plane of the face normal and the sphere normal, on the sphere normal's side
    plane_n = np.cross(np.broadcast_to(f, s.shape), s)
    assert np.abs(np.sum(plane_n * m.normals, -1)).max() < 1e-12
    if tilt > 0:
        toward = s - np.sum(f * s, -1, keepdims=True) * f
        assert np.all(np.sum(toward * m.normals, -1) > 0)
    if tilt == 0:
        assert np.allclose(m.normals, np.broadcast_to(f, s.shape))
    # the sphere normal is 16-26 degrees from the face normal at 3 x 8: a tilt of
    # that size reproduces the true normals closely, a large one overshoots
    true_ang = angle_deg(f, s)
    assert 16 < true_ang.min() and true_ang.max() < 27
    assert np.allclose(angle_deg(m.normals, s), np.abs(true_ang - tilt), atol=1e-9)


def test_plane_coordinates_and_frame():
    m = meshes.plane((4, 2), 2, material="m", texcoord_scale=(3, 5), bumpcoord_scale=7)
    p = m.positions.reshape(-1, 3)
    assert np.allclose(p[:, 1], 0)
    assert (p[:, 0].min(), p[:, 0].max(), p[:, 2].min(), p[:, 2].max()) == (-2, 2, -1, 1)
    uv = m.texcoords.reshape(-1, 2)
    assert np.allclose(uv[:, 0], (p[:, 0] + 2) / 4 * 3)      # u: 0..repeat along +x
    assert np.allclose(uv[:, 1], (p[:, 2] + 1) / 2 * 5)      # v: 0..repeat along +z
    assert np.allclose(m.bumpcoords.reshape(-1, 2), np.stack(
        [(p[:, 0] + 2) / 4, (p[:, 2] + 1) / 2], -1) * 7)
    assert np.allclose(m.normals, [0, 1, 0])
    assert np.allclose(m.tangents[:, :, 0], [1, 0, 0])        # +du along +x
    assert np.allclose(m.tangents[:, :, 1], [0, 0, 1])        # +dv along +z
    assert m.positions.shape[0] == 8


def test_tangents_follow_bump_coordinates():
    """Moving along +s inside a triangle moves along column 0 (in-plane part)."""
    rng = np.random.default_rng(1)
    p = rng.normal(size=(200, 3, 3))
    b = rng.normal(size=(200, 3, 2))
    t = tangent_frames(p, b)
    # the position as an affine function of (s, t): solve for dP/ds, dP/dt
    e = np.stack([p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]], 1)          # (T, 2, 3)
    d = np.stack([b[:, 1] - b[:, 0], b[:, 2] - b[:, 0]], 1)          # (T, 2, 2)
    grads = np.linalg.solve(d, e)                                    # rows dP/ds, dP/dt
    f = face_normals(p)
    for k in range(2):
        g = grads[:, k]
        g = g - np.sum(g * f, 1, keepdims=True) * f
        g /= np.linalg.norm(g, axis=1, keepdims=True)
        assert np.allclose(t[:, :, k], g)


def test_tangents_degenerate_coordinates():
    p = np.array([[[0, 0, 0], [1, 0, 0], [0, 0, -1]]], dtype=np.float64)
    b = np.zeros((1, 3, 2))
    t = tangent_frames(p, b)[0]
    n = face_normals(p)[0]
    assert np.allclose(np.linalg.norm(t, axis=0), 1)
    assert abs(t[:, 0] @ t[:, 1]) < 1e-12 and np.allclose(t.T @ n, 0)


def test_transform():
    m = meshes.plane(2, 1, material="m")
    # scale x by 3, rotate 90 degrees about x: +y normal -> +z, +z -> -y; then move
    out = meshes.transform(m, translate=(1, 2, 3), scale=(3, 1, 1), rotate_deg=(90, 0, 0))
    p = out.positions.reshape(-1, 3)
    assert np.allclose(np.sort(np.unique(np.round(p[:, 0], 9))), [-2, 4])
    assert np.allclose(p[:, 2], 3) and np.allclose(np.unique(np.round(p[:, 1], 9)), [1, 3])
    assert np.allclose(out.normals, [0, 0, 1])
    assert np.allclose(out.tangents[:, :, 1], [0, -1, 0])
    assert np.array_equal(out.texcoords, m.texcoords)
    # rotation order: x, then y, then z
    r = meshes.rotation_matrix((90, 90, 0))
    assert np.allclose(r @ [0, 1, 0], [1, 0, 0])   # y -x-> z -y-> x


def test_transform_nonuniform_scale_keeps_normals_perpendicular():
    s = meshes.uv_sphere(1, 6, 10, material="m")
    out = meshes.transform(s, scale=(2, 0.5, 1), rotate_deg=(10, 20, 30))
    # the surface is an ellipsoid; its normal at p is proportional to A^-T A^-1 (p - c)
    assert np.allclose(np.linalg.norm(out.normals, axis=-1), 1)
    r = meshes.rotation_matrix((10, 20, 30))
    a = r @ np.diag([2, 0.5, 1])
    ainv = np.linalg.inv(a)
    expect = out.positions @ (ainv.T @ ainv).T
    expect /= np.linalg.norm(expect, axis=-1, keepdims=True)
    assert np.allclose(out.normals, expect)


def test_triangles_explicit():
    v = [[0, 0, 0], [2, 0, 0], [0, 2, 0]]
    m = meshes.triangles(v, material="m", texcoords=[[0, 0], [1, 0], [0, 1]],
                         colors=[[1, 0, 0], [0, 1, 0], [0, 0, 1]], bumpcoord_scale=2)
    assert np.allclose(m.normals, [0, 0, 1])
    assert np.allclose(m.bumpcoords[0], [[0, 0], [2, 0], [0, 2]])
    assert np.allclose(m.colors[0], np.eye(3))
    n = meshes.triangles(v, material="m", normals=[[0, 0, 2], [0, 1, 1], [0, 0, 1]])
    assert np.allclose(n.normals[0, 1], [0, math.sqrt(0.5), math.sqrt(0.5)])


@pytest.mark.parametrize("call, match", [
    (lambda: meshes.triangles([[0, 0, 0], [1, 0, 0]], material="m"), "at least 3 points"),
    (lambda: meshes.triangles([[0, 0, 0]] * 4, material="m"), "multiple of 3"),
    (lambda: meshes.triangles([[0, 0, 0], [1, 1, 1], [2, 2, 2]], material="m"), "degenerate"),
    (lambda: meshes.triangles([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 5]], material="m"),
     "indices must be in"),
    (lambda: meshes.uv_sphere(1, 1, 8, material="m"), "rings >= 2"),
    (lambda: meshes.hemisphere(1, 2, 8, normal_tilt_deg=100, material="m"), r"\[0, 90\]"),
    (lambda: meshes.plane(0, 1, material="m"), "size must be positive"),
    (lambda: meshes.transform(meshes.plane(1, material="m"), scale=-1), "scale must be"),
])
def test_wrong_arguments(call, match):
    with pytest.raises(ValueError, match=match):
        call()
