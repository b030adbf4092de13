"""Speed of the bit-exact frame model: ``python -m model.bench [scene.toml]``.

Renders a scene through :func:`model.render.render_model` (rasterizer, every shading
stage, depth and frame buffer; the host-side ``frame_inputs`` is done once, outside the
timing) ``--repeat`` times after ``--warmup`` untimed renders, and prints the best and
median wall time with pixels/s (frame pixels / best time) and fragments/s. ``--out``
also writes the figures as JSON. The load average is printed with them: the machine is
shared, and a busy one makes every figure slower.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

from model.render import CHUNK_FRAGMENTS, PipelineParams, frame_inputs, render_model
from model.scene_file import load_scene

__all__ = ["bench", "main"]


def bench(path: str, *, repeat: int = 3, warmup: int = 1, workers: int | None = None,
          chunk: int = CHUNK_FRAGMENTS, visible_only: bool = True) -> dict:
    """Timings of ``render_model`` on the scene file ``path`` (a JSON-serialisable dict)."""
    scene = load_scene(path)
    fi = frame_inputs(scene, PipelineParams.for_scene(scene))
    kw = {"workers": workers, "chunk": chunk, "visible_only": visible_only}
    for _ in range(warmup):
        render_model(fi, **kw)
    seconds = []
    for _ in range(repeat):
        t = time.perf_counter()
        _, stats = render_model(fi, **kw)
        seconds.append(time.perf_counter() - t)
    best = min(seconds)
    pixels = fi.width * fi.height
    return {
        "scene": path,
        "width": fi.width,
        "height": fi.height,
        "pixels": pixels,
        "fragments": stats["fragments"],
        "workers": workers or os.cpu_count() or 1,
        "chunk": chunk,
        "visible_only": visible_only,
        "repeat": repeat,
        "seconds": seconds,
        "best_seconds": best,
        "median_seconds": float(np.median(seconds)),
        "pixels_per_second": pixels / best,
        "fragments_per_second": stats["fragments"] / best,
        "load_average": list(os.getloadavg()),
        "cpu_count": os.cpu_count(),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m model.bench", description=__doc__.split("\n")[0])
    ap.add_argument("scene", nargs="?", default="scenes/default.toml",
                    help="scene file (default: scenes/default.toml)")
    ap.add_argument("-n", "--repeat", type=int, default=3, help="timed renders (default 3)")
    ap.add_argument("--warmup", type=int, default=1, help="untimed renders first (default 1)")
    ap.add_argument("-j", "--workers", type=int, default=None,
                    help="shading threads (default: one per CPU)")
    ap.add_argument("--chunk", type=int, default=CHUNK_FRAGMENTS,
                    help=f"fragments per work item (default {CHUNK_FRAGMENTS})")
    ap.add_argument("--all-fragments", action="store_true",
                    help="shade every fragment (render_model(visible_only=False))")
    ap.add_argument("--out", help="also write the figures to this JSON file")
    args = ap.parse_args(argv)
    if args.repeat < 1 or args.warmup < 0 or args.chunk < 1 or (args.workers or 1) < 1:
        ap.error("--repeat, --chunk and --workers must be >= 1, --warmup >= 0")
    r = bench(args.scene, repeat=args.repeat, warmup=args.warmup, workers=args.workers,
              chunk=args.chunk, visible_only=not args.all_fragments)
    print(f"{r['scene']}: {r['width']}x{r['height']}, {r['fragments']} fragments, "
          f"{r['workers']} worker(s), chunk {r['chunk']}, "
          f"{'visible fragments' if r['visible_only'] else 'every fragment'} shaded")
    print(f"  seconds  best {r['best_seconds']:.3f}  median {r['median_seconds']:.3f}  "
          f"({', '.join(f'{s:.3f}' for s in r['seconds'])})")
    print(f"  pixels/s {r['pixels_per_second']:,.0f}  fragments/s "
          f"{r['fragments_per_second']:,.0f}")
    print(f"  load average {' '.join(f'{x:.2f}' for x in r['load_average'])} "
          f"on {r['cpu_count']} CPUs")
    if args.out:
        with open(args.out, "w") as fh:
            json.dump(r, fh, indent=1)
            fh.write("\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
