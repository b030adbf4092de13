"""The whole pipeline: frames from the hardware equal the golden model's, bit for bit."""

import shutil

import numpy as np
import pytest

from model.render import PipelineParams, color_image, frame_inputs, render_model
from model.scene import CubeMap
from model.scene_file import load_scene
from tb.frame import run_amaranth, run_cocotb


def small_scene(name: str, size: int = 16, **interpolation):
    """A scene file at a small resolution, its maps cut to 16 texels (8 per cube face)
    so that the design elaborates and simulates quickly."""
    sc = load_scene(f"scenes/{name}.toml")
    sc.width = sc.height = size
    sc.textures = {k: v[:: max(1, v.shape[0] // 16), :: max(1, v.shape[1] // 16)]
                   for k, v in sc.textures.items()}
    sc.bump_maps = {k: v[:: max(1, v.shape[0] // 16), :: max(1, v.shape[1] // 16)]
                    for k, v in sc.bump_maps.items()}
    sc.cube_maps = {k: CubeMap(np.asarray(c.faces)[:, :: max(1, c.faces.shape[1] // 8),
                                                   :: max(1, c.faces.shape[2] // 8)])
                    for k, c in sc.cube_maps.items()}
    sc.interpolation.update(interpolation)
    return sc


#: One parameter set for every small test frame, so that one simulator build serves all.
SMALL = PipelineParams(x_bits=4, y_bits=4, texture_size=16, bump_size=16, cube_size=8)

CASES = {
    "default": ("default", {}),                            # DirectPhong, bump, env, spot
    "reflectance": ("spheres", {}),                        # VISA reflectance cubes
    "linear": ("mirror", {"eye": "linear", "normal": "linear", "texcoord": "linear"}),
}


def check_frame(fi, res):
    want, stats = render_model(fi)
    got = color_image(fi, res["words"])
    assert res["fragments"] == stats["fragments"] > 50
    assert res["passed"] == stats["passed"]
    assert (got != want).any(axis=2).sum() == 0, "hardware frame differs from the model's"
    # the frame is not trivially uniform: it tests something
    assert len(np.unique(want.reshape(-1, 3), axis=0)) > 10


@pytest.mark.parametrize("case", list(CASES))
def test_frame_in_amaranth_simulator(case):
    name, modes = CASES[case]
    fi = frame_inputs(small_scene(name, **modes), SMALL)
    check_frame(fi, run_amaranth(fi))


@pytest.mark.parametrize("sim", ["verilator", "icarus"])
def test_frames_in_cocotb(sim, tmp_path):
    """Every mode on the exported Verilog; one build per simulator for all of them."""
    if shutil.which("iverilog" if sim == "icarus" else "verilator") is None:
        pytest.fail(f"{sim} is not on PATH: run the tests through `make test`")
    for name, modes in CASES.values():
        fi = frame_inputs(small_scene(name, **modes), SMALL)
        check_frame(fi, run_cocotb(fi, sim, build_root=tmp_path, log=lambda s: None))


@pytest.mark.long
@pytest.mark.parametrize("case", list(CASES))
def test_bigger_frame_on_verilator(case, tmp_path):
    name, modes = CASES[case]
    fi = frame_inputs(small_scene(name, size=96, **modes),
                      PipelineParams(x_bits=7, y_bits=7, texture_size=16, bump_size=16,
                                     cube_size=8))
    check_frame(fi, run_cocotb(fi, "verilator", build_root=tmp_path, log=lambda s: None))


def test_lighting_side_fifo_holds_every_fragment_in_the_stage():
    """The lighting stage's side FIFO must hold as many fragments as the stage can (one
    per register stage), or it would hold the input back; the retiming lengthens it."""
    from hdl.lighting import Lighting
    from hdl.visaplus import LIGHTING_FIFO_DEPTH
    one_channel = Lighting(light_channels=1)
    one_channel._MustUse__used = True  # built for its latency only, never elaborated
    assert LIGHTING_FIFO_DEPTH >= Lighting.latency == one_channel.latency
