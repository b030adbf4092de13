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
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from model.blend import BlendParams, blend_model
from model.bump import BumpParams, bump_map, bump_model, bump_state
from model.cube_sampler import (
    CubeSamplerParams,
    cube_sampler_map,
    cube_sampler_model,
    cube_sampler_state,
)
from model.depth_framebuffer import DepthFramebufferParams, depth_framebuffer_model
from model.formats import DEPTH
from model.lighting import LightingParams, lighting_model, lighting_state
from model.maps import reflectance_cubes
from model.perspective import PerspectiveParams, perspective_model, perspective_state
from model.rasterizer import RasterizerParams, rasterizer_model
from model.reflect import ReflectParams, reflect_model
from model.setup import FrameSetup, setup_frame
from model.texture_sampler import (
    TextureSamplerParams,
    texture_sampler_map,
    texture_sampler_model,
    texture_sampler_state,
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


def shade_fragments(fi: FrameInputs, frags: dict) -> dict:
    """Rasterizer fragments -> the fields the depth and frame-buffer unit takes."""
    sp, st, mp = fi.params.stage_params(), fi.states, fi.maps
    f = perspective_model(sp["perspective"], frags, st["perspective"])
    f.update(bump_model(sp["bump"], f, st["bump"], mp["bump"]))
    f.update(reflect_model(sp["reflect"], _pick(f, ("nx", "ny", "nz", "ex", "ey", "ez"))))
    f.update(texture_sampler_model(sp["texture"], f, st["texture"], mp["texture"]))
    for role in ("environment", "diffuse", "specular"):
        f.update(cube_sampler_model(sp[role], f, st[role], mp[role]))
    f.update(lighting_model(sp["lighting"], f, st["lighting"]))
    f.update(blend_model(sp["blend"], f, st["blend"]))
    return f


def render_model(scene_or_inputs, params: PipelineParams | None = None):
    """(image (H, W, 3) uint8, statistics) of the frame, bit-exact with the hardware."""
    fi = (scene_or_inputs if isinstance(scene_or_inputs, FrameInputs)
          else frame_inputs(scene_or_inputs, params))
    sp = fi.params.stage_params()
    frags = rasterizer_model(sp["rasterizer"], fi.setup.records, fi.states["rasterizer"])
    shaded = shade_fragments(fi, frags) if frags["x"].size else frags
    fbp = sp["framebuffer"]
    depth0 = np.full(fbp.pixels, DEPTH.max_code, np.int64)
    color0 = np.full(fbp.pixels, fi.background, np.int64)
    if frags["x"].size:
        out = depth_framebuffer_model(fbp, _pick(shaded, ("x", "y", "depth", "red", "green",
                                                          "blue")), depth0, color0)
        passed = int(out["passed"].sum())
        color = out["color_buffer"]
    else:
        passed, color = 0, color0
    image = color_image(fi, color)
    stats = dict(fi.stats, fragments=int(frags["x"].size), passed=passed)
    return image, stats


def color_image(fi: FrameInputs, words) -> np.ndarray:
    """The visible (H, W, 3) part of a frame buffer of RGB888 words, row 0 at the top."""
    words = np.asarray(words, np.int64).reshape(1 << fi.params.y_bits, 1 << fi.params.x_bits)
    words = words[:fi.height, :fi.width]
    return np.stack([(words >> s) & 0xFF for s in (0, 8, 16)], axis=-1).astype(np.uint8)
