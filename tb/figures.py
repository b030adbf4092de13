"""The paper's figures and tables, rendered through the hardware and measured.

    python -m tb.figures [--backend verilator|model] [--size full|small|SCALE]
                         [--only NAME ...] [--out-dir build/figures]
                         [--report build/reports/figures.json]

The paper's images and two tables were lost in the scan (``VISA-PLUS.md``, "Results
the paper reports"). This module re-creates each one from scenes in ``scenes/`` and
``scenes/figures/`` and puts numbers on what the paper only shows:

    fig3-2   a large mirror reflecting the sky face of a grid cube: eye vectors
             interpolated linearly against homogeneously (angular error of R)
    fig3-3   the same mirror with a shallow bump structure (environment bump mapping)
    fig3-5   simulated curvature: coarse hemispheres with tilted vertex normals, and
             Table 1: one patch of more than 800x800 pixels per tilt 0..45 degrees
    fig4-1   how much more the eye vector varies over a surface than the normal
    table2   per attribute, the error linear interpolation causes, and the verdict
    arctan   the cube map with and without the arctan address correction
    phong    DirectPhong against the closest single-exponent reflectance-cube render

Images come from the back end (``--backend verilator``: the exported Verilog of the
whole pipeline, ``hdl/visaplus.py``, in Verilator: the C++ harness of
``tb/fast_frame.py`` when it is there, else cocotb; ``model``: the bit-exact golden
model alone). Every hardware frame is compared with the golden model's, pixel for
pixel. Per-fragment quantities (the reflected ray R, N', E, P, u, v ...) are taken
from the golden model's intermediates of the very same frame (``model/render.py``
``shade_fragments``: the model is bit-exact with the hardware, which only delivers
colours), and compared with the float64 reference (``model/reference.py``) with every
attribute interpolated homogeneously, at the same snapped screen vertices: the exact
per-pixel value. Each image is also compared with the float64 reference render of the
same scene and modes.

Writes PNGs under ``--out-dir`` (per comparison: the images side by side, a
difference image, heat maps of the measured errors), the report as JSON
(``--report``) and as Markdown next to it (same name, ``.md``) with the images and
tables. ``--size small`` (scale 1/8) is what the default test suite runs.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from model import maps
from model import reference as ref
from model.arctan import texel_solid_angle_spread
from model.cube_face import FACE_TABLE, cube_face_model
from model.cube_sampler import check_faces, cube_axis
from model.depth_framebuffer import depth_framebuffer_model
from model.formats import BUMP, COLOR, DEPTH, POSITION, SUBPIXEL, TEXCOORD, round_shift
from model.rasterizer import rasterizer_model
from model.render import FrameInputs, PipelineParams, color_image, frame_inputs, shade_fragments
from model.scene import ATTRIBUTES, CubeMap, Scene
from model.scene_file import load_scene
from model.texture_sampler import bilinear_sum, check_material, check_state

__all__ = ["FIGURES", "SIZES", "Session", "main", "run"]

ROOT = Path(__file__).resolve().parent.parent
SCENES = ROOT / "scenes"
FIGURES = ("fig3-2", "fig3-3", "fig3-5", "fig4-1", "table2", "arctan", "phong")
SIZES = {"full": 1.0, "small": 0.125}
#: Largest frame of any figure at scale 1 (the frame buffer of every frame: one build).
MAX_FRAME = 1024
#: Normal tilts of Figure 3-5 and Table 1, degrees.
TILTS = tuple(range(0, 50, 5))
#: Table 1 classes by the largest displacement of the mirror image against the exact
#: reflection, in texels of the environment cube (thresholds inclusive).
TABLE1_CLASSES = ((1.0, "nearly invisible"), (4.0, "acceptable"), (math.inf, "severe"))
#: Table 2 verdicts by the image change linear interpolation causes (share of the drawn
#: pixels whose colour moves by more than 16 or 4 of 255 steps in some channel).
TABLE2_STRICT = 0.01      # > 16 steps on at least 1% of the pixels
TABLE2_RECOMMENDED = 0.01  # > 4 steps on at least 1% of the pixels (or > 16 on 0.1%)
TABLE2_RECOMMENDED_16 = 0.001
#: Exponents the reflectance-cube mode is tried with (VISA: one per scene).
PHONG_EXPONENTS = (1, 2, 3, 4, 6, 8, 11, 16, 23, 32, 45, 64, 90, 128)
R_FIELDS = ("rx", "ry", "rz")
VEC_FIELDS = (*R_FIELDS, "nx", "ny", "nz", "ex", "ey", "ez")
ALL_FIELDS = (*VEC_FIELDS, "px", "py", "pz", "u", "v", "s", "t", "cr", "cg", "cb",
              "depth", "material")


# ---------------------------------------------------------------------------------------
# Scenes


def with_modes(scene: Scene, **modes) -> Scene:
    """A copy of ``scene`` with the given attributes interpolated as given (the rest
    homogeneous)."""
    interp = dict.fromkeys(ATTRIBUTES, "homogeneous")
    for k, v in modes.items():
        if k not in interp:
            raise ValueError(f"unknown attribute {k!r}")
        interp[k] = v
    return dataclasses.replace(scene, interpolation=interp)


def mode_name(scene: Scene) -> str:
    lin = [a for a in ATTRIBUTES if scene.interpolation[a] == "linear"]
    return "homogeneous" if not lin else "linear " + "+".join(lin)


def tilted_patch_normals(positions: np.ndarray, tilt_deg: float) -> np.ndarray:
    """Vertex normals of the Table 1 patch (scenes/figures/patch.toml): the face normal
    +y tilted by ``tilt_deg`` toward each corner, (sin a x/sqrt 2, cos a, sin a z/sqrt 2)
    at (x, 0, z): affine in the position, unit length at the corners (|(x, z)| = sqrt 2)."""
    a = math.radians(tilt_deg)
    p = np.asarray(positions, dtype=np.float64)
    n = np.empty_like(p)
    n[..., 0] = math.sin(a) * p[..., 0] / math.sqrt(2)
    n[..., 1] = math.cos(a)
    n[..., 2] = math.sin(a) * p[..., 2] / math.sqrt(2)
    return n


def patches_per_hemisphere(tilt_deg: float) -> float | None:
    """The paper's patch count for a tilt a: N = 180/a facets around (the facets of a
    hemisphere cut into N segments around its 360 degrees span 360/N each, so their
    vertex normals deviate by a = 180/N from the facet normal: 18 at 10, 6 at 30)."""
    return None if tilt_deg == 0 else 180.0 / tilt_deg


# ---------------------------------------------------------------------------------------
# Geometry helpers


def unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64)
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.where(n > 0, n, 1.0)


def angle_deg(a, b) -> np.ndarray:
    """Angle between the vectors a and b (..., 3), degrees (atan2 form: accurate for
    small angles)."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    cross = np.linalg.norm(np.cross(a, b), axis=-1)
    return np.degrees(np.arctan2(cross, np.sum(a * b, axis=-1)))


def summary(values, unit_name: str = "", scale: float = 1.0) -> dict:
    """max, mean, 99th percentile and count of a 1-D sample (times ``scale``)."""
    v = np.asarray(values, dtype=np.float64).ravel() * scale
    v = v[np.isfinite(v)]
    if v.size == 0:
        return {"count": 0, "max": 0.0, "mean": 0.0, "p99": 0.0, "unit": unit_name}
    return {"count": int(v.size), "max": float(v.max()), "mean": float(v.mean()),
            "p99": float(np.percentile(v, 99)), "unit": unit_name}


def max_spread_deg(vectors: np.ndarray, samples: int = 1500, seed: int = 1) -> float:
    """Largest angle between two of the (n, 3) vectors (on a random subset of
    ``samples`` plus the extreme components, for speed)."""
    v = unit(np.asarray(vectors, dtype=np.float64).reshape(-1, 3))
    if v.shape[0] < 2:
        return 0.0
    rng = np.random.default_rng(seed)
    pick = rng.choice(v.shape[0], size=min(samples, v.shape[0]), replace=False)
    ext = np.concatenate([np.argmin(v, axis=0), np.argmax(v, axis=0)])
    s = v[np.unique(np.concatenate([pick, ext]))]
    cos = np.clip(s @ s.T, -1.0, 1.0)
    return float(np.degrees(np.arccos(cos.min())))


# ---------------------------------------------------------------------------------------
# Frames: the golden model's, the hardware's, the float64 reference's


@dataclass
class Frame:
    """One rendered frame: the back end's image, the model's image and the visible
    fragment's model fields per pixel (``buf``: (H, W) arrays, ``covered`` mask)."""

    name: str
    scene: Scene
    fi: FrameInputs
    image: np.ndarray
    model_image: np.ndarray
    buf: dict
    record: dict
    reference: np.ndarray | None = None


@dataclass
class Exact:
    """Float64 per-pixel values with every attribute homogeneous (the exact surface
    values): (H, W, k) arrays, NaN where the reference draws nothing."""

    mask: np.ndarray
    tri: np.ndarray
    mesh: np.ndarray
    material: np.ndarray
    values: dict = field(default_factory=dict)


def model_frame(fi: FrameInputs, fields, *, chunk: int = 1 << 17, shade=shade_fragments):
    """(image, per-pixel buffers, fragment count, passed count) of the golden model:
    the rasterizer, ``shade`` (``model.render.shade_fragments``) in chunks of fragments,
    and the depth and frame buffer, exactly as ``model.render.render_model``; ``fields``
    of the visible fragment (the last one to pass the depth test) kept per pixel."""
    sp = fi.params.stage_params()
    frags = rasterizer_model(sp["rasterizer"], fi.setup.records, fi.states["rasterizer"])
    n = int(frags["x"].size)
    keep = tuple(dict.fromkeys(("x", "y", "depth", "red", "green", "blue", *fields)))
    kept = {k: np.zeros(n, np.int64) for k in keep}
    for lo in range(0, n, chunk):
        part = {k: v[lo:lo + chunk] for k, v in frags.items()}
        shaded = shade(fi, part)
        for k in keep:
            kept[k][lo:lo + chunk] = shaded[k]
    fbp = sp["framebuffer"]
    depth0 = np.full(fbp.pixels, DEPTH.max_code, np.int64)
    color0 = np.full(fbp.pixels, fi.background, np.int64)
    passed = 0
    buf = {"covered": np.zeros((fi.height, fi.width), bool)}
    for k in fields:
        buf[k] = np.zeros((fi.height, fi.width), np.int64)
    color = color0
    if n:
        out = depth_framebuffer_model(fbp, {k: kept[k] for k in ("x", "y", "depth", "red",
                                                                   "green", "blue")},
                                      depth0, color0)
        color = out["color_buffer"]
        ok = out["passed"] == 1
        passed = int(ok.sum())
        idx = np.flatnonzero(ok)
        addr = (kept["y"][idx] << fbp.x_bits) | kept["x"][idx]
        # the visible fragment of a pixel is the last one to pass there
        order = np.lexsort((idx, addr))
        last = np.r_[addr[order][1:] != addr[order][:-1], True]
        win = idx[order][last]
        xs, ys = kept["x"][win], kept["y"][win]
        inside = (xs < fi.width) & (ys < fi.height)
        win, xs, ys = win[inside], xs[inside], ys[inside]
        buf["covered"][ys, xs] = True
        for k in fields:
            buf[k][ys, xs] = kept[k][win]
        word = kept["red"][win] | (kept["green"][win] << 8) | (kept["blue"][win] << 16)
        assert np.array_equal(word, color[(ys << fbp.x_bits) | xs]), \
            "visible-fragment selection disagrees with the frame buffer"
    return color_image(fi, color), buf, n, passed


class _CppHarness:
    """tb/fast_frame.py's C++ harness, built (and the design elaborated) once per session
    and run once per frame: ``run_verilator_cpp`` elaborates the whole design on every
    call, about a minute at a 1024x1024 frame buffer. The maps are preloaded into their
    memories and the frame is read back from the buffers' memories (``run_program``
    ``preload``, ``readback``): the render phase is the hardware's as always, but the
    426k clocks of map loads and the million of scan-out a frame are skipped (the test
    suite checks that both give the frame the ports give)."""

    def __init__(self, ff, params, *, build_root: Path, log):
        from hdl.visaplus import VisaPlusSim
        self.ff = ff
        self.top = VisaPlusSim(params)
        self.binary, self.build_seconds = ff.build_harness(self.top, build_root=build_root,
                                                           log=log)

    def run(self, fi: FrameInputs, log) -> dict:
        import tempfile

        from tb.frame import frame_program
        prog = frame_program(fi, self.top)
        with tempfile.TemporaryDirectory(prefix="visaplus-figures-") as tmp:
            res = self.ff.run_program(self.binary, self.top, prog, Path(tmp),
                                      preload=True, readback=True, log=log)
        res["build_seconds"] = self.build_seconds
        return res


def _hardware_frame(fi: FrameInputs, backend: str, *, build_root: Path, runner: str,
                    log, cache: dict | None = None) -> dict | None:
    """The frame from the hardware: ``None`` for the model back end; for "verilator"
    the C++ harness of tb/fast_frame.py (``runner`` "auto" or "cpp") when it can be
    imported, else (or with ``runner`` "cocotb") cocotb on Verilator (tb/frame.py).
    With "auto", a failing C++ harness falls back to cocotb (logged). ``cache`` (a dict
    kept by the caller) holds the C++ harness between frames of the same parameters."""
    if backend == "model":
        return None
    if backend != "verilator":
        raise ValueError(f"backend must be 'verilator' or 'model', not {backend!r}")
    cache = {} if cache is None else cache
    if runner in ("auto", "cpp") and not cache.get("cpp_failed"):
        try:
            import tb.fast_frame as ff
        except ImportError as exc:
            if runner == "cpp":
                raise RuntimeError(f"tb/fast_frame.py cannot be used: {exc}") from exc
            ff = None
        if ff is not None:
            try:
                key = ("cpp", fi.params)
                if key not in cache:
                    cache[key] = _CppHarness(ff, fi.params, build_root=build_root, log=log)
                res = cache[key].run(fi, log)
                res["runner"] = "verilator-cpp"
                return res
            except Exception as exc:
                if runner == "cpp":
                    raise
                cache["cpp_failed"] = True
                log(f"  the C++ harness failed ({type(exc).__name__}: {exc}); falling back "
                    "to cocotb")
    from tb.frame import run_cocotb
    res = dict(run_cocotb(fi, "verilator", build_root=build_root, log=log))
    res["runner"] = "verilator-cocotb"
    return res


def exact_pixels(scene: Scene, *, chunk: int = 1 << 17) -> Exact:
    """Float64 values per pixel with every attribute homogeneous (``model/reference.py``
    at SUBPIXEL's 8 fraction bits, E = eye - P scaled per triangle, as the host's
    setup): ``r`` (R), ``n`` (N', the bump applied), ``n0`` (N), ``e``, ``p`` (world
    position), ``tex``, ``bump``, ``c``; ``tri``/``mesh``/``material`` index per pixel
    (-1 where nothing is drawn)."""
    s = with_modes(scene)
    rows, cols, tri, lam, q, attrs, mats, amats = ref._rasterise(s, SUBPIXEL.frac, "triangle")
    h, w = scene.height, scene.width
    mask = np.zeros((h, w), bool)
    mask[rows, cols] = True
    counts = np.cumsum([m.positions.shape[0] for m in scene.meshes])
    tri_buf = np.full((h, w), -1, np.int64)
    tri_buf[rows, cols] = tri
    mesh_buf = np.full((h, w), -1, np.int64)
    # triangles of the clipped polygons are appended after all the meshes' own
    mesh_buf[rows, cols] = np.minimum(np.searchsorted(counts, tri, side="right"),
                                      len(counts) - 1)
    mat_buf = np.full((h, w), -1, np.int64)
    mat_buf[rows, cols] = mats[tri]
    dims = {"r": 3, "n": 3, "n0": 3, "e": 3, "p": 3, "tex": 2, "bump": 2, "c": 3}
    vals = {k: np.full((h, w, d), np.nan, np.float32) for k, d in dims.items()}
    materials = list(scene.materials.values())
    for lo in range(0, rows.size, chunk):
        sl = slice(lo, lo + chunk)
        t = tri[sl]
        f = ref._interpolate(s, lam[sl], q[t], attrs[t])
        n0 = f["n"]
        n = n0.copy()
        fm = mats[t]
        for k, m in enumerate(materials):
            sel = np.flatnonzero(fm == k)
            if m.bump is None or sel.size == 0:
                continue
            pert = ref.sample_map(scene.bump_maps[m.bump].astype(np.float64) * BUMP.ulp,
                                  f["bump"][sel, 0], f["bump"][sel, 1], m.filter)
            n[sel] = n[sel] + np.einsum("nij,nj->ni", amats[t[sel]], pert)
        e = f["e"]
        r = 2 * n * np.sum(n * e, -1, keepdims=True) - np.sum(n * n, -1, keepdims=True) * e
        rr, cc = rows[sl], cols[sl]
        for k, v in (("r", r), ("n", n), ("n0", n0), ("e", e), ("p", f["p"]),
                     ("tex", f["tex"]), ("bump", f["bump"]), ("c", f["c"])):
            vals[k][rr, cc] = v
    return Exact(mask=mask, tri=tri_buf, mesh=mesh_buf, material=mat_buf, values=vals)


def model_vectors(buf: dict, prefix: str) -> np.ndarray:
    """(H, W, 3) float vectors of the model's codes ``<prefix>x, y, z`` (R mantissas,
    or VECTOR codes: only directions are compared)."""
    return np.stack([buf[f"{prefix}{a}"] for a in "xyz"], axis=-1).astype(np.float64)


def model_positions(buf: dict, fi: FrameInputs, scene: Scene) -> np.ndarray:
    """(H, W, 3) world positions of the model's P codes (P_world - eye, scaled by
    2**position_shift)."""
    p = model_vectors(buf, "p") * POSITION.ulp * 2.0 ** -fi.setup.position_shift
    return p + np.asarray(scene.camera.eye, dtype=np.float64)


class Session:
    """Renders frames on one back end at one scale, with one pipeline build (the frame
    buffer fits the largest figure), and collects the per-frame records."""

    def __init__(self, backend: str = "model", scale: float = 1.0, *,
                 out_dir: Path = Path("build/figures"), build_root: Path = Path("build/sim"),
                 runner: str = "auto", log=print):
        if backend not in ("verilator", "model"):
            raise ValueError(f"backend must be 'verilator' or 'model', not {backend!r}")
        if not 0 < scale <= 1:
            raise ValueError(f"scale must be in (0, 1], not {scale!r}")
        self.backend, self.scale, self.runner, self.log = backend, scale, runner, log
        self.out_dir = Path(out_dir)
        self.build_root = Path(build_root)
        side = self.size(MAX_FRAME)
        bits = max(1, (side - 1).bit_length())
        self.params = PipelineParams(x_bits=bits, y_bits=bits, texture_size=256,
                                     bump_size=256, cube_size=128, light_channels=2)
        self.cube_size = self.params.cube_size
        self.texel_deg = 90.0 / self.cube_size
        self.records: list[dict] = []
        self.cache: dict = {}
        self.harness: dict = {}
        self._executor = None

    def _pool(self):
        """One worker thread for the hardware runs (made on first use)."""
        if self._executor is None:
            from concurrent.futures import ThreadPoolExecutor
            self._executor = ThreadPoolExecutor(1, thread_name_prefix="visaplus-hardware")
        return self._executor

    def close(self) -> None:
        if self._executor is not None:
            self._executor.shutdown()
            self._executor = None

    def size(self, pixels: int) -> int:
        return max(16, round(pixels * self.scale))

    def scene(self, path, **modes) -> Scene:
        s = load_scene(SCENES / path if not Path(path).is_absolute() else path)
        s.width, s.height = self.size(s.width), self.size(s.height)
        return with_modes(s, **modes) if modes else s

    def frame(self, name: str, scene: Scene, *, fields=R_FIELDS, reference: bool = True,
              shade=None, hardware: bool = True) -> Frame:
        """Render ``scene`` on the back end and in the model (``shade`` replaces the
        model's shading chain: a model-only ablation, no hardware run; ``hardware=False``:
        a frame measured in the model only, whose image is not shown)."""
        t0 = time.perf_counter()
        fi = frame_inputs(scene, self.params)
        run_hw = shade is None and hardware and self.backend != "model"
        if run_hw:
            # The simulator runs in its own process (the C++ harness) or thread while the
            # model and the float64 reference work here: on 2 cores a frame costs the
            # longer of the two instead of their sum. Its result is awaited below.
            def hardware_frame():
                t1 = time.perf_counter()
                res = _hardware_frame(fi, self.backend, build_root=self.build_root,
                                      runner=self.runner, log=self.log, cache=self.harness)
                return res, time.perf_counter() - t1
            hw = self._pool().submit(hardware_frame)
        model_img, buf, frags, passed = model_frame(fi, fields, shade=shade or
                                                    shade_fragments)
        t_model = time.perf_counter() - t0
        rec = {"frame": name, "modes": mode_name(scene), "width": scene.width,
               "height": scene.height, "records": int(fi.stats.get("records", 0)),
               "fragments": frags, "passed": passed, "model_seconds": round(t_model, 2),
               "image_from": "model"}
        image = model_img
        msg = f"  {name}: {frags} fragments, model {t_model:.1f} s"
        ref8 = None
        if reference:
            t2 = time.perf_counter()
            ref8 = ref.to_uint8(ref.render_reference(scene, subpixel_bits=SUBPIXEL.frac)[0])
            t_ref = time.perf_counter() - t2
        if run_hw:
            res, t_hw = hw.result()
            image = color_image(fi, res["words"])
            differ = int((image != model_img).any(axis=2).sum())
            equal = differ == 0 and int(res["fragments"]) == frags
            rec.update({"image_from": res["runner"], "clocks": int(res["render_clocks"]),
                        "clocks_per_fragment": round(res["render_clocks"] / max(frags, 1),
                                                     3),
                        "hardware_fragments": int(res["fragments"]),
                        "hardware_seconds": round(t_hw, 2),
                        "equals_model": bool(equal), "pixels_differing_from_model": differ})
            msg += (f", {res['runner']} {rec['hardware_seconds']:.1f} s, "
                    f"{res['render_clocks']} clocks, "
                    + ("equals the model" if equal else f"DIFFERS from the model in {differ} "
                       "pixels"))
        elif shade is not None:
            rec["image_from"] = "model (ablation: no hardware)"
        elif not hardware:
            rec["image_from"] = "model (measurement only)"
        if reference:
            err = ref.image_error(image, ref8)
            rec["against_float64"] = err
            msg += (f"; float64 {t_ref:.1f} s: max {err['max_abs']}, "
                    f"{err['pixels_over_4']} pixels over 4")
        self.log(msg)
        self.records.append(rec)
        return Frame(name=name, scene=scene, fi=fi, image=image, model_image=model_img,
                     buf=buf, record=rec, reference=ref8)

    def exact(self, scene: Scene) -> Exact:
        t0 = time.perf_counter()
        e = exact_pixels(scene)
        self.log(f"  exact float64 per pixel: {int(e.mask.sum())} pixels "
                 f"({time.perf_counter() - t0:.1f} s)")
        return e

    def save(self, name: str, img) -> str:
        path = self.out_dir / name
        path.parent.mkdir(parents=True, exist_ok=True)
        Image.fromarray(np.asarray(img, dtype=np.uint8)).save(path, optimize=False)
        return name


# ---------------------------------------------------------------------------------------
# Pictures (PIL only)


def _font(size: int):
    try:
        return ImageFont.load_default(size=size)
    except (TypeError, OSError):  # no FreeType: the fixed bitmap font
        return ImageFont.load_default()


def labelled(img: np.ndarray, text: str) -> np.ndarray:
    """``img`` with a caption strip above it."""
    w = img.shape[1]
    size = max(10, min(22, w // 28))
    strip = Image.new("RGB", (w, size + 8), (255, 255, 255))
    ImageDraw.Draw(strip).text((4, 3), text, fill=(0, 0, 0), font=_font(size))
    return np.concatenate([np.asarray(strip), img[..., :3]], axis=0)


def side_by_side(panels, gap: int = 6) -> np.ndarray:
    """Images (H_i, W_i, 3) left to right on white, tops aligned."""
    h = max(p.shape[0] for p in panels)
    w = sum(p.shape[1] for p in panels) + gap * (len(panels) - 1)
    out = np.full((h, w, 3), 255, np.uint8)
    x = 0
    for p in panels:
        out[:p.shape[0], x:x + p.shape[1]] = p[..., :3]
        x += p.shape[1] + gap
    return out


def stacked(rows, gap: int = 6) -> np.ndarray:
    w = max(r.shape[1] for r in rows)
    h = sum(r.shape[0] for r in rows) + gap * (len(rows) - 1)
    out = np.full((h, w, 3), 255, np.uint8)
    y = 0
    for r in rows:
        out[y:y + r.shape[0], :r.shape[1]] = r[..., :3]
        y += r.shape[0] + gap
    return out


_CMAP = np.array([(0, 0, 4), (40, 11, 84), (101, 21, 110), (159, 42, 99), (212, 72, 66),
                  (245, 125, 21), (250, 193, 39), (252, 255, 164)], dtype=np.float64)


def heatmap(values: np.ndarray, mask: np.ndarray, vmax: float, caption: str) -> np.ndarray:
    """A heat map of ``values`` on [0, vmax] (saturating; dark grey outside ``mask``)
    with a colour bar and ``caption``."""
    v = np.clip(np.nan_to_num(np.asarray(values, np.float64)) / max(vmax, 1e-300), 0, 1)
    pos = v * (len(_CMAP) - 1)
    k = np.minimum(pos.astype(np.int64), len(_CMAP) - 2)
    t = (pos - k)[..., None]
    rgb = _CMAP[k] * (1 - t) + _CMAP[k + 1] * t
    rgb = np.where(mask[..., None], rgb, 40.0).astype(np.uint8)
    h, w = mask.shape
    bar_h = max(8, h // 40)
    ramp = np.linspace(0, 1, w) * (len(_CMAP) - 1)
    kk = np.minimum(ramp.astype(np.int64), len(_CMAP) - 2)
    tt = (ramp - kk)[:, None]
    bar = (_CMAP[kk] * (1 - tt) + _CMAP[kk + 1] * tt).astype(np.uint8)
    bar = np.broadcast_to(bar[None], (bar_h, w, 3))
    size = max(10, min(20, w // 30))
    strip = Image.new("RGB", (w, size + 6), (255, 255, 255))
    d = ImageDraw.Draw(strip)
    d.text((2, 2), "0", fill=(0, 0, 0), font=_font(size))
    top = f"{vmax:.3g}"
    d.text((w - 8 - len(top) * size // 2, 2), top, fill=(0, 0, 0), font=_font(size))
    return labelled(np.concatenate([rgb, bar, np.asarray(strip)], axis=0), caption)


def diff_image(a: np.ndarray, b: np.ndarray, caption: str, vmax: float = 32.0) -> np.ndarray:
    """Heat map of the largest channel difference |a - b| in 8-bit steps."""
    d = np.abs(a.astype(np.int64) - b.astype(np.int64)).max(axis=2)
    return heatmap(d, np.ones(d.shape, bool), vmax, caption)


def _log_ticks(lo: float, hi: float) -> list[float]:
    """Tick values of a log axis over [10**lo, 10**hi] (exponents): the decades, with 2
    and 5 between them when the axis spans fewer than four."""
    ticks = []
    for k in range(math.floor(lo), math.ceil(hi) + 1):
        for m in (1, 2, 5) if hi - lo < 4 else (1,):
            t = math.log10(m) + k
            if lo - 1e-9 <= t <= hi + 1e-9:
                ticks.append(t)
    return ticks


def _log_bounds(lo: float, hi: float) -> tuple[float, float]:
    """The exponents of the 1-2-5 values just outside [10**lo, 10**hi]."""
    steps = [math.log10(m) + k for k in range(math.floor(lo) - 1, math.ceil(hi) + 2)
             for m in (1, 2, 5)]
    low = max(t for t in steps if t <= lo + 1e-9)
    high = min(t for t in steps if t >= hi - 1e-9)
    return low, high if high > low else low + 1


def line_plot(series, *, width: int = 760, height: int = 360, xlabel: str = "",
              ylabel: str = "", title: str = "", log_x: bool = False, log_y: bool = False,
              markers: bool = False) -> np.ndarray:
    """A line plot of ``series`` = [(label, x, y, rgb), ...] (NaN gaps).

    A series may carry a fifth element, one text per point, written beside the point
    (None: no text). ``log_x``/``log_y``: logarithmic axes over whole decades (values
    that are not positive are left out); a linear y axis starts at 0. ``markers``: a dot
    at every point (always drawn for a series with point texts)."""
    img = Image.new("RGB", (width, height), (255, 255, 255))
    d = ImageDraw.Draw(img)
    fs = 14
    font = _font(fs)
    left, right, top, bottom = 62, 16, 30, 44

    def scaled(values, log):
        v = np.asarray(values, float)
        if not log:
            return v
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(v > 0, np.log10(np.where(v > 0, v, 1.0)), np.nan)

    xs = np.concatenate([scaled(s[1], log_x) for s in series])
    ys = np.concatenate([scaled(s[2], log_y) for s in series])
    ok = np.isfinite(xs) & np.isfinite(ys)
    if not ok.any():
        raise ValueError("line_plot: no point has finite coordinates"
                         + (" (a log axis needs positive values)" if log_x or log_y else ""))
    x0, x1 = float(xs[ok].min()), float(xs[ok].max())
    if log_x:
        x0, x1 = _log_bounds(x0, x1)
    if log_y:
        y0, y1 = _log_bounds(float(ys[ok].min()), float(ys[ok].max()))
    else:
        y0, y1 = 0.0, float(ys[ok].max()) * 1.08 or 1.0
    x1 = x1 if x1 > x0 else x0 + 1

    def px(x, y):
        return (left + (x - x0) / (x1 - x0) * (width - left - right),
                height - bottom - (y - y0) / (y1 - y0) * (height - top - bottom))

    d.rectangle([left, top, width - right, height - bottom], outline=(0, 0, 0))
    y_ticks = _log_ticks(y0, y1) if log_y else [y0 + (y1 - y0) * k / 5 for k in range(6)]
    x_ticks = _log_ticks(x0, x1) if log_x else [x0 + (x1 - x0) * k / 5 for k in range(6)]
    for yv in y_ticks:
        _, yy = px(x0, yv)
        d.line([left - 4, yy, left, yy], fill=(0, 0, 0))
        d.text((4, yy - fs // 2), f"{10 ** yv if log_y else yv:.3g}", fill=(0, 0, 0),
               font=font)
    for xv in x_ticks:
        xx, _ = px(xv, y0)
        d.line([xx, height - bottom, xx, height - bottom + 4], fill=(0, 0, 0))
        text = f"{10 ** xv:g}" if log_x else f"{xv:.4g}"
        tx = min(xx - 10, width - 2 - d.textlength(text, font=font)) if log_x else xx - 10
        d.text((tx, height - bottom + 6), text, fill=(0, 0, 0), font=font)
    d.text((left, height - 18), xlabel, fill=(0, 0, 0), font=font)
    d.text((left, 6), f"{title}   ({ylabel})", fill=(0, 0, 0), font=font)
    ly = top + 6
    placed: list[tuple[float, float, float, float]] = []  # boxes of the point texts so far

    def free_spot(cx, cy, text):
        """Where ``text`` goes beside the point (cx, cy): above right, below right, above
        left or below left, the first that overlaps no earlier text (else above right)."""
        w, h = d.textlength(text, font=font), fs + 2
        spots = [(cx + 5, cy - h - 1), (cx + 5, cy + 2), (cx - 5 - w, cy - h - 1),
                 (cx - 5 - w, cy + 2)]
        for sx, sy in spots:
            box = (sx, sy, sx + w, sy + h)
            if box[2] <= width and box[0] >= 0 and not any(
                    box[0] < b[2] and b[0] < box[2] and box[1] < b[3] and b[1] < box[3]
                    for b in placed):
                placed.append(box)
                return sx, sy
        placed.append((*spots[0], spots[0][0] + w, spots[0][1] + h))
        return spots[0]

    for label, x, y, rgb, *texts in series:
        texts = texts[0] if texts else None
        x, y = scaled(x, log_x), scaled(y, log_y)
        pts = []
        for xi, yi in zip(x, y, strict=True):
            if np.isfinite(xi) and np.isfinite(yi):
                pts.append(px(xi, yi))
            elif len(pts) > 1:
                d.line(pts, fill=rgb, width=2)
                pts = []
            else:
                pts = []
        if len(pts) > 1:
            d.line(pts, fill=rgb, width=2)
        for k, (xi, yi) in enumerate(zip(x, y, strict=True)):
            if not (np.isfinite(xi) and np.isfinite(yi)):
                continue
            cx, cy = px(xi, yi)
            if markers or texts is not None:
                d.ellipse([cx - 3, cy - 3, cx + 3, cy + 3], fill=rgb)
            if texts is not None and texts[k]:
                d.text(free_spot(cx, cy, texts[k]), texts[k], fill=rgb, font=font)
        d.line([width - right - 150, ly + fs // 2, width - right - 126, ly + fs // 2],
               fill=rgb, width=3)
        d.text((width - right - 120, ly), label, fill=(0, 0, 0), font=font)
        ly += fs + 6
    return np.asarray(img)


def thumbnail(img: np.ndarray, width: int) -> np.ndarray:
    h, w = img.shape[:2]
    if w <= width:
        return img
    return np.asarray(Image.fromarray(img).resize((width, max(1, round(h * width / w))),
                                                  Image.LANCZOS))


# ---------------------------------------------------------------------------------------
# Measurements shared by the figures


def r_error_map(fr: Frame, ex: Exact) -> tuple[np.ndarray, np.ndarray]:
    """(angle in degrees between the model's R and the exact R per pixel, mask of the
    pixels both draw with a non-zero R)."""
    r = model_vectors(fr.buf, "r")
    live = fr.buf["covered"] & ex.mask & np.any(r != 0, axis=-1)
    err = np.full(live.shape, np.nan)
    err[live] = angle_deg(r[live], ex.values["r"][live])
    return err, live


def interior(tri: np.ndarray) -> np.ndarray:
    """Pixels whose four neighbours show the same triangle (off the triangle edges, where
    the hardware's fixed-point coverage may give a pixel to the neighbour)."""
    t = np.pad(tri, 1, constant_values=-2)
    c = t[1:-1, 1:-1]
    return (c >= 0) & (t[:-2, 1:-1] == c) & (t[2:, 1:-1] == c) & (t[1:-1, :-2] == c) \
        & (t[1:-1, 2:] == c)


def mode_difference(a: Frame, b: Frame) -> dict:
    """Pixels whose colour differs between two frames of the same scene (any channel;
    over 4 and 16 steps), as counts and shares of the pixels either draws."""
    drawn = int((a.buf["covered"] | b.buf["covered"]).sum())
    e = ref.image_error(a.image, b.image)
    return {"drawn_pixels": drawn, "differing_pixels": e["differing_pixels"],
            "pixels_over_4": e["pixels_over_4"], "pixels_over_16": e["pixels_over_16"],
            "share_differing": e["differing_pixels"] / max(drawn, 1),
            "share_over_4": e["pixels_over_4"] / max(drawn, 1),
            "share_over_16": e["pixels_over_16"] / max(drawn, 1),
            "max_abs": e["max_abs"], "mean_abs_over_drawn":
            float(np.abs(a.image.astype(np.int64) - b.image.astype(np.int64)).sum()
                  / max(3 * drawn, 1))}


def _fmt(x, digits: int = 3) -> str:
    if x is None:
        return "-"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, int):
        return f"{x:,}"
    if isinstance(x, float):
        if not math.isfinite(x):
            return "inf" if x > 0 else "-inf"
        if x == 0:
            return "0"
        if abs(x) >= 1000:
            return f"{x:,.0f}"
        return f"{x:.{digits}g}"
    return str(x)


def md_table(header, rows) -> str:
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(_fmt(c) for c in r) + " |" for r in rows]
    return "\n".join(out)


@dataclass
class Section:
    """One figure's share of the report."""

    key: str
    title: str
    data: dict = field(default_factory=dict)
    md: list = field(default_factory=list)
    images: list = field(default_factory=list)

    def text(self, s: str):
        self.md.append(s)

    def image(self, name: str, caption: str):
        self.images.append(name)
        self.md.append(("image", name, caption))

    def table(self, header, rows):
        self.md.append(md_table(header, rows))


# ---------------------------------------------------------------------------------------
# Figures 3-2 and 3-3: the mirror, eye vectors linear against homogeneous


def _mirror(S: Session, key: str, path: str, title: str, what: str) -> Section:
    sec = Section(key, title)
    base = S.scene(path)
    S.log(f"[{key}] {path}, {base.width}x{base.height}")
    ex = S.exact(base)
    frames, errs = {}, {}
    for mode, modes in (("homogeneous", {}), ("linear", {"eye": "linear"})):
        fr = S.frame(f"{key}-{mode}", with_modes(base, **modes))
        frames[mode] = fr
        errs[mode] = r_error_map(fr, ex)
    vmax = max(1e-3, float(np.nanpercentile(errs["linear"][0], 99.9)))
    rows, data = [], {}
    for mode in frames:
        err, live = errs[mode]
        st = summary(err[live], "degrees")
        fr = frames[mode]
        data[mode] = {"r_error_deg": st,
                      "r_error_texels": summary(err[live], "texels", 1 / S.texel_deg),
                      "against_float64": fr.record.get("against_float64"),
                      "pixels_measured": int(live.sum())}
        f64 = fr.record["against_float64"]
        rows.append([f"E {mode}", st["max"], st["mean"], st["p99"],
                     st["max"] / S.texel_deg, f64["max_abs"], f64["pixels_over_4"]])
    diff = mode_difference(frames["linear"], frames["homogeneous"])
    data["linear_vs_homogeneous"] = diff
    data["texel_deg"] = S.texel_deg
    sec.data = data
    h, lin = frames["homogeneous"], frames["linear"]
    sec.text(what)
    sec.image(S.save(f"{key}_pair.png", side_by_side([
        labelled(h.image, "E homogeneous"), labelled(lin.image, "E linear")])),
        "hardware frames: eye vectors interpolated homogeneously (left) and linearly (right)")
    sec.image(S.save(f"{key}_diff.png", diff_image(lin.image, h.image,
                                                    "|linear - homogeneous|, 8-bit steps")),
              "where the two frames differ (largest channel difference)")
    sec.image(S.save(f"{key}_r_error.png", side_by_side([
        heatmap(errs["homogeneous"][0], errs["homogeneous"][1], vmax,
                "angle R vs exact, E homogeneous (deg)"),
        heatmap(errs["linear"][0], errs["linear"][1], vmax,
                "angle R vs exact, E linear (deg)")])),
        f"angular error of the reflected direction against the exact per-pixel reflection "
        f"(same scale, 0 to {vmax:.3g} degrees)")
    sec.table(["frame", "R error max (deg)", "mean (deg)", "99% (deg)", "max (env texels)",
               "image vs float64: max steps", "pixels > 4 steps"], rows)
    sec.text(f"Linear against homogeneous: {diff['differing_pixels']:,} of "
             f"{diff['drawn_pixels']:,} drawn pixels differ "
             f"({100 * diff['share_differing']:.1f}%), {diff['pixels_over_16']:,} by more "
             f"than 16 steps ({100 * diff['share_over_16']:.1f}%); largest difference "
             f"{diff['max_abs']} steps. One environment texel is {S.texel_deg:.3f} degrees "
             f"(90 degrees over {S.cube_size} texels, equi-angular).")
    return sec


def fig_3_2(S: Session) -> Section:
    return _mirror(S, "fig3-2", "mirror.toml", "Figure 3-2: mirror, linear against "
                   "homogeneous eye vectors",
                   "A 14x14 mirror in 18 triangles (scenes/mirror.toml) reflecting the sky "
                   "face (+Y) of a grid cube (lines every 10 degrees). R from the golden "
                   "model's ReflectedRay output of the same frame; the exact R is the "
                   "float64 reflection of E = eye - P about the plane normal at the pixel "
                   "centre's surface point.")


def fig_3_3(S: Session) -> Section:
    return _mirror(S, "fig3-3", "figures/mirror_bump.toml", "Figure 3-3: bumped mirror, "
                   "linear against homogeneous eye vectors",
                   "The same mirror with a shallow ripple bump map (amplitude 0.12, "
                   "scenes/figures/mirror_bump.toml): environment bump mapping, N' = N + A "
                   "(du, dv). The exact R uses the float64 N' (bilinear bump sample at the "
                   "exact bump coordinates). The few pixels more than 4 steps off the "
                   "float64 image sit on grid-line edges (a 0.02 degree difference of R "
                   "across a line's one-texel edge) and on cube-face seams (a direction on "
                   "the boundary of two faces, whose tints differ, takes the other face).")


# ---------------------------------------------------------------------------------------
# Figure 3-5 and Table 1: simulated curvature


def patch_scene(S: Session, tilt: float, shrink: float = 1.0, **modes) -> Scene:
    """The Table 1 patch with its corner normals tilted by ``tilt``, scaled by ``shrink``
    about its centre (the camera stays: a smaller patch on the screen)."""
    s = S.scene("figures/patch.toml", **modes)
    mesh = s.meshes[0]
    pos = mesh.positions * shrink
    s.meshes = [dataclasses.replace(
        mesh, positions=pos, normals=tilted_patch_normals(pos / shrink, tilt))]
    return s


def edge_kink(rdir: np.ndarray, live: np.ndarray, tri: np.ndarray, k: int) -> dict:
    """How sharply the reflected direction turns where a scanline crosses from one
    triangle into the other. Per row crossing (k pixels of one triangle, then k of the
    other, all drawn) a quadratic is fitted to the unit R on each side (least squares,
    so that a smooth curvature is no kink) and its slope taken at the boundary: S1, S2
    (per pixel). ``jump_deg_per_px`` = |S2 - S1| in degrees per pixel, ``relative`` =
    |S2 - S1| / |(S1 + S2)/2| (0 where R is smooth across the edge; 0.1: the mirror
    image's local scale and orientation change by 10% at the edge), ``step_deg`` the
    angle between the two fits' values at the boundary (a jump of R itself)."""
    h, w = tri.shape
    ta = -(np.arange(k)[::-1] + 0.5)          # pixel centres left of the boundary
    tb = np.arange(k) + 0.5
    pa = np.linalg.pinv(np.stack([np.ones(k), ta, ta * ta], axis=1))   # (3, k)
    pb = np.linalg.pinv(np.stack([np.ones(k), tb, tb * tb], axis=1))
    jumps, rel, steps = [], [], []
    for y in range(h):
        row_t = tri[y]
        row_ok = live[y] & (row_t >= 0)
        cross = np.flatnonzero(row_ok[:-1] & row_ok[1:] & (row_t[:-1] != row_t[1:]))
        for c in cross:
            lo, hi = c - k + 1, c + k + 1
            if lo < 0 or hi > w:
                continue
            a, b = slice(lo, c + 1), slice(c + 1, hi)
            if not (row_ok[a].all() and row_ok[b].all()
                    and (row_t[a] == row_t[c]).all() and (row_t[b] == row_t[c + 1]).all()):
                continue
            ca, cb = pa @ rdir[y, a], pb @ rdir[y, b]       # (3 coefficients, 3 axes)
            jump = float(np.linalg.norm(cb[1] - ca[1]))
            mean = float(np.linalg.norm((ca[1] + cb[1]) / 2))
            jumps.append(math.degrees(jump))
            rel.append(jump / mean if mean > 0 else 0.0)
            steps.append(float(angle_deg(ca[0], cb[0])))
    if not jumps:
        return {"rows": 0, "relative_median": 0.0, "relative_max": 0.0,
                "jump_deg_per_px_median": 0.0, "jump_deg_per_px_max": 0.0,
                "step_deg_max": 0.0}
    return {"rows": len(jumps), "relative_median": float(np.median(rel)),
            "relative_max": float(np.max(rel)),
            "jump_deg_per_px_median": float(np.median(jumps)),
            "jump_deg_per_px_max": float(np.max(jumps)), "step_deg_max": float(np.max(steps))}


def classify(texels: float) -> str:
    for limit, name in TABLE1_CLASSES:
        if texels <= limit:
            return name
    return TABLE1_CLASSES[-1][1]


def paper_class(tilt: float) -> str:
    """The paper's finding: 0-10 degrees nearly invisible, 10-30 acceptable for medium
    polygons, over 30 only for very small objects."""
    if tilt <= 10:
        return "nearly invisible"
    if tilt <= 30:
        return "acceptable"
    return "severe"


TABLE1_MODES = (("homogeneous", {}), ("linear N", {"normal": "linear"}),
                ("linear N+E", {"normal": "linear", "eye": "linear"}))
#: Smaller copies of the Table 1 patch (same camera), measured in the model only.
TABLE1_SHRINK = (1 / 3, 1 / 9)


def fig_3_5(S: Session) -> Section:
    sec = Section("fig3-5", "Figure 3-5 and Table 1: simulated curvature")
    # the overview: coarse hemispheres at every tilt
    base = S.scene("figures/hemispheres.toml")
    S.log(f"[fig3-5] hemispheres, {base.width}x{base.height}")
    ex = S.exact(base)
    over = {}
    for mode, modes in (("homogeneous", {}), ("linear N+E", {"normal": "linear",
                                                              "eye": "linear"})):
        fr = S.frame(f"fig3-5-{mode.replace(' ', '-')}", with_modes(base, **modes))
        over[mode] = (fr, *r_error_map(fr, ex))
    h, lin = over["homogeneous"][0], over["linear N+E"][0]
    sec.text("Overview (scenes/figures/hemispheres.toml): coarse hemispheres, 3 rings x 8 "
             "segments, each triangle's vertex normals its face normal tilted toward the "
             "sphere normal by 0, 5, ..., 45 degrees (front row 0-20, back row 25-45).")
    sec.image(S.save("fig3-5_pair.png", side_by_side([
        labelled(h.image, "N, E homogeneous"), labelled(lin.image, "N, E linear")])),
        "hardware frames: normal and eye vectors homogeneous (left) and linear (right)")
    sec.image(S.save("fig3-5_diff.png", diff_image(lin.image, h.image,
                                                    "|linear - homogeneous|, 8-bit steps")),
              "where they differ")
    per_obj = []
    inner = interior(ex.tri)
    for k, tilt in enumerate(TILTS):
        row = [tilt]
        for mode in over:
            _, err, live = over[mode]
            sel = live & (ex.mesh == k) & inner
            st = summary(err[sel], "degrees")
            row += [st["max"], st["mean"]]
        per_obj.append(row)
    sec.data["overview"] = {"rows": [dict(zip(["tilt_deg", "hom_max_deg", "hom_mean_deg",
                                               "lin_max_deg", "lin_mean_deg"], r,
                                              strict=True)) for r in per_obj],
                            "linear_vs_homogeneous": mode_difference(lin, h)}
    sec.text("Angular error of R against the exact (float64, homogeneous) R per "
             "hemisphere, over the pixels off the triangle edges (on an edge the "
             "hardware's fixed-point coverage may give the pixel to the neighbouring "
             "triangle, whose vertex normals differ: a coverage, not a shading, "
             "difference):")
    sec.table(["tilt (deg)", "R error max, homogeneous (deg)", "mean", "R error max, linear "
               "N+E (deg)", "mean"], per_obj)

    # Table 1: one large patch per tilt
    S.log("[table1] one patch per tilt")
    rows, table, thumbs = [], [], []
    k = max(4, round(16 * S.scale))
    for tilt in TILTS:
        base = patch_scene(S, tilt)
        ex = S.exact(base)
        entry = {"tilt_deg": tilt, "patches_per_hemisphere": patches_per_hemisphere(tilt),
                 "paper_class": paper_class(tilt)}
        frames = {}
        ys, xs = np.nonzero(ex.mask)
        entry["patch_pixels"] = {"width": int(xs.max() - xs.min() + 1),
                                 "height": int(ys.max() - ys.min() + 1),
                                 "drawn": int(ex.mask.sum())}
        rexact = unit(np.nan_to_num(ex.values["r"].astype(np.float64)))
        entry["exact_kink"] = edge_kink(rexact, ex.mask, ex.tri, k)
        for mode, modes in TABLE1_MODES:
            fields = VEC_FIELDS if tilt == 10 else R_FIELDS
            fr = S.frame(f"table1-{tilt}-{mode.replace(' ', '-')}",
                         with_modes(base, **modes), fields=fields)
            frames[mode] = fr
            err, live = r_error_map(fr, ex)
            rdir = unit(model_vectors(fr.buf, "r"))
            m = {"r_error_deg": summary(err[live], "degrees"),
                 "r_error_texels": summary(err[live], "texels", 1 / S.texel_deg),
                 "kink": edge_kink(rdir, live, ex.tri, k),
                 "against_float64": fr.record.get("against_float64")}
            m["class"] = classify(m["r_error_texels"]["max"])
            if mode != "homogeneous":
                m["vs_homogeneous"] = mode_difference(fr, frames["homogeneous"])
            entry[mode] = m
            if tilt == 10 and mode in ("homogeneous", "linear N+E"):
                S.cache[f"patch10-{mode}"] = (fr, ex)
        entry["smaller"] = []
        for shrink in TABLE1_SHRINK:
            small = patch_scene(S, tilt, shrink)
            sx = S.exact(small)
            ys, xs = np.nonzero(sx.mask)
            sm = {"shrink": shrink, "width": int(xs.max() - xs.min() + 1),
                  "height": int(ys.max() - ys.min() + 1)}
            for mode, modes in TABLE1_MODES[1:]:
                fr = S.frame(f"table1-{tilt}-{mode.replace(' ', '-')}-{shrink:.3f}",
                             with_modes(small, **modes), reference=False, hardware=False)
                err, live = r_error_map(fr, sx)
                sm[mode] = {"r_error_texels": summary(err[live], "texels", 1 / S.texel_deg),
                            "kink": edge_kink(unit(model_vectors(fr.buf, "r")), live, sx.tri,
                                              k)}
                sm[mode]["class"] = classify(sm[mode]["r_error_texels"]["max"])
            entry["smaller"].append(sm)
        table.append(entry)
        hom, ln, lne = (entry[m] for m, _ in TABLE1_MODES)
        pp = entry["patches_per_hemisphere"]
        rows.append([tilt, "-" if pp is None else f"{pp:.1f}",
                     hom["r_error_texels"]["max"], ln["r_error_texels"]["max"],
                     ln["r_error_texels"]["mean"], lne["r_error_texels"]["max"],
                     100 * hom["kink"]["relative_max"], 100 * ln["kink"]["relative_max"],
                     100 * lne["kink"]["relative_max"], ln["class"], lne["class"],
                     entry["paper_class"]])
        S.save(f"table1_tilt{tilt:02d}.png", side_by_side([
            labelled(frames[m].image, f"tilt {tilt}: {m}") for m, _ in TABLE1_MODES]))
        thumbs.append(side_by_side([
            thumbnail(labelled(frames["homogeneous"].image, f"{tilt} deg, homogeneous"), 300),
            thumbnail(labelled(frames["linear N"].image, f"{tilt} deg, linear N"), 300),
            thumbnail(labelled(frames["linear N+E"].image, f"{tilt} deg, linear N+E"), 300),
            thumbnail(diff_image(frames["linear N"].image, frames["homogeneous"].image,
                                 "|linear N - homogeneous|"), 300)]))
    sec.data["table1"] = table
    sec.data["table1_thresholds_texels"] = [[lim if math.isfinite(lim) else None, name]
                                            for lim, name in TABLE1_CLASSES]
    sec.data["kink_window_px"] = k
    sec.data["texel_deg"] = S.texel_deg
    e0 = table[0]["patch_pixels"]
    sec.text(f"Table 1 (scenes/figures/patch.toml): one square mirror patch of two "
             f"triangles sharing the edge from the near to the far corner, covering "
             f"{e0['width']}x{e0['height']} pixels ({e0['drawn']:,} drawn) of a "
             f"{base.width}x{base.height} frame; the corner normals are the face normal "
             f"tilted by the tilt toward the corner (an affine normal field, as on a "
             f"sphere patch: with homogeneous interpolation R is smooth across the "
             f"shared edge). Patches per hemisphere: the paper's count, 180/tilt around "
             f"(18 at 10 degrees, 6 at 30). Displacement: the largest angle between the "
             f"frame's R and the exact R, in environment texels ({S.texel_deg:.3f} "
             f"degrees). Kink: the largest relative change of the slope of R across the "
             f"shared edge along a scanline ({k} pixels each side). Class by the largest "
             f"displacement: nearly invisible up to {TABLE1_CLASSES[0][0]:g} texel (below "
             f"the environment's own resolution), acceptable up to "
             f"{TABLE1_CLASSES[1][0]:g} texels, severe beyond.")
    sec.table(["tilt (deg)", "patches / hemisphere (180/tilt)", "displacement hom. (texels)",
               "linear N (texels)", "linear N mean", "linear N+E (texels)",
               "kink hom. (%)", "kink linear N (%)", "kink linear N+E (%)",
               "class linear N", "class linear N+E", "paper"], rows)
    size_rows = []
    for entry in table:
        row = [entry["tilt_deg"], entry["linear N"]["r_error_texels"]["max"],
               entry["linear N"]["class"]]
        for sm in entry["smaller"]:
            row += [sm["linear N"]["r_error_texels"]["max"], sm["linear N"]["class"]]
        row += [entry["paper_class"]]
        size_rows.append(row)
    e1, e2 = table[0]["smaller"]
    sec.text("The same patch made smaller on the screen (scaled about its centre, same "
             "camera; measured in the golden model only): largest displacement of the "
             "mirror image with linear normals, in environment texels, and its class.")
    sec.table(["tilt (deg)", f"{e0['width']}x{e0['height']} px", "class",
               f"{e1['width']}x{e1['height']} px", "class",
               f"{e2['width']}x{e2['height']} px", "class", "paper"], size_rows)
    agree = []
    for col, label in ((None, f"{e0['width']}x{e0['height']}"),
                       (0, f"{e1['width']}x{e1['height']}"),
                       (1, f"{e2['width']}x{e2['height']}")):
        cls = [(e["linear N"] if col is None else e["smaller"][col]["linear N"])["class"]
               for e in table]
        same = sum(1 for c, e in zip(cls, table, strict=True) if c == e["paper_class"])
        last = {name: max((e["tilt_deg"] for c, e in zip(cls, table, strict=True)
                           if c == name), default=None)
                for name in ("nearly invisible", "acceptable")}
        agree.append({"patch_px": label, "agrees_with_paper": same, "of": len(table),
                      "largest_nearly_invisible_tilt": last["nearly invisible"],
                      "largest_acceptable_tilt": last["acceptable"]})
    sec.data["table1_agreement"] = agree
    hom_kink = 100 * max(e["homogeneous"]["kink"]["relative_max"] for e in table)
    sec.text("Agreement of the linear-normal classes with the paper's (0-10 nearly "
             "invisible, 10-30 acceptable, over 30 severe): "
             + "; ".join(f"{a['patch_px']} px patch: {a['agrees_with_paper']} of {a['of']} "
                         f"tilts (nearly invisible up to "
                         f"{_fmt(a['largest_nearly_invisible_tilt'])} degrees, acceptable up "
                         f"to {_fmt(a['largest_acceptable_tilt'])})" for a in agree)
             + ". With homogeneous normals and eye vectors every tilt stays below "
             f"{max(e['homogeneous']['r_error_texels']['max'] for e in table):.3g} texels "
             "and shows no kink at the shared edge (the fixed-point noise of the fit "
             f"only, at most {hom_kink:.2g}%): the grid bows smoothly, as the paper "
             "reports for 45 degrees.")
    sec.image(S.save("table1_sheet.png", stacked(thumbs)),
              "Table 1 frames (hardware), every tilt: homogeneous, linear N, linear N+E, "
              "and where linear N differs from homogeneous; full size in "
              "table1_tiltNN.png")
    return sec


# ---------------------------------------------------------------------------------------
# Figure 4-1: eye vector against normal variation over one surface


def triangle_spreads(fi: FrameInputs) -> dict:
    """Per setup triangle, the largest angle between two of its vertex normals and
    between two of its vertex eye vectors (degrees): medians and maxima."""
    v = fi.setup.values
    out = {}
    for name, pre in (("normal", "n"), ("eye", "e")):
        vec = np.stack([v[f"{pre}{a}"] for a in "xyz"], axis=-1)      # (T, 3, 3)
        if vec.shape[0] == 0:
            out[name] = {"median_deg": 0.0, "max_deg": 0.0}
            continue
        pairs = [angle_deg(vec[:, i], vec[:, j]) for i, j in ((0, 1), (0, 2), (1, 2))]
        spread = np.max(np.stack(pairs), axis=0)
        out[name] = {"median_deg": float(np.median(spread)), "max_deg": float(spread.max())}
    out["triangles"] = int(fi.setup.w.shape[0])
    return out


def fig_4_1(S: Session) -> Section:
    sec = Section("fig4-1", "Figure 4-1: the eye vector varies far more than the normal")
    S.log("[fig4-1] the Table 1 patch at 10 degrees")
    got = {}
    for mode in ("homogeneous", "linear N+E"):
        if f"patch10-{mode}" in S.cache:
            got[mode] = S.cache[f"patch10-{mode}"]
            continue
        base = patch_scene(S, 10.0)
        ex = got["homogeneous"][1] if got else S.exact(base)
        modes = dict(TABLE1_MODES)[mode]
        got[mode] = (S.frame(f"fig4-1-{mode.replace(' ', '-')}", with_modes(base, **modes),
                             fields=VEC_FIELDS), ex)
    fr, ex = got["homogeneous"]
    live = fr.buf["covered"] & ex.mask
    e = unit(model_vectors(fr.buf, "e"))
    n = unit(model_vectors(fr.buf, "n"))
    e_mean, n_mean = unit(e[live].mean(0)), unit(n[live].mean(0))
    e_var = np.where(live, angle_deg(e, e_mean), np.nan)
    n_var = np.where(live, angle_deg(n, n_mean), np.nan)
    data = {"surface": "Table 1 patch, tilt 10 degrees, homogeneous frame",
            "eye": {"range_deg": max_spread_deg(e[live]),
                    "from_mean": summary(e_var[live], "degrees")},
            "normal": {"range_deg": max_spread_deg(n[live]),
                       "from_mean": summary(n_var[live], "degrees")},
            "exact_eye_range_deg": max_spread_deg(ex.values["e"][ex.mask]),
            "exact_normal_range_deg": max_spread_deg(ex.values["n"][ex.mask])}
    data["ratio"] = data["eye"]["range_deg"] / max(data["normal"]["range_deg"], 1e-12)
    # what linear interpolation does to each, on the same surface
    fl, _ = got["linear N+E"]
    ll = fl.buf["covered"] & ex.mask
    data["linear_error"] = {
        "eye": summary(angle_deg(model_vectors(fl.buf, "e")[ll], ex.values["e"][ll]),
                       "degrees"),
        "normal": summary(angle_deg(model_vectors(fl.buf, "n")[ll], ex.values["n"][ll]),
                          "degrees")}
    # per triangle, over several scenes
    spreads = {"Table 1 patch, tilt 10": triangle_spreads(fr.fi)}
    for label, path in (("Figure 3-2 mirror", "mirror.toml"),
                        ("Figure 3-5 hemispheres", "figures/hemispheres.toml"),
                        ("Table 2 scene", "figures/table2.toml")):
        spreads[label] = triangle_spreads(frame_inputs(S.scene(path), S.params))
    data["per_triangle"] = spreads
    sec.data = data
    vmax = max(float(np.nanmax(e_var)), float(np.nanmax(n_var)), 1e-3)
    sec.text("Over one surface, the Table 1 patch at a 10 degree tilt (the paper's limit "
             "of nearly invisible artifacts), from the golden model's interpolated E and N "
             "of the homogeneous frame: the angle of each pixel's vector to the surface's "
             "mean direction, on one scale.")
    sec.image(S.save("fig4-1_maps.png", side_by_side([
        heatmap(e_var, live, vmax, "E: angle to its mean direction (deg)"),
        heatmap(n_var, live, vmax, "N: angle to its mean direction (deg)")])),
        f"variation of the eye vector (left) and of the normal (right), 0 to {vmax:.3g} "
        "degrees")
    ys = np.nonzero(live)[0]
    yc = int((ys.min() + ys.max()) // 2)
    cols = np.arange(fr.scene.width)
    sec.image(S.save("fig4-1_plot.png", line_plot(
        [("eye vector E", cols, e_var[yc], (30, 80, 200)),
         ("normal N", cols, n_var[yc], (200, 40, 30))],
        xlabel=f"pixel column (row {yc}, through the patch centre)",
        ylabel="degrees from the mean direction", title="Figure 4-1")),
        "the same along the scanline through the patch centre")
    sec.table(["vector", "range over the surface (deg)", "max from mean (deg)",
               "mean from mean (deg)", "linear interpolation error max (deg)", "mean (deg)"],
              [["eye vector E", data["eye"]["range_deg"], data["eye"]["from_mean"]["max"],
                data["eye"]["from_mean"]["mean"], data["linear_error"]["eye"]["max"],
                data["linear_error"]["eye"]["mean"]],
               ["normal N", data["normal"]["range_deg"], data["normal"]["from_mean"]["max"],
                data["normal"]["from_mean"]["mean"], data["linear_error"]["normal"]["max"],
                data["linear_error"]["normal"]["mean"]]])
    sec.text(f"Over this surface E spans {data['eye']['range_deg']:.1f} degrees and N "
             f"{data['normal']['range_deg']:.1f} (ratio {data['ratio']:.1f}); float64: "
             f"{data['exact_eye_range_deg']:.1f} and {data['exact_normal_range_deg']:.1f}. "
             "Per triangle (largest angle between two vertex vectors, from the host's "
             "setup), in every figure scene:")
    sec.table(["scene", "triangles", "E spread median (deg)", "E max", "N spread median (deg)",
               "N max"],
              [[k, v["triangles"], v["eye"]["median_deg"], v["eye"]["max_deg"],
                v["normal"]["median_deg"], v["normal"]["max_deg"]] for k, v in spreads.items()])
    return sec


# ---------------------------------------------------------------------------------------
# Table 2: which attributes need homogeneous interpolation


def _wrapped(d):
    return (d + 0.5) % 1.0 - 0.5


def attribute_error(attr: str, fr: Frame, ex: Exact, S: Session) -> dict:
    """The error of the attribute ``attr`` in frame ``fr`` against the exact float64
    value per pixel, in its natural unit."""
    b = fr.buf
    live = b["covered"] & ex.mask & (b["material"] == ex.material)
    scene = fr.scene
    ground = live & (ex.material == 0)
    if attr in ("texcoord", "bumpcoord"):
        ku, kv, key = ("u", "v", "tex") if attr == "texcoord" else ("s", "t", "bump")
        size = S.params.texture_size if attr == "texcoord" else S.params.bump_size
        du = _wrapped(b[ku][ground] * TEXCOORD.ulp - ex.values[key][ground][:, 0])
        dv = _wrapped(b[kv][ground] * TEXCOORD.ulp - ex.values[key][ground][:, 1])
        return summary(np.hypot(du, dv) * size, "map texels")
    if attr in ("eye", "normal"):
        pre, key = ("e", "e") if attr == "eye" else ("n", "n")
        out = summary(angle_deg(model_vectors(b, pre)[live], ex.values[key][live]), "degrees")
        out["r_error"] = summary(angle_deg(model_vectors(b, "r")[live], ex.values["r"][live]),
                                 "degrees")
        return out
    if attr == "light":
        lpos = next(np.asarray(li.position[:3], float) / li.position[3]
                    for li in scene.lights if li.position[3] != 0)
        p = model_positions(b, fr.fi, scene)
        out = summary(angle_deg(lpos - p[live], lpos - ex.values["p"][live]), "degrees")
        out["position_error"] = summary(np.linalg.norm(p[live] - ex.values["p"][live],
                                                       axis=-1), "world units")
        return out
    if attr == "color":
        c = np.stack([b[k] for k in ("cr", "cg", "cb")], -1) * COLOR.ulp
        return summary(np.abs(c[ground] - ex.values["c"][ground]).max(-1) * 255,
                       "8-bit steps")
    if attr == "depth":
        both = b["covered"] & ex.mask
        wrong = both & (b["material"] != ex.material)
        return {"count": int(both.sum()), "max": int(wrong.sum()),
                "mean": float(wrong.sum() / max(both.sum(), 1)), "p99": 0.0,
                "unit": "pixels showing another surface than float64 (max: count, mean: "
                        "share)"}
    raise ValueError(attr)


def verdict(diff: dict) -> str:
    if diff["share_over_16"] >= TABLE2_STRICT:
        return "strictly needed"
    if diff["share_over_4"] >= TABLE2_RECOMMENDED or \
            diff["share_over_16"] >= TABLE2_RECOMMENDED_16:
        return "recommended"
    return "not critical"


TABLE2_LABELS = {"texcoord": "texture coordinates (u, v)", "bumpcoord": "bump coordinates "
                 "(s, t)", "eye": "eye vector E", "normal": "normal vector N",
                 "light": "light vector of a local light (via P)", "color": "vertex colour",
                 "depth": "depth"}


def table_2(S: Session) -> Section:
    sec = Section("table2", "Table 2: which attributes need homogeneous interpolation")
    base = S.scene("figures/table2.toml")
    S.log(f"[table2] {base.width}x{base.height}")
    ex = S.exact(base)
    hom = S.frame("table2-homogeneous", base, fields=ALL_FIELDS)
    rows, data = [], {}
    shots = []
    for attr in ATTRIBUTES:
        fr = S.frame(f"table2-linear-{attr}", with_modes(base, **{attr: "linear"}),
                     fields=ALL_FIELDS)
        err, base_err = attribute_error(attr, fr, ex, S), attribute_error(attr, hom, ex, S)
        diff = mode_difference(fr, hom)
        v = verdict(diff)
        data[attr] = {"error_linear": err, "error_homogeneous": base_err,
                      "image_vs_homogeneous": diff, "verdict": v,
                      "against_float64": fr.record.get("against_float64")}
        extra = ""
        if "r_error" in err:
            extra = f"R: {err['r_error']['max']:.3g} (hom. {base_err['r_error']['max']:.3g})"
        if "position_error" in err:
            extra = f"P: {err['position_error']['max']:.3g} world units"
        rows.append([TABLE2_LABELS[attr], err["unit"], err["max"], err["mean"],
                     base_err["max"], extra, 100 * diff["share_over_4"],
                     100 * diff["share_over_16"], diff["max_abs"], v])
        shots.append(side_by_side([
            thumbnail(labelled(fr.image, f"{attr} linear"), 340),
            thumbnail(diff_image(fr.image, hom.image, f"|{attr} linear - homogeneous|"),
                      340)]))
        S.save(f"table2_{attr}.png", side_by_side([
            labelled(hom.image, "all homogeneous"), labelled(fr.image, f"{attr} linear"),
            diff_image(fr.image, hom.image, "|linear - homogeneous|, 8-bit steps")]))
    counts = {k: sum(1 for d in data.values() if d["verdict"] == k)
              for k in ("strictly needed", "recommended", "not critical")}
    data["counts"] = counts
    data["paper_counts"] = {"strictly needed": 2, "recommended": 1, "not critical": 2}
    data["thresholds"] = {"strictly_needed_share_over_16": TABLE2_STRICT,
                          "recommended_share_over_4": TABLE2_RECOMMENDED,
                          "recommended_share_over_16": TABLE2_RECOMMENDED_16}
    data["eye_over_normal_r_error"] = (data["eye"]["error_linear"]["r_error"]["max"]
                                       / max(data["normal"]["error_linear"]["r_error"]["max"],
                                             1e-12))
    sec.data = data
    sec.text("One scene (scenes/figures/table2.toml): a ground of 56 triangles in "
             "perspective, each row spanning the same depth ratio, 1.35 (grid texture, "
             "ripple bump map, a colour per vertex, a local light close above it, a weak "
             "grid-cube reflection) and a coarse shiny ball sunk into it. Each row: the "
             "frame with only that attribute interpolated linearly. Error: the golden "
             "model's attribute in that frame against the exact float64 value per pixel "
             "(homogeneous: the same in the all-homogeneous frame, i.e. the fixed-point "
             "error); texture and bump coordinates and colour "
             "on the ground, the rest everywhere. Verdict by the image change against the "
             f"all-homogeneous frame: strictly needed if at least {100 * TABLE2_STRICT:g}% "
             f"of the drawn pixels change by more than 16 of 255 steps; recommended if at "
             f"least {100 * TABLE2_RECOMMENDED:g}% change by more than 4 (or "
             f"{100 * TABLE2_RECOMMENDED_16:g}% by more than 16); else not critical.")
    sec.table(["attribute", "unit", "linear: max error", "mean", "homogeneous: max",
               "effect (max)", "pixels > 4 steps (%)", "pixels > 16 steps (%)",
               "largest change (steps)", "verdict"], rows)
    sec.text(f"Measured verdicts: {counts['strictly needed']} strictly needed, "
             f"{counts['recommended']} recommended, {counts['not critical']} not critical "
             "(the paper's scan kept 2, 1 and 2 over its rows, which it did not name). "
             f"The eye vector's linear interpolation moves R by up to "
             f"{data['eye']['error_linear']['r_error']['max']:.3g} degrees, the normal's by "
             f"{data['normal']['error_linear']['r_error']['max']:.3g} "
             f"(ratio {data['eye_over_normal_r_error']:.1f}).")
    sec.image(S.save("table2_sheet.png", stacked(shots)),
              "each attribute linear (hardware) and its difference from the all-homogeneous "
              "frame; full size in table2_ATTRIBUTE.png")
    sec.image(S.save("table2_homogeneous.png", labelled(hom.image, "all homogeneous")),
              "the all-homogeneous frame")
    return sec


# ---------------------------------------------------------------------------------------
# The arctan correction


def arctan_environment(d) -> np.ndarray:
    """The arctan figure's environment, a function of the direction alone: lines of
    latitude and longitude every 10 degrees, 0.8 degrees wide (edges softened over
    0.3 degrees), on the grid cube's face tints (by the major axis, ties z > y > x)."""
    d = unit(d)
    lat = np.arcsin(np.clip(d[..., 1], -1, 1))
    lon = np.arctan2(d[..., 0], d[..., 2])
    sp, half, soft = np.radians(10.0), np.radians(0.4), np.radians(0.15)
    dlat = np.abs((lat / sp + 0.5) % 1.0 - 0.5) * sp
    dlon = np.abs((lon / sp + 0.5) % 1.0 - 0.5) * sp * np.cos(lat)
    cov = np.clip((half + soft - np.minimum(dlat, dlon)) / (2 * soft), 0, 1)[..., None]
    face = ref.cube_coordinates(d)[0]
    tint = np.asarray(maps.GRID_TINTS, dtype=np.float64)[face]
    return tint * (1 - cov) + np.array([0.12, 0.12, 0.2]) * cov


def plain_directions(size: int) -> np.ndarray:
    """(6, S, S, 3) unit texel-centre directions of a plain cube map: texel (row j,
    column i) at face coordinates ((2 i + 1)/S - 1, (2 j + 1)/S - 1), uniform in the
    ratio minor/major (``maps.cube_directions`` without the tangent)."""
    c = (np.arange(size) + 0.5) / size * 2 - 1
    out = np.empty((6, size, size, 3))
    for f, (major, s_axis, s_neg, t_axis, t_neg) in enumerate(FACE_TABLE):
        out[f, ..., major] = -1.0 if f % 2 else 1.0
        out[f, ..., s_axis] = (-c if s_neg else c)[None, :]
        out[f, ..., t_axis] = (-c if t_neg else c)[:, None]
    return unit(out)


def sample_cube_plain(faces: np.ndarray, d, filter: str) -> np.ndarray:
    """``reference.sample_cube`` without the arctan correction (float64)."""
    size = faces.shape[1]
    d = np.asarray(d, dtype=np.float64)
    face, a_s, a_t = ref.cube_coordinates(d)
    x = np.clip((a_s + 1) / 2 * size - 0.5, 0, size - 1)
    y = np.clip((a_t + 1) / 2 * size - 0.5, 0, size - 1)
    if filter == "nearest":
        return faces[face, np.floor(y + 0.5).astype(np.int64), np.floor(x + 0.5).astype(np.int64)]
    x0, y0 = np.floor(x).astype(np.int64), np.floor(y).astype(np.int64)
    fx, fy = (x - x0)[..., None], (y - y0)[..., None]
    x1, y1 = np.minimum(x0 + 1, size - 1), np.minimum(y0 + 1, size - 1)
    top = faces[face, y0, x0] * (1 - fx) + faces[face, y0, x1] * fx
    bot = faces[face, y1, x0] * (1 - fx) + faces[face, y1, x1] * fx
    return top * (1 - fy) + bot * fy


def plain_cube_sampler_model(p, inputs: dict, state: dict, cube_faces) -> dict:
    """``model.cube_sampler.cube_sampler_model`` with the arctan ROM left out (the face
    coordinates sc/|ma| address the texels directly): the ablation "without the arctan
    correction". The hardware has no such mode."""
    from model.cube_face import AXES
    mat = check_material(inputs["material"])
    enable, bilinear = check_state(state)
    faces = check_faces(p, cube_faces)
    vec = {axis: p.input_format.check_codes(np.asarray(inputs[k], dtype=np.int64), k)
           for axis, k in zip(AXES, p.input_fields, strict=True)}
    cf = cube_face_model(p.cube, vec)
    bil = bilinear[mat]
    i0, fx = cube_axis(p, cf["s"], bil)
    j0, fy = cube_axis(p, cf["t"], bil)
    i1, j1 = (i0 + 1) & (p.face_size - 1), (j0 + 1) & (p.face_size - 1)
    f = cf["face"]
    show = (enable[mat] == 1) & (cf["zero"] == 0)
    w = p.weight_bits
    out = {}
    for c, name in enumerate(p.output_fields):
        ch = faces[..., c]
        s = bilinear_sum(ch[f, j0, i0], ch[f, j0, i1], ch[f, j1, i0], ch[f, j1, i1], fx, fy, w)
        out[name] = np.where(show, round_shift(s, 2 * w), 0)
    return out


def shade_without_arctan(fi: FrameInputs, frags: dict) -> dict:
    """``model.render.shade_fragments``, then the environment colour again from
    :func:`plain_cube_sampler_model` and the blend again with it: the frame's shading
    without the arctan correction of the environment cube (the figure's scene uses no
    other cube)."""
    from model.blend import blend_model
    sp = fi.params.stage_params()
    f = shade_fragments(fi, frags)
    f.update(plain_cube_sampler_model(sp["environment"], f, fi.states["environment"],
                                      fi.maps["environment"]))
    f.update(blend_model(sp["blend"], f, fi.states["blend"]))
    return f


def texel_solid_angle_at(d, size: int, corrected: bool) -> np.ndarray:
    """Solid angle (steradians) of the texel a lookup in direction d reads (nearest),
    equi-angular with the exact arctan (``corrected``) or plain."""
    _, a_s, a_t = ref.cube_coordinates(d)
    if corrected:
        a_s, a_t = (4 / np.pi * np.arctan(a) for a in (a_s, a_t))
        edges = np.tan(np.pi / 4 * np.linspace(-1, 1, size + 1))
    else:
        edges = np.linspace(-1, 1, size + 1)
    i = np.clip(np.floor((a_s + 1) / 2 * size).astype(np.int64), 0, size - 1)
    j = np.clip(np.floor((a_t + 1) / 2 * size).astype(np.int64), 0, size - 1)
    x, y = np.meshgrid(edges, edges, indexing="ij")
    corner = np.arctan2(x * y, np.sqrt(1 + x * x + y * y))
    omega = corner[1:, 1:] - corner[:-1, 1:] - corner[1:, :-1] + corner[:-1, :-1]
    return omega[i, j]


def arctan_figure(S: Session) -> Section:
    sec = Section("arctan", "The arctan address correction")
    base = S.scene("figures/arctan.toml")
    size = S.cube_size
    S.log(f"[arctan] {base.width}x{base.height}, faces of {size} texels")
    eq = maps.cube_from_function(size, arctan_environment).faces
    plain = maps.to_uint8(arctan_environment(plain_directions(size)))
    name = next(iter(base.cube_maps))
    with_c = dataclasses.replace(base, cube_maps={name: CubeMap(faces=eq)})
    without = dataclasses.replace(base, cube_maps={name: CubeMap(faces=plain)})
    ex = S.exact(with_c)
    fw = S.frame("arctan-with", with_c)
    fo = S.frame("arctan-without", without, shade=shade_without_arctan, reference=False)
    rexact = ex.values["r"].astype(np.float64)
    mask = ex.mask
    bg = np.broadcast_to(np.asarray(base.background, np.uint8), (*mask.shape, 3))
    truth = np.where(mask[..., None], maps.to_uint8(arctan_environment(
        np.nan_to_num(rexact))), bg)
    filt = next(iter(base.materials.values())).filter
    ref_without = np.where(mask[..., None], maps.to_uint8(sample_cube_plain(
        plain.astype(np.float64) / 255, np.nan_to_num(rexact), filt) / 1.0), bg)
    fo.record["against_float64"] = ref.image_error(fo.image, ref_without)
    _, a_s, a_t = ref.cube_coordinates(np.nan_to_num(rexact))
    amax = np.maximum(np.abs(a_s), np.abs(a_t))
    regions = {"all": mask, "face centres (|a| < 0.4)": mask & (amax < 0.4),
               "face borders (|a| > 0.8)": mask & (amax > 0.8)}
    data = {"face_size": size, "filter": filt, "spread": {}}
    for texels in sorted({size, 256}):
        data["spread"][str(texels)] = {
            "plain": texel_solid_angle_spread(texels=texels, corrected=False),
            "arctan_rom": texel_solid_angle_spread(texels=texels),
            "arctan_exact": texel_solid_angle_spread(texels=texels, ideal=True)}
    rows = []
    for label, fr in (("with (hardware: equi-angular map + arctan ROM)", fw),
                      ("without (model ablation: plain map, no arctan)", fo)):
        d = np.abs(fr.image.astype(np.int64) - truth.astype(np.int64)).max(axis=2)
        reg = {k: {"mean_steps": float(d[m].mean()) if m.any() else 0.0,
                   "share_over_16": float((d[m] > 16).mean()) if m.any() else 0.0,
                   "pixels": int(m.sum())} for k, m in regions.items()}
        key = "with" if fr is fw else "without"
        data[key] = {"against_exact_environment": reg,
                     "against_float64": fr.record.get("against_float64"),
                     "image_from": fr.record["image_from"]}
        rows.append([label] + [reg[k]["mean_steps"] for k in regions]
                    + [100 * reg["all"]["share_over_16"], fr.record["against_float64"]["max_abs"]])
    om_eq = np.where(mask, texel_solid_angle_at(np.nan_to_num(rexact), size, True), np.nan)
    om_pl = np.where(mask, texel_solid_angle_at(np.nan_to_num(rexact), size, False), np.nan)
    mean_texel = 4 * np.pi / (6 * size * size)
    data["texel_solid_angle_on_the_ball"] = {
        "with": {"max_over_min": float(np.nanmax(om_eq) / np.nanmin(om_eq))},
        "without": {"max_over_min": float(np.nanmax(om_pl) / np.nanmin(om_pl))},
        "mean_texel_sr": mean_texel}
    sec.data = data
    sec.text(f"A mirror ball (scenes/figures/arctan.toml) reflecting a latitude-longitude "
             f"grid (a function of the direction, so that the exact colour is known per "
             f"pixel), {filt} filtering, {size} texels a face. With: the grid stored "
             f"equi-angular and looked up through the arctan ROM (the hardware). Without: "
             f"the same grid stored plain (texel centres uniform in minor/major) and looked "
             f"up without the correction; the hardware has no such mode, so this frame "
             f"comes from the golden model with the arctan stage left out "
             f"(plain_cube_sampler_model), checked against its own float64 sampler.")
    sec.image(S.save("arctan_pair.png", side_by_side([
        labelled(fw.image, "with arctan (hardware)"),
        labelled(fo.image, "without (model ablation)"),
        labelled(truth, "exact environment per pixel")])),
        "with and without the correction, and the environment at the exact R")
    sec.image(S.save("arctan_diff.png", side_by_side([
        diff_image(fw.image, truth, "|with - exact|"),
        diff_image(fo.image, truth, "|without - exact|"),
        diff_image(fw.image, fo.image, "|with - without|")])), "where they differ")
    sec.image(S.save("arctan_texels.png", side_by_side([
        heatmap(om_eq / mean_texel, mask, 2.0, "texel solid angle / mean, with"),
        heatmap(om_pl / mean_texel, mask, 2.0, "texel solid angle / mean, without")])),
        "solid angle of the texel each pixel reads, relative to the mean texel "
        "(4 pi / 6 S^2), on one scale (0 to 2)")
    sp = data["spread"]
    sec.table(["texels a side", "spread plain (largest / smallest texel)",
               "with the arctan ROM", "exact arctan"],
              [[int(k), v["plain"], v["arctan_rom"], v["arctan_exact"]] for k, v in sp.items()])
    sec.table(["frame", "mean error vs exact (steps)", "face centres", "face borders",
               "pixels > 16 steps (%)", "max vs own float64 (steps)"], rows)
    return sec


# ---------------------------------------------------------------------------------------
# DirectPhong against reflectance cubes


def reflectance_variant(scene: Scene, exponent: float) -> Scene:
    """``scene`` in VISA's reflectance-cube mode with one exponent for every material
    (the cubes take the first specular material's)."""
    mats = {k: dataclasses.replace(m, shininess=float(exponent))
            for k, m in scene.materials.items()}
    return dataclasses.replace(scene, lighting="reflectance", materials=mats)


def _ball_errors(img, target, material, names) -> dict:
    d = np.abs(img.astype(np.int64) - target.astype(np.int64))
    out = {}
    for k, name in enumerate(names):
        m = material == k
        out[name] = {"mean_steps": float(d[m].mean()) if m.any() else 0.0,
                     "max_steps": int(d[m].max()) if m.any() else 0}
    m = material >= 0
    out["both"] = {"mean_steps": float(d[m].mean()) if m.any() else 0.0,
                   "max_steps": int(d[m].max()) if m.any() else 0}
    return out


def phong_figure(S: Session) -> Section:
    sec = Section("phong", "DirectPhong against reflectance cubes")
    base = S.scene("figures/phong.toml")
    names = list(base.materials)
    exps = {k: m.shininess for k, m in base.materials.items()}
    S.log(f"[phong] {base.width}x{base.height}, exponents {exps}")
    dp = S.frame("phong-directphong", base, fields=("material",))
    mat = np.where(dp.buf["covered"], dp.buf["material"], -1)
    # the single exponent that comes closest, tried at a quarter of the size
    small = dataclasses.replace(base, width=max(32, base.width // 4),
                                height=max(16, base.height // 4))
    target = ref.to_uint8(ref.render_reference(small, subpixel_bits=SUBPIXEL.frac)[0])
    sweep = []
    for n in PHONG_EXPONENTS:
        fr = S.frame(f"phong-sweep-n{n}", reflectance_variant(small, n), fields=("material",),
                     reference=False, hardware=False)
        m = np.where(fr.buf["covered"], fr.buf["material"], -1)
        sweep.append({"exponent": n, **_ball_errors(fr.image, target, m, names)})
    best = min(sweep, key=lambda r: r["both"]["mean_steps"])["exponent"]
    rc = S.frame(f"phong-reflectance-n{best}", reflectance_variant(base, best),
                 fields=("material",))
    data = {"exponents": exps, "lights": len(base.lights), "sweep": sweep,
            "best_exponent": best,
            "reflectance_vs_directphong": _ball_errors(rc.image, dp.image, mat, names),
            "directphong_against_float64": dp.record.get("against_float64"),
            "reflectance_against_float64": rc.record.get("against_float64"),
            "image_difference": mode_difference(rc, dp)}
    sec.data = data
    sec.text(f"Two balls, {len(base.lights)} coloured directional lights "
             f"(scenes/figures/phong.toml): exponent {exps[names[0]]:g} on the left "
             f"({names[0]}), {exps[names[1]]:g} on the right ({names[1]}). DirectPhong "
             f"computes each ball's own exponent per light; VISA's reflectance cubes hold "
             f"one exponent for the scene. Tried at {small.width}x{small.height} in the "
             f"golden model with each exponent of {list(PHONG_EXPONENTS)} against the "
             f"float64 DirectPhong frame, the closest is {best}; rendered at full size on "
             f"the hardware:")
    sec.image(S.save("phong_pair.png", side_by_side([
        labelled(dp.image, "DirectPhong"), labelled(rc.image, f"reflectance cubes, n = {best}")])),
        "DirectPhong (left) and the closest reflectance-cube frame (right)")
    sec.image(S.save("phong_diff.png", diff_image(rc.image, dp.image,
                                                   "|reflectance - DirectPhong|, 8-bit steps")),
              "where they differ")
    sec.image(S.save("phong_sweep.png", line_plot(
        [(f"{names[0]} (n={exps[names[0]]:g})", [np.log2(r["exponent"]) for r in sweep],
          [r[names[0]]["mean_steps"] for r in sweep], (200, 60, 30)),
         (f"{names[1]} (n={exps[names[1]]:g})", [np.log2(r["exponent"]) for r in sweep],
          [r[names[1]]["mean_steps"] for r in sweep], (40, 70, 200)),
         ("both", [np.log2(r["exponent"]) for r in sweep],
          [r["both"]["mean_steps"] for r in sweep], (0, 0, 0))],
        xlabel="log2 of the reflectance cubes' exponent", ylabel="mean error, 8-bit steps",
        title="reflectance cubes against DirectPhong")),
        "mean error of the reflectance-cube frame against the float64 DirectPhong frame, "
        "per ball, by exponent")
    sec.table(["exponent", f"{names[0]} mean (steps)", f"{names[1]} mean", "both mean",
               "both max"],
              [[r["exponent"], r[names[0]]["mean_steps"], r[names[1]]["mean_steps"],
                r["both"]["mean_steps"], r["both"]["max_steps"]] for r in sweep])
    rv = data["reflectance_vs_directphong"]
    sec.table(["full-size frames", f"{names[0]} mean (steps)", f"{names[0]} max",
               f"{names[1]} mean", f"{names[1]} max", "vs own float64: max"],
              [[f"reflectance n = {best} vs DirectPhong", rv[names[0]]["mean_steps"],
                rv[names[0]]["max_steps"], rv[names[1]]["mean_steps"],
                rv[names[1]]["max_steps"], rc.record["against_float64"]["max_abs"]],
               ["DirectPhong vs float64", None, None, None, None,
                dp.record["against_float64"]["max_abs"]]])
    return sec


FIGURE_FUNCTIONS = {"fig3-2": fig_3_2, "fig3-3": fig_3_3, "fig3-5": fig_3_5,
                    "fig4-1": fig_4_1, "table2": table_2, "arctan": arctan_figure,
                    "phong": phong_figure}


# ---------------------------------------------------------------------------------------
# Report


def _clean(x):
    """JSON-safe copy: numpy scalars to Python, non-finite floats to strings."""
    if isinstance(x, dict):
        return {str(k): _clean(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_clean(v) for v in x]
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return "inf" if x > 0 else ("-inf" if x < 0 else "nan")
    return x


def _frames_table(records) -> str:
    rows = []
    for r in records:
        if r["image_from"] == "model (measurement only)":
            continue
        f64 = r.get("against_float64") or {}
        rows.append([r["frame"], f"{r['width']}x{r['height']}", r["fragments"],
                     r["image_from"], r.get("clocks"), r.get("equals_model"),
                     r.get("hardware_seconds"), r["model_seconds"], f64.get("max_abs"),
                     f64.get("pixels_over_4")])
    return md_table(["frame", "size", "fragments", "image from", "clocks", "equals model",
                     "hardware s", "model s", "vs float64: max steps", "pixels > 4"], rows)


def write_report(S: Session, sections, report: Path, seconds: float) -> dict:
    hw = [r for r in S.records if "equals_model" in r]
    meta = {"backend": S.backend, "scale": S.scale, "seconds": round(seconds, 1),
            "cpu_count": os.cpu_count(), "pipeline": dataclasses.asdict(S.params),
            "hardware_frames": len(hw),
            "hardware_frames_equal_to_model": sum(1 for r in hw if r["equals_model"]),
            "texel_deg": S.texel_deg}
    out = {"meta": meta, "figures": {s.key: {"title": s.title, "images": s.images, **s.data}
                                     for s in sections},
           "frames": S.records}
    report.parent.mkdir(parents=True, exist_ok=True)
    report.write_text(json.dumps(_clean(out), indent=1) + "\n")
    md = report.with_suffix(".md")
    rel = os.path.relpath(S.out_dir.resolve(), md.parent.resolve())
    lines = ["# The paper's figures and tables, measured", "",
             f"Produced by `python -m tb.figures --backend {S.backend} --size {S.scale:g}` "
             f"in {seconds:.0f} s on {os.cpu_count()} cores. Images: "
             + (f"the hardware (exported Verilog of the whole pipeline in Verilator); "
                f"{meta['hardware_frames_equal_to_model']} of {len(hw)} hardware frames equal "
                "the golden model's bit for bit." if S.backend != "model" else
                "the bit-exact golden model (`--backend model`: no hardware run)."),
             "Per-fragment figures (R, N', E, P, u, v, colour) are the golden model's "
             "intermediates of the same frames (bit-exact with the hardware, which only "
             "delivers colours), against the float64 reference with every attribute "
             "homogeneous (the exact per-pixel value). Every image is also compared with "
             "the float64 render of its own scene and modes (last table).", ""]
    for s in sections:
        lines += [f"## {s.title}", ""]
        for item in s.md:
            if isinstance(item, tuple):
                _, name, caption = item
                lines += [f"![{caption}]({rel}/{name})", "", f"*{caption}*", ""]
            else:
                lines += [item, ""]
    only = sum(1 for r in S.records if r["image_from"] == "model (measurement only)")
    lines += ["## Frames", "", "Every frame whose image the report shows (the float64 "
              "columns: the image against the float64 render of the same scene and modes; "
              f"{only} further frames were measured in the golden model only: Table 1's "
              "smaller patches, the exponent sweep; the first hardware frame's seconds "
              "include exporting and building the design when build/sim has no copy):", "",
              _frames_table(S.records), ""]
    md.write_text("\n".join(lines))
    return out


def run(names, *, backend: str = "model", scale: float = 1.0,
        out_dir: Path = Path("build/figures"), report: Path = Path("build/reports/figures.json"),
        build_root: Path = Path("build/sim"), runner: str = "auto", log=print) -> dict:
    """Render and measure the figures ``names`` (of FIGURES) and write the report."""
    t0 = time.perf_counter()
    S = Session(backend, scale, out_dir=out_dir, build_root=build_root, runner=runner, log=log)
    sections = []
    try:
        for name in FIGURES:
            if name in names:
                t = time.perf_counter()
                sections.append(FIGURE_FUNCTIONS[name](S))
                log(f"[{name}] done in {time.perf_counter() - t:.1f} s")
    finally:
        S.close()
    out = write_report(S, sections, report, time.perf_counter() - t0)
    images = sum(len(s.images) for s in sections)
    log(f"wrote {report}, {report.with_suffix('.md')} and {images} images in {out_dir} "
        f"({time.perf_counter() - t0:.0f} s)")
    return out


def _scale(text: str) -> float:
    if text in SIZES:
        return SIZES[text]
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected full, small or a scale in (0, 1], not "
                                         f"{text!r}") from None
    if not 0 < v <= 1:
        raise argparse.ArgumentTypeError(f"scale must be in (0, 1], not {v}")
    return v


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tb.figures",
                                 description=__doc__.split("\n")[0],
                                 epilog=__doc__.split("\n", 4)[-1],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--backend", choices=("verilator", "model"), default="verilator",
                    help="where the images come from (default %(default)s)")
    ap.add_argument("--size", type=_scale, default=1.0, metavar="full|small|SCALE",
                    help="frame sizes: full (default), small (1/8, for tests) or a scale "
                    "in (0, 1]")
    ap.add_argument("--only", nargs="+", choices=FIGURES, metavar="NAME",
                    help=f"only these figures (of {', '.join(FIGURES)})")
    ap.add_argument("--out-dir", type=Path, default=Path("build/figures"),
                    help="PNG directory (default %(default)s)")
    ap.add_argument("--report", type=Path, default=Path("build/reports/figures.json"),
                    help="JSON report; the Markdown goes next to it (default %(default)s)")
    ap.add_argument("--build-root", type=Path, default=Path("build/sim"),
                    help="Verilator build directory (default %(default)s)")
    ap.add_argument("--runner", choices=("auto", "cpp", "cocotb"), default="auto",
                    help="Verilator harness: the C++ one of tb/fast_frame.py, cocotb, or "
                    "auto (C++ when available; default)")
    args = ap.parse_args(argv)
    names = args.only or list(FIGURES)
    out = run(names, backend=args.backend, scale=args.size, out_dir=args.out_dir,
              report=args.report, build_root=args.build_root, runner=args.runner,
              log=lambda s: print(s, flush=True))
    meta = out["meta"]
    if meta["hardware_frames"] != meta["hardware_frames_equal_to_model"]:
        print("error: some hardware frames differ from the golden model", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
