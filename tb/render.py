"""Render a scene through the VISA+ hardware and write a PNG.

    python -m tb.render [--scene scenes/default.toml] [--backend verilator]
                        [--size 512 | --width W --height H] [--out build/render.png]

Back ends: ``verilator`` (the default) runs the exported Verilog of the whole pipeline
(``hdl/visaplus.py``) in the Verilator C++ harness of ``tb/fast_frame.py`` (no Python
per clock); ``cocotb-verilator`` and ``icarus`` run the same Verilog under the cocotb
bench ``tb/cocotb_frame.py`` (the same port protocol, slower); ``amaranth`` runs the
Amaranth design in its own simulator (slow: small frames); ``model`` runs the bit-exact
golden model only. The first Verilator run of a design exports and compiles it (minutes);
the build is cached under ``build/sim`` by a hash of the sources. Every
hardware frame is compared with the model's, pixel for pixel, and the model's with the
float64 reference renderer (PSNR, maximum error). The figures are printed and written
as JSON (``--report``).
"""

from __future__ import annotations

import argparse
import io
import json
import sys
import time
from pathlib import Path

import numpy as np
from PIL import Image

from model.maps import SceneError
from model.output_paths import file_problem, write_atomic
from model.reference import image_error, render_reference, to_uint8
from model.render import color_image, frame_inputs, render_model
from model.scene_file import MAX_FRAME, load_scene

__all__ = ["main", "render"]

BACKENDS = ("verilator", "cocotb-verilator", "icarus", "amaranth", "model")
#: largest --size, --width, --height (the scene files' limit, model/scene_file.py)
MAX_RESOLUTION = MAX_FRAME


def render(scene, backend: str, *, reference: bool = True, log=print) -> tuple:
    """(image, report) of one frame on ``backend``."""
    t0 = time.perf_counter()
    fi = frame_inputs(scene)
    log(f"setup: {fi.stats.get('records', 0)} triangle records, "
        f"{scene.width}x{scene.height} pixels ({time.perf_counter() - t0:.1f} s)")
    t1 = time.perf_counter()
    model_img, model_stats = render_model(fi)
    log(f"model: {model_stats['fragments']} fragments, {model_stats['passed']} passed the "
        f"depth test ({time.perf_counter() - t1:.1f} s)")
    report = {"scene": scene.source, "backend": backend, "width": scene.width,
              "height": scene.height, "setup": fi.stats,
              "params": fi.params.__dict__, "model": model_stats}
    image = model_img
    if backend != "model":
        if backend == "amaranth":
            from tb.frame import run_amaranth
            res = run_amaranth(fi)
        elif backend == "verilator":
            from tb.fast_frame import run_verilator_cpp
            res = run_verilator_cpp(fi, log=log)
        else:
            from tb.frame import run_cocotb
            res = run_cocotb(fi, backend.removeprefix("cocotb-"), progress_every=256, log=log)
        image = color_image(fi, res["words"])
        clocks = res["render_clocks"]
        differ = int((image != model_img).any(axis=2).sum())
        report["hardware"] = {
            "clocks": clocks,
            "clocks_per_pixel": clocks / (scene.width * scene.height),
            "clocks_per_fragment": clocks / max(res["fragments"], 1),
            "fragments": res["fragments"], "passed": res["passed"],
            "load_clocks": res.get("load_clocks", 0),
            "seconds": res["seconds"],
            "simulator": {"verilator": "Verilator C++ harness (tb/fast_frame.py)",
                          "cocotb-verilator": "cocotb on Verilator", "icarus": "cocotb on Icarus",
                          "amaranth": "Amaranth simulator"}[backend],
            "equals_model": differ == 0 and res["fragments"] == model_stats["fragments"],
            "pixels_differing_from_model": differ,
        }
        h = report["hardware"]
        log(f"{backend}: {clocks} clocks for the frame, {h['clocks_per_pixel']:.3f} per pixel, "
            f"{h['clocks_per_fragment']:.3f} per fragment ({res['seconds']:.1f} s)")
        log("frame equals the model's, bit for bit" if h["equals_model"] else
            f"FRAME DIFFERS from the model's in {differ} pixels")
    if reference:
        t2 = time.perf_counter()
        ref = render_reference(scene)
        ref8 = to_uint8(ref[0] if isinstance(ref, tuple) else ref)
        err = image_error(model_img, ref8)
        report["against_float64"] = err
        log(f"float64 reference: PSNR {err['psnr_db']:.2f} dB, max error {err['max_abs']}, "
            f"{err['differing_pixels']} pixels differ, {err['pixels_over_4']} by more than 4 "
            f"steps, {err['pixels_over_16']} by more than 16 ({time.perf_counter() - t2:.1f} s)")
    return image, report


class _Parser(argparse.ArgumentParser):
    """argparse, but a bad option is one line on stderr (exit 2), not the usage too."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see --help)\n")


def _resolution(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if not 1 <= value <= MAX_RESOLUTION:
        raise argparse.ArgumentTypeError(f"expected an integer in [1, {MAX_RESOLUTION}], "
                                         f"got {value}")
    return value


def main(argv=None) -> int:
    ap = _Parser(prog="python -m tb.render", description=__doc__.split("\n")[0],
                 epilog=__doc__.split("\n", 4)[-1],
                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scene", type=Path, default=Path("scenes/default.toml"),
                    help="scene file (TOML, see model/scene_file.py; default %(default)s)")
    ap.add_argument("--backend", choices=BACKENDS, default="verilator",
                    help="simulator or model (default %(default)s)")
    ap.add_argument("--size", type=_resolution, metavar="N",
                    help=f"square resolution in [1, {MAX_RESOLUTION}], overrides the scene's")
    ap.add_argument("--width", type=_resolution, metavar="W",
                    help=f"width in [1, {MAX_RESOLUTION}], overrides the scene's (and --size)")
    ap.add_argument("--height", type=_resolution, metavar="H",
                    help=f"height in [1, {MAX_RESOLUTION}], overrides the scene's (and --size)")
    ap.add_argument("--out", type=Path, default=Path("build/render.png"),
                    help="PNG to write (default %(default)s)")
    ap.add_argument("--report", type=Path, default=Path("build/reports/render.json"),
                    help="JSON report (default %(default)s)")
    ap.add_argument("--no-reference", action="store_true",
                    help="skip the float64 reference comparison")
    args = ap.parse_args(argv)
    if args.out.suffix.lower() != ".png":
        ap.error(f"argument --out: expected a file name ending in .png, got '{args.out}'")
    for option, path in (("--out", args.out), ("--report", args.report)):
        problem = file_problem(path)
        if problem:
            ap.error(f"argument {option}: cannot write '{path}': {problem}")
    if args.out.resolve() == args.report.resolve():
        ap.error("arguments --out and --report: the same file")
    try:
        scene = load_scene(args.scene)
    except SceneError as e:
        print(f"{ap.prog}: error: {e}", file=sys.stderr)
        return 2
    if args.size:
        scene.width = scene.height = args.size
    scene.width = args.width or scene.width
    scene.height = args.height or scene.height
    try:
        image, report = render(scene, args.backend, reference=not args.no_reference,
                               log=lambda s: print(s, flush=True))
    except ValueError as e:
        msg = str(e).splitlines()[0] if str(e) else type(e).__name__
        if not msg.startswith(f"{scene.source}: "):
            msg = f"{scene.source}: {msg}"
        print(f"{ap.prog}: error: {msg}", file=sys.stderr)
        return 2
    except RuntimeError as e:  # the simulator's build or run failed (tb/fast_frame.py)
        msg = str(e).splitlines()[0] if str(e) else type(e).__name__
        print(f"{ap.prog}: error: the {args.backend} run failed: {msg}", file=sys.stderr)
        return 1
    png = io.BytesIO()
    Image.fromarray(np.asarray(image)).save(png, format="PNG")
    text = json.dumps(report, indent=2, default=float) + "\n"
    try:
        write_atomic({args.out: png.getvalue(), args.report: text.encode()})
    except OSError as e:
        print(f"{ap.prog}: error: cannot write the results: {e}", file=sys.stderr)
        return 2
    print(f"wrote {args.out} and {args.report}")
    hw = report.get("hardware")
    return 1 if hw is not None and not hw["equals_model"] else 0


if __name__ == "__main__":
    sys.exit(main())
