"""The frame model: a Scene through the bit-exact models of every pipeline stage.

    host:      setup_frame (model/setup.py): clip, project, triangle setup records
    hardware:  Rasterizer -> Perspective -> BumpEngine -> ReflectedRay
               -> TextureSampler(u, v), CubeSampler x 3 (environment by R, diffuse by N',
                  specular by R) -> Lighting -> Blend -> DepthFramebuffer

Every stage's model is bit-exact with its hardware, and the chain here is the chain of
``hdl/visaplus.py``, so the frame it renders is the frame the hardware must produce,
bit for bit. ``frame_inputs`` gathers everything the hardware needs for one frame
(records, per-frame state, map contents); the simulation back-ends use the same object.

One map of each kind per frame: one texture, one bump map, one environment cube (the
memories hold one each); the diffuse and specular reflectance cubes are computed here
from the lights (VISA mode).

Speed (issue 5; ``python -m model.bench``): every fragment's colour is a function of
that fragment alone, so ``render_model`` makes the fragments and shades them in chunks
(``CHUNK_FRAGMENTS``, cache-sized) on a thread per CPU, and runs the depth and
frame-buffer model on the chunks in order; the per-frame work (checked states, maps
laid out for lookups) is done once (``_Frame``), and the stages' input checks once at
the rasterizer's output (``*_unchecked``: what follows is in range by construction).
By default it shades only the fragments whose colour the frame buffer keeps: the depth
test first, on x, y and depth alone, then the chain for the last fragment that passed
at each pixel (``_shade_visible``; ``visible_only=False`` shades every fragment, as
the hardware does). None of it changes a bit of the image or the statistics
(tests/test_model_speed_exactness.py).
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np

from model.blend import BlendParams, blend_model
from model.bump import BumpParams, bump_map, bump_prepare, bump_state, bump_unchecked
from model.cube_sampler import (
    CubeSamplerParams,
    cube_sampler_map,
    cube_sampler_prepare,
    cube_sampler_state,
    cube_sampler_unchecked,
)
from model.depth_framebuffer import DepthFramebufferParams, depth_framebuffer_model, pack_rgb
from model.formats import DEPTH
from model.lighting import LightingParams, lighting_state, lighting_unchecked
from model.lighting import check_state as check_lighting_state
from model.maps import reflectance_cubes
from model.perspective import (
    PerspectiveParams,
    perspective_checked_state,
    perspective_state,
    perspective_unchecked,
)
from model.rasterizer import RasterizerParams, rasterize_fragments, rasterize_plan
from model.reflect import ReflectParams, reflect_unchecked
from model.setup import FrameSetup, setup_frame
from model.texture_sampler import (
    TextureSamplerParams,
    texture_sampler_map,
    texture_sampler_prepare,
    texture_sampler_state,
    texture_sampler_unchecked,
)

__all__ = ["FrameInputs", "PipelineParams", "frame_inputs", "render_model"]


@dataclass(frozen=True)
class PipelineParams:
    """Elaboration parameters of the whole pipeline (map sizes, buffer size, channels)."""

    x_bits: int = 9            # frame buffer 2**x_bits x 2**y_bits
    y_bits: int = 9
    texture_size: int = 256
    bump_size: int = 256
    cube_size: int = 128
    light_channels: int = 2

    def __post_init__(self):
        DepthFramebufferParams(x_bits=self.x_bits, y_bits=self.y_bits)
        LightingParams(light_channels=self.light_channels)

    def stage_params(self) -> dict:
        return {
            "rasterizer": RasterizerParams(),
            "perspective": PerspectiveParams(),
            "bump": BumpParams(map_width=self.bump_size, map_height=self.bump_size),
            "reflect": ReflectParams(),
            "texture": TextureSamplerParams(map_width=self.texture_size,
                                            map_height=self.texture_size),
            "environment": CubeSamplerParams(role="environment", face_size=self.cube_size),
            "diffuse": CubeSamplerParams(role="diffuse", face_size=self.cube_size),
            "specular": CubeSamplerParams(role="specular", face_size=self.cube_size),
            "lighting": LightingParams(light_channels=self.light_channels),
            "blend": BlendParams(),
            "framebuffer": DepthFramebufferParams(x_bits=self.x_bits, y_bits=self.y_bits),
        }

    @classmethod
    def for_scene(cls, scene, **kw) -> PipelineParams:
        """Buffer size from the scene's resolution; map sizes from its maps."""
        def bits(n):
            return max(1, (int(n) - 1).bit_length())
        texture = texture_sampler_map(scene)
        bumps = bump_map(scene)
        cube = cube_sampler_map(scene)
        return cls(x_bits=bits(scene.width), y_bits=bits(scene.height),
                   texture_size=texture.shape[0] if texture is not None else 2,
                   bump_size=bumps.shape[0] if bumps is not None else 2,
                   cube_size=cube.shape[1] if cube is not None else 2, **kw)


@dataclass
class FrameInputs:
    """Everything the hardware needs for one frame, in its integer codes."""

    params: PipelineParams
    setup: FrameSetup
    states: dict                    # stage -> state dict
    maps: dict                      # "texture", "bump", "environment", "diffuse", "specular"
    background: int                 # RGB888 word, red in the low byte
    width: int
    height: int
    stats: dict = field(default_factory=dict)


def _blank(shape):
    return np.zeros(shape, dtype=np.uint8)


def frame_inputs(scene, params: PipelineParams | None = None) -> FrameInputs:
    params = params or PipelineParams.for_scene(scene)
    sp = params.stage_params()
    if scene.width > 1 << params.x_bits or scene.height > 1 << params.y_bits:
        raise ValueError(f"{scene.source}: {scene.width}x{scene.height} does not fit the "
                         f"{1 << params.x_bits}x{1 << params.y_bits} frame buffer")
    fs = setup_frame(scene, sp["rasterizer"])
    lighting = lighting_state(scene, 2.0 ** fs.position_shift,
                              light_channels=params.light_channels)
    states = {
        "rasterizer": fs.state,
        "perspective": perspective_state(scene),
        "bump": bump_state(scene),
        "texture": texture_sampler_state(scene),
        "environment": cube_sampler_state(scene, "environment"),
        "diffuse": cube_sampler_state(scene, "diffuse"),
        "specular": cube_sampler_state(scene, "specular"),
        "lighting": lighting,
        "blend": lighting,
    }
    n = params.cube_size
    maps = {
        "texture": texture_sampler_map(scene),
        "bump": bump_map(scene),
        "environment": cube_sampler_map(scene),
    }
    if maps["texture"] is None:
        maps["texture"] = _blank((params.texture_size, params.texture_size, 3))
    if maps["bump"] is None:
        maps["bump"] = np.zeros((params.bump_size, params.bump_size, 2), dtype=np.int8)
    if maps["environment"] is None:
        maps["environment"] = _blank((6, n, n, 3))
    if scene.lighting == "reflectance":
        dif, spec = reflectance_cubes(scene, n)
        maps["diffuse"], maps["specular"] = np.asarray(dif.faces), np.asarray(spec.faces)
    else:
        maps["diffuse"] = maps["specular"] = _blank((6, n, n, 3))
    bg = np.asarray(scene.background, dtype=np.int64).reshape(3)
    return FrameInputs(params=params, setup=fs, states=states, maps=maps,
                       background=int(bg[0] | (bg[1] << 8) | (bg[2] << 16)),
                       width=int(scene.width), height=int(scene.height),
                       stats=dict(fs.stats))


def _pick(frag: dict, names) -> dict:
    return {k: frag[k] for k in names}


#: Fragments per work item of the shading chain: small enough that a chunk's
#: intermediates stay in the caches, large enough that numpy's per-call cost is small.
CHUNK_FRAGMENTS = 1 << 15
#: The fields of a shaded fragment that the depth and frame-buffer unit takes.
FRAMEBUFFER_FIELDS = ("x", "y", "depth", "red", "green", "blue")


class _Frame:
    """The per-frame part of every stage model, done once: stage parameters, checked
    states, and the maps checked and laid out for lookups."""

    def __init__(self, fi: FrameInputs):
        self.sp = sp = fi.params.stage_params()
        st, mp = fi.states, fi.maps
        self.fi = fi
        self.modes = perspective_checked_state(st["perspective"])
        self.bump = bump_prepare(sp["bump"], st["bump"], mp["bump"])
        self.texture = texture_sampler_prepare(sp["texture"], st["texture"], mp["texture"])
        self.cubes = {role: cube_sampler_prepare(sp[role], st[role], mp[role])
                      for role in ("environment", "diffuse", "specular")}
        self.lighting = check_lighting_state(st["lighting"])
        self.fragment_formats = sp["perspective"].input_formats

    def check_fragments(self, frags: dict) -> dict:
        """The rasterizer's fragments as checked int64 arrays (perspective's inputs;
        fragments made with only some of their fields: those)."""
        return {k: fmt.check_codes(np.asarray(frags[k], dtype=np.int64), k)
                for k, fmt in self.fragment_formats.items() if k in frags}

    def shade(self, frags: dict, *, flags: bool = True) -> dict:
        """The chain of :func:`shade_fragments` on checked fragments. Every stage but
        the first sees only outputs of the stages before it, which are in their
        formats by construction, so the stages' own input checks are skipped (blend,
        the last, keeps them). ``flags=False``: without perspective's clamp flag,
        which no later stage reads."""
        sp, fi = self.sp, self.fi
        f = perspective_unchecked(sp["perspective"], frags, self.modes, flags=flags)
        f.update(bump_unchecked(sp["bump"], f, self.bump))
        f.update(reflect_unchecked(sp["reflect"], f))
        f.update(texture_sampler_unchecked(sp["texture"], f, self.texture))
        for role, prep in self.cubes.items():
            f.update(cube_sampler_unchecked(sp[role], f, prep))
        f.update(lighting_unchecked(sp["lighting"], f, self.lighting))
        f.update(blend_model(sp["blend"], f, fi.states["blend"]))
        return f


def shade_fragments(fi: FrameInputs, frags: dict) -> dict:
    """Rasterizer fragments -> the fields the depth and frame-buffer unit takes."""
    frame = _Frame(fi)
    return frame.shade(frame.check_fragments(frags))


def _ranges(n: int, chunk: int, workers: int) -> list[tuple[int, int]]:
    """[lo, hi) pieces of range(n): at most ``chunk`` long, equal, a multiple of
    ``workers`` of them (so that the threads finish together)."""
    parts = max(1, -(-n // chunk))
    if workers > 1:
        parts = -(-parts // workers) * workers
    size = max(1, -(-n // parts))
    return [(lo, min(lo + size, n)) for lo in range(0, n, size)]


class _Workers:
    """Ordered maps over ``[lo, hi)`` pieces, on ``count`` threads (none for 1)."""

    def __init__(self, count: int, chunk: int, pool=None):
        self.count, self.chunk, self.pool = count, chunk, pool

    def map(self, work, n: int):
        """work((lo, hi)) for the pieces of range(n) (:func:`_ranges`), in order."""
        pieces = _ranges(n, self.chunk, self.count)
        return map(work, pieces) if self.pool is None else self.pool.map(work, pieces)


def _shade_all(frame: _Frame, plan: dict, fbp, depth_buffer, color_buffer,
               workers: _Workers) -> int:
    """Every fragment rasterized and shaded (in chunks on the pool's threads), then
    depth-tested in fragment order, each chunk on the buffers the ones before it left:
    the same as the whole stream at once. Returns the number of fragments passed."""
    rp = frame.sp["rasterizer"]

    def work(r):
        frags, _ = rasterize_fragments(rp, plan, *r)
        f = frame.shade(frame.check_fragments(frags), flags=False)
        return {k: f[k] for k in FRAMEBUFFER_FIELDS}

    passed = 0
    for part in workers.map(work, plan["count"]):
        out = depth_framebuffer_model(fbp, part, depth_buffer, color_buffer)
        passed += int(np.count_nonzero(out["passed"]))
    return passed


def _shade_visible(frame: _Frame, plan: dict, fbp, depth_buffer, color_buffer,
                   workers: _Workers) -> int:
    """The same frame as :func:`_shade_all`, shading only the fragments whose colour
    the frame buffer keeps. The depth test needs x, y and depth alone, so it runs first
    (every fragment, in order) with each fragment's number as the colour word: the
    buffer then holds, per pixel, the number of the last fragment that passed there,
    whose colour is what the whole stream leaves. Those fragments are then made whole
    and shaded; each one's colour depends on it alone, so it is the colour the whole
    stream computes for it. Returns the number of fragments passed."""
    rp, pp = frame.sp["rasterizer"], frame.sp["perspective"]
    n = plan["count"]
    assert n <= 1 << 24  # fragment numbers as 24-bit words
    winner = np.full(fbp.pixels, -1, dtype=np.int64)

    def depth_work(r):
        frags, _ = rasterize_fragments(rp, plan, *r, planes=("q", "depth"), constants=False)
        frags = frame.check_fragments(frags)
        f = perspective_unchecked(pp, frags, frame.modes, flags=False, planes=("depth",))
        num = np.arange(*r)
        return {"x": f["x"], "y": f["y"], "depth": f["depth"],
                "red": num & 0xFF, "green": (num >> 8) & 0xFF, "blue": num >> 16}

    passed = 0
    for part in workers.map(depth_work, n):
        out = depth_framebuffer_model(fbp, part, depth_buffer, winner)
        passed += int(np.count_nonzero(out["passed"]))
    addr = np.flatnonzero(winner >= 0)
    num = winner[addr]
    order = np.argsort(num)  # fragment order: neighbours share rows and records
    num, addr = num[order], addr[order]

    def shade_work(r):
        frags, _ = rasterize_fragments(rp, plan, index=num[r[0]:r[1]])
        f = frame.shade(frame.check_fragments(frags), flags=False)
        return r, pack_rgb(f["red"], f["green"], f["blue"])

    for (lo, hi), words in workers.map(shade_work, num.size):
        color_buffer[addr[lo:hi]] = words
    return passed


def render_model(scene_or_inputs, params: PipelineParams | None = None, *,
                 workers: int | None = None, chunk: int = CHUNK_FRAGMENTS,
                 visible_only: bool = True):
    """(image (H, W, 3) uint8, statistics) of the frame, bit-exact with the hardware.

    ``workers``: threads for the rasterizer's fragments and the shading chain (default
    one per CPU; 1: none), ``chunk``: fragments per work item; ``visible_only``: shade
    only the fragments whose colour the frame buffer keeps (``_shade_visible``; False:
    every fragment, as the hardware does). None of them changes a bit of the result."""
    fi = (scene_or_inputs if isinstance(scene_or_inputs, FrameInputs)
          else frame_inputs(scene_or_inputs, params))
    sp = fi.params.stage_params()
    plan = rasterize_plan(sp["rasterizer"], fi.setup.records, fi.states["rasterizer"])
    fbp = sp["framebuffer"]
    depth0 = np.full(fbp.pixels, DEPTH.max_code, np.int64)
    color0 = np.full(fbp.pixels, fi.background, np.int64)
    passed = 0
    if plan["count"]:
        frame = _Frame(fi)
        shade = (_shade_visible if visible_only and plan["count"] <= 1 << 24
                 else _shade_all)
        workers = max(1, workers or os.cpu_count() or 1)
        if workers == 1:
            passed = shade(frame, plan, fbp, depth0, color0, _Workers(1, chunk))
        else:
            with ThreadPoolExecutor(workers) as pool:
                passed = shade(frame, plan, fbp, depth0, color0,
                               _Workers(workers, chunk, pool))
    image = color_image(fi, color0)
    stats = dict(fi.stats, fragments=plan["count"], passed=passed)
    return image, stats


def color_image(fi: FrameInputs, words) -> np.ndarray:
    """The visible (H, W, 3) part of a frame buffer of RGB888 words, row 0 at the top."""
    words = np.asarray(words, np.int64).reshape(1 << fi.params.y_bits, 1 << fi.params.x_bits)
    words = words[:fi.height, :fi.width]
    return np.stack([(words >> s) & 0xFF for s in (0, 8, 16)], axis=-1).astype(np.uint8)
