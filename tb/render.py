"""Render a scene through the VISA+ hardware and write a PNG.

    python -m tb.render [--scene scenes/default.toml] [--backend verilator]
                        [--size 512 | --width W --height H] [--out build/render.png]

Back ends: ``verilator`` and ``icarus`` run the exported Verilog of the whole pipeline
(``hdl/visaplus.py``) under cocotb; ``amaranth`` runs the Amaranth design in its own
simulator (slow: small frames); ``model`` runs the bit-exact golden model only. Every
hardware frame is compared with the model's, pixel for pixel, and the model's with the
float64 reference renderer (PSNR, maximum error). The figures are printed and written
as JSON (``--report``).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
from PIL import Image

from model.maps import SceneError
from model.reference import image_error, render_reference, to_uint8
from model.render import color_image, frame_inputs, render_model
from model.scene_file import load_scene

__all__ = ["main", "render"]

BACKENDS = ("verilator", "icarus", "amaranth", "model")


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
        else:
            from tb.frame import run_cocotb
            res = run_cocotb(fi, backend, progress_every=256, log=log)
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


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tb.render", description=__doc__.split("\n")[0],
                                 epilog=__doc__.split("\n", 4)[-1],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scene", type=Path, default=Path("scenes/default.toml"),
                    help="scene file (TOML, see model/scene_file.py; default %(default)s)")
    ap.add_argument("--backend", choices=BACKENDS, default="verilator",
                    help="simulator or model (default %(default)s)")
    ap.add_argument("--size", type=int, help="square resolution, overrides the scene's")
    ap.add_argument("--width", type=int, help="resolution, overrides the scene's")
    ap.add_argument("--height", type=int, help="resolution, overrides the scene's")
    ap.add_argument("--out", type=Path, default=Path("build/render.png"),
                    help="PNG to write (default %(default)s)")
    ap.add_argument("--report", type=Path, default=Path("build/reports/render.json"),
                    help="JSON report (default %(default)s)")
    ap.add_argument("--no-reference", action="store_true",
                    help="skip the float64 reference comparison")
    args = ap.parse_args(argv)
    try:
        scene = load_scene(args.scene)
    except (SceneError, OSError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    for name, value in (("size", args.size), ("width", args.width), ("height", args.height)):
        if value is not None and not 1 <= value <= 4096:
            print(f"error: --{name} must be in [1, 4096], not {value}", file=sys.stderr)
            return 2
    if args.size:
        scene.width = scene.height = args.size
    scene.width = args.width or scene.width
    scene.height = args.height or scene.height
    try:
        image, report = render(scene, args.backend, reference=not args.no_reference,
                               log=lambda s: print(s, flush=True))
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    args.out.parent.mkdir(parents=True, exist_ok=True)
    tmp = args.out.with_suffix(".tmp.png")
    Image.fromarray(np.asarray(image)).save(tmp)
    tmp.replace(args.out)
    args.report.parent.mkdir(parents=True, exist_ok=True)
    args.report.write_text(json.dumps(report, indent=2, default=float) + "\n")
    print(f"wrote {args.out} and {args.report}")
    hw = report.get("hardware")
    return 1 if hw is not None and not hw["equals_model"] else 0


if __name__ == "__main__":
    sys.exit(main())
