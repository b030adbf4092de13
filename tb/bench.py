"""Simulation speed: one unit and the default frame on every simulator, in one run.

    python -m tb.bench [--scene scenes/default.toml] [--size 512] [--slow-size 64]
                       [--unit reciprocal] [--vectors 20000] [--only NAME ...]
                       [--out build/reports/bench.json]

Workloads:

* unit: ``--vectors`` random vectors (after the documented edge vectors) through one
  datapath unit, with random stalls on both sides (valid and ready at 0.75, as the
  tests drive them), every result checked against the model: Amaranth's simulator
  (``tb/amaranth_sim.py``), cocotb on Icarus and on Verilator (``tb/cocotb_unit.py``).
  The C++ harness drives the whole pipeline only, so it has no unit row.
* frame: the scene (default scenes/default.toml) through the whole pipeline
  (``hdl/visaplus.py`` VisaPlusSim), every frame checked against the golden model bit
  for bit: the Verilator C++ harness (``tb/fast_frame.py``) at ``--size``; cocotb on
  Verilator, cocotb on Icarus and Amaranth's simulator at ``--slow-size`` (the same
  scene at a smaller resolution: a 512x512 frame takes minutes to hours on those);
  the bit-exact numpy model (``model/render.py``) at ``--size``.

Figures: clocks simulated and seconds of the render phase (first record to idle:
the same clocks on every simulator, since all run the same design), their ratio
(clocks/s), pixels per second over the render phase, and the frame time. A frame
rendered at ``--slow-size`` gets an estimated time at ``--size`` too: the C++
harness's clocks at ``--size`` divided by that simulator's clocks/s (marked
"estimated"). The first run of a design exports and compiles it (minutes, cached
under build/); those seconds are reported apart and are not in the rates.

The figures are printed as a table and written as JSON (``--out``). The machine's
load average is printed with them: on a shared machine every figure is slower.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

from model.output_paths import file_problem, write_atomic

__all__ = ["bench_frame", "bench_unit", "main"]

ROOT = Path(__file__).resolve().parent.parent
FRAME_RUNS = ("verilator-cpp", "cocotb-verilator", "cocotb-icarus", "amaranth", "model")
UNIT_RUNS = ("amaranth", "cocotb-icarus", "cocotb-verilator")


def bench_unit(unit: str, run: str, vectors: int, *, log=print) -> dict:
    """One unit on one simulator: vectors, clocks, seconds, clocks/s."""
    from tb.units import component, model_fn, unit_vectors
    if run == "amaranth":
        from tb.amaranth_sim import run_cycle_check
        dut = component(unit)
        inputs = unit_vectors(unit, dut.params, vectors, seed=1)
        expected = model_fn(unit)(dut.params, inputs)
        t0 = time.perf_counter()
        res = run_cycle_check(dut, inputs, expected, seed=1)
        seconds = time.perf_counter() - t0
        out = {"vectors": len(next(iter(inputs.values()))), "clocks": res.cycles,
               "seconds": seconds, "build_seconds": 0.0}
    else:
        from cocotb_tools.runner import get_runner

        from hdl.export import export_unit, module_name
        from tb.fast_frame import _design_sources_digest
        from tb.lint import waiver_args
        sim = run.removeprefix("cocotb-")
        build = ROOT / "build" / "bench" / f"{unit}-{sim}-{_design_sources_digest(unit)}"
        runner = get_runner(sim)
        t0 = time.perf_counter()
        if not (build / "built").exists():
            log(f"  building {unit} for {sim} in {build} ...")
            src = export_unit(unit, build / "src")
            runner.build(sources=[src], hdl_toplevel=module_name(unit), build_dir=build,
                         timescale=("1ns", "1ps"), always=True,
                         build_args=waiver_args() if sim == "verilator" else [])
            (build / "built").write_text("")
        build_seconds = time.perf_counter() - t0
        result = build / "bench.json"
        result.unlink(missing_ok=True)
        runner.test(test_module="tb.cocotb_unit", hdl_toplevel=module_name(unit),
                    hdl_toplevel_lang="verilog", build_dir=build, test_dir=build,
                    extra_env={"PYTHONPATH": os.pathsep.join([str(ROOT),
                                                              os.environ.get("PYTHONPATH", "")]),
                               "VISAPLUS_UNIT": unit, "VISAPLUS_VECTORS": str(vectors),
                               "VISAPLUS_SEED": "1", "VISAPLUS_RESULT": str(result)})
        if not result.exists():
            raise RuntimeError(f"the {run} bench of {unit} failed; see its log in {build}")
        out = dict(json.loads(result.read_text()), build_seconds=build_seconds)
    out.update(run=run, unit=unit, clocks_per_second=out["clocks"] / out["seconds"],
               vectors_per_second=out["vectors"] / out["seconds"], checked=True)
    return out


def bench_frame(scene_path: Path, run: str, size: int, *, log=print) -> dict:
    """One frame on one simulator (or the model): clocks, seconds, rates, and whether it
    equals the golden model's frame."""
    from model.render import color_image, frame_inputs, render_model
    from model.scene_file import load_scene
    scene = load_scene(scene_path)
    scene.width = scene.height = size
    fi = frame_inputs(scene)
    t0 = time.perf_counter()
    want, stats = render_model(fi)
    model_seconds = time.perf_counter() - t0
    pixels = size * size
    out = {"run": run, "width": size, "height": size, "pixels": pixels,
           "fragments": stats["fragments"]}
    if run == "model":
        # best of three: the model is fast enough that one render is noisy
        times = [model_seconds]
        for _ in range(2):
            t0 = time.perf_counter()
            render_model(fi)
            times.append(time.perf_counter() - t0)
        out.update(seconds=min(times), seconds_render=min(times), clocks=None,
                   build_seconds=0.0, equals_model=True)
    else:
        if run == "verilator-cpp":
            from tb.fast_frame import run_verilator_cpp
            res = run_verilator_cpp(fi, log=lambda s: None)
        elif run == "amaranth":
            from tb.frame import run_amaranth
            res = run_amaranth(fi)
            res["build_seconds"] = 0.0
        else:
            from tb.frame import run_cocotb
            res = run_cocotb(fi, run.removeprefix("cocotb-"), log=log)
        got = color_image(fi, res["words"])
        out.update(clocks=res["render_clocks"], seconds=res["seconds"],
                   seconds_render=res.get("seconds_render"),
                   build_seconds=res.get("build_seconds", 0.0),
                   equals_model=bool(np.array_equal(got, want)
                                     and res["fragments"] == stats["fragments"]))
    busy = out["seconds_render"] or out["seconds"]
    out["pixels_per_second"] = pixels / busy
    out["clocks_per_second"] = out["clocks"] / busy if out["clocks"] else None
    return out


def _fmt(v, spec=",.0f") -> str:
    return "-" if v is None else format(v, spec)


def table(report: dict) -> str:
    lines = []
    if report.get("unit"):
        u = report["unit"]
        lines += [f"unit {u['name']}: {u['vectors']} vectors, random stalls both sides",
                  "", "| simulator | clocks | seconds | clocks/s | vectors/s | build s |",
                  "|---|---|---|---|---|---|"]
        for r in u["runs"]:
            lines.append(f"| {r['run']} | {r['clocks']:,} | {r['seconds']:.2f} | "
                         f"{_fmt(r['clocks_per_second'])} | {_fmt(r['vectors_per_second'])} | "
                         f"{r['build_seconds']:.0f} |")
        lines.append("")
    if report.get("frame"):
        f = report["frame"]
        lines += [f"frame {f['scene']}, render phase (first record to idle); every frame "
                  "checked against the golden model", "",
                  "| simulator | size | clocks | render s | clocks/s | pixels/s | "
                  f"frame time at {f['size']}x{f['size']} | equals model | build s |",
                  "|---|---|---|---|---|---|---|---|---|"]
        for r in f["runs"]:
            est = r.get("frame_seconds_at_size")
            when = (f"{est:,.1f} s (estimated)" if r.get("estimated") else
                    f"{est:,.2f} s" if est is not None else "-")
            lines.append(f"| {r['run']} | {r['width']}x{r['height']} | {_fmt(r['clocks'])} | "
                         f"{_fmt(r['seconds_render'] or r['seconds'], '.2f')} | "
                         f"{_fmt(r['clocks_per_second'])} | {_fmt(r['pixels_per_second'])} | "
                         f"{when} | {'yes' if r['equals_model'] else 'NO'} | "
                         f"{r['build_seconds']:.0f} |")
    return "\n".join(lines)


def run(scene: Path, size: int, slow_size: int, unit: str, vectors: int, only, *,
        log=print) -> dict:
    report: dict = {"load_average_before": list(os.getloadavg()), "cpus": os.cpu_count()}
    unit_runs = [r for r in UNIT_RUNS if not only or f"unit:{r}" in only]
    if unit_runs:
        runs = []
        for r in unit_runs:
            log(f"unit {unit} on {r} ...")
            runs.append(bench_unit(unit, r, vectors, log=log))
            log(f"  {runs[-1]['clocks']:,} clocks in {runs[-1]['seconds']:.2f} s")
        report["unit"] = {"name": unit, "vectors": runs[0]["vectors"], "runs": runs}
    frame_runs = [r for r in FRAME_RUNS if not only or f"frame:{r}" in only]
    if frame_runs:
        runs = []
        for r in frame_runs:
            s = slow_size if r in ("cocotb-verilator", "cocotb-icarus", "amaranth") else size
            log(f"frame {scene} {s}x{s} on {r} ...")
            runs.append(bench_frame(scene, r, s, log=log))
            log(f"  {_fmt(runs[-1]['clocks'])} clocks, {runs[-1]['seconds']:.2f} s, "
                + ("equals the model" if runs[-1]["equals_model"] else "DIFFERS FROM THE MODEL"))
        full = next((r for r in runs if r["run"] == "verilator-cpp"), None)
        for r in runs:
            if r["width"] == size:
                r["frame_seconds_at_size"] = r["seconds_render"] or r["seconds"]
            elif full is not None and r["clocks_per_second"]:
                r["frame_seconds_at_size"] = full["clocks"] / r["clocks_per_second"]
                r["estimated"] = True
        report["frame"] = {"scene": str(scene), "size": size, "slow_size": slow_size,
                           "runs": runs}
    report["load_average_after"] = list(os.getloadavg())
    return report


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tb.bench", description=__doc__.split("\n")[0],
                                 epilog=__doc__.split("\n", 5)[-1],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scene", type=Path, default=Path("scenes/default.toml"),
                    help="scene of the frame workload (default %(default)s)")
    ap.add_argument("--size", type=int, default=512,
                    help="frame size for the C++ harness and the model (default %(default)s)")
    ap.add_argument("--slow-size", type=int, default=64,
                    help="frame size for cocotb and Amaranth (default %(default)s)")
    ap.add_argument("--unit", default="reciprocal", help="unit of the unit workload "
                    "(default %(default)s)")
    ap.add_argument("--vectors", type=int, default=20000,
                    help="random vectors of the unit workload (default %(default)s)")
    ap.add_argument("--only", action="append", metavar="WORKLOAD:RUN",
                    choices=[f"unit:{r}" for r in UNIT_RUNS] + [f"frame:{r}" for r in FRAME_RUNS],
                    help="run only these (repeatable): " + ", ".join(
                        [f"unit:{r}" for r in UNIT_RUNS] + [f"frame:{r}" for r in FRAME_RUNS]))
    ap.add_argument("--out", type=Path, default=Path("build/reports/bench.json"),
                    help="JSON report (default %(default)s)")
    args = ap.parse_args(argv)
    from model.scene_file import MAX_FRAME
    from tb.units import UNITS
    for name in ("size", "slow_size"):
        if not 16 <= getattr(args, name) <= MAX_FRAME:
            ap.error(f"argument --{name.replace('_', '-')}: expected an integer in "
                     f"[16, {MAX_FRAME}], got {getattr(args, name)}")
    if args.unit not in UNITS:
        ap.error(f"argument --unit: expected one of {', '.join(UNITS)}, got {args.unit!r}")
    if not 1 <= args.vectors <= 10_000_000:
        ap.error(f"argument --vectors: expected an integer in [1, 10000000], got {args.vectors}")
    if not args.scene.is_file():
        ap.error(f"argument --scene: no such file: '{args.scene}'")
    problem = file_problem(args.out)
    if problem:
        ap.error(f"argument --out: cannot write '{args.out}': {problem}")
    report = run(args.scene, args.size, args.slow_size, args.unit, args.vectors, args.only,
                 log=lambda s: print(s, flush=True))
    print()
    print(table(report))
    la = report["load_average_after"]
    print(f"\nload average {la[0]:.2f} {la[1]:.2f} {la[2]:.2f} on {report['cpus']} CPUs")
    write_atomic({args.out: (json.dumps(report, indent=2) + "\n").encode()})
    print(f"wrote {args.out}")
    ok = all(r["equals_model"] for r in report.get("frame", {}).get("runs", []))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
