"""The command-line tools (issue 6): ``--help`` works and names the options; a bad option,
a missing or broken scene file or an output path that cannot be written gives a non-zero
exit, an error line on stderr naming the option or the file, no traceback, and no output
file (nor a half-written one: an existing output is left as it was).

Every tool runs as a subprocess of the venv's Python, as a user runs it. Nothing slow
runs: renders use ``--backend model`` and tiny frames; the synthesis and formal tools
are only given options that must be refused before any tool or solver starts (the
synthesis runs also name an executable that does not exist, so that a missing check
shows up as the wrong error rather than as an hour of nextpnr).

tb/render.py prints exactly one line for every error; the other tools use argparse's
usage-then-error form for a malformed option, where the check is that the last line is
the one error line.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from PIL import Image

ROOT = Path(__file__).resolve().parent.parent

VENV_PY = ROOT / ".venv" / "bin" / "python"
PY = str(VENV_PY) if VENV_PY.exists() else sys.executable
TIMEOUT = 120

TINY = """[frame]
width = 8
height = 6
[camera]
eye = [0, 1, 3]
[[light]]
position = [1, 2, 2]
[material.m]
specular = 0.5
shininess = 10
[[object]]
type = "sphere"
material = "m"
rings = 3
segments = 6
"""


def run(module: str, *args, cwd: Path = ROOT) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONWARNINGS="error")
    return subprocess.run([PY, "-m", module, *map(str, args)], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=TIMEOUT)


def files_under(d: Path) -> set[str]:
    return {str(p.relative_to(d)) for p in d.rglob("*")}


def check_error(res: subprocess.CompletedProcess, *names: str, one_line: bool = True):
    """Non-zero exit; no traceback; stderr's last line is the only error line and it
    names every one of ``names``; with ``one_line`` nothing else is on stderr."""
    err = res.stderr
    assert res.returncode not in (0, None), (res.returncode, res.stdout, err)
    assert "Traceback" not in err, err
    lines = err.strip().splitlines()
    assert lines, f"nothing on stderr (stdout: {res.stdout!r})"
    if one_line:
        assert len(lines) == 1, err
    errors = [ln for ln in lines if "error" in ln.lower()]
    assert errors == [lines[-1]], err
    for name in names:
        assert name in lines[-1], f"{name!r} not named in: {lines[-1]}"


@pytest.fixture
def outdir(tmp_path) -> Path:
    d = tmp_path / "out"
    d.mkdir()
    return d


@pytest.fixture
def tiny(tmp_path) -> Path:
    p = tmp_path / "tiny.toml"
    p.write_text(TINY)
    return p


# ---------------------------------------------------------------------------------------
# --help

HELP = {
    "tb.render": ("--scene", "--backend", "--size", "--width", "--height", "--out", "--report",
                  "--no-reference", "verilator", "cocotb-verilator", "icarus", "amaranth", "model"),
    "model.accuracy": ("--out", "--unit", "--markdown"),
    "hdl.export": ("--out", "--unit"),
    "hdl.synth": ("--unit", "--seeds", "--speeds", "--freq", "--jobs", "--build", "--out",
                  "--yosys", "--nextpnr", "--list"),
    "tb.formal": ("names", "--long"),
    "tb.design_space": ("--unit", "--seeds", "--speed", "--freq", "--rtl-vectors", "--jobs",
                        "--build", "--out", "--yosys", "--nextpnr", "--list"),
    "tb.bench": ("--scene", "--size", "--slow-size", "--unit", "--vectors", "--only", "--out"),
    "tb.fast_frame": ("--scene", "--size", "--threads", "--build-root", "--max-cycles",
                      "--keep", "--no-check"),
}


@pytest.mark.parametrize("module", list(HELP))
def test_help(module):
    res = run(module, "--help")
    assert res.returncode == 0, res.stderr
    assert res.stderr == ""
    assert res.stdout.startswith("usage:")
    for option in HELP[module]:
        assert option in res.stdout, f"{module} --help does not mention {option}"


# ---------------------------------------------------------------------------------------
# tb.render


def render(outdir: Path, *args, scene=None):
    base = ["--backend", "model", "--no-reference", "--out", outdir / "frame.png",
            "--report", outdir / "frame.json"]
    if scene is not None:
        base += ["--scene", scene]
    return run("tb.render", *base, *args)


def test_render_tiny_frame(outdir, tiny):
    res = render(outdir, scene=tiny)
    assert res.returncode == 0, res.stderr
    assert files_under(outdir) == {"frame.png", "frame.json"}    # no temporary left
    with Image.open(outdir / "frame.png") as im:
        assert im.format == "PNG" and im.size == (8, 6)
    res = render(outdir, "--size", 4, scene=tiny)
    assert res.returncode == 0, res.stderr
    with Image.open(outdir / "frame.png") as im:
        assert im.size == (4, 4)
    res = render(outdir, "--size", 4, "--width", 5, scene=tiny)
    with Image.open(outdir / "frame.png") as im:
        assert im.size == (5, 4)


BAD_RENDER = {
    "backend": (["--backend", "rtl"], ["--backend", "'rtl'"]),
    "unknown_option": (["--frobnicate"], ["--frobnicate"]),
    "size_zero": (["--size", "0"], ["--size", "0"]),
    "size_negative": (["--size", "-1"], ["--size", "-1"]),
    "size_over": (["--size", "4097"], ["--size", "4097"]),
    "size_huge": (["--size", str(10 ** 12)], ["--size"]),
    "size_text": (["--size", "big"], ["--size", "'big'"]),
    "size_float": (["--size", "1.5"], ["--size", "'1.5'"]),
    "size_nan": (["--size", "nan"], ["--size"]),
    "size_missing_value": (["--size"], ["--size"]),
    "width_zero": (["--width", "0"], ["--width"]),
    "width_over": (["--width", "5000"], ["--width", "5000"]),
    "height_negative": (["--height", "-2"], ["--height", "-2"]),
    "height_over": (["--height", "4097"], ["--height"]),
    "out_not_png": (["--out", "{out}/frame.jpg"], ["--out", "frame.jpg"]),
}


@pytest.mark.parametrize("name", list(BAD_RENDER))
def test_render_bad_option(outdir, tiny, name):
    args, named = BAD_RENDER[name]
    res = render(outdir, *[a.format(out=outdir) for a in args], scene=tiny)
    check_error(res, *named)
    assert files_under(outdir) == set()


def test_render_scene_missing(outdir, tmp_path):
    missing = tmp_path / "nowhere" / "scene.toml"
    res = render(outdir, scene=missing)
    check_error(res, str(missing), "not found")
    assert files_under(outdir) == set()


def test_render_scene_is_a_directory(outdir, tmp_path):
    res = render(outdir, scene=tmp_path)
    check_error(res, str(tmp_path))
    assert files_under(outdir) == set()


@pytest.mark.parametrize("text, field", [
    (TINY.replace("[camera]", "[camera"), "TOML syntax error"),
    (TINY.replace("rings = 3", "rings = 1"), "object[0].rings"),
    (TINY.replace("width = 8", "width = 0"), "frame.width"),
    (TINY.replace("eye = [0, 1, 3]", "eye = [0, 1]"), "camera.eye"),
    (TINY.replace('material = "m"', 'material = "q"'), "object[0].material"),
    (TINY + '[texture.t]\nfile = "missing.png"\n', "texture.t.file"),
    (TINY[:TINY.index("[camera]")], "camera: missing"),            # truncated
    (TINY[:TINY.index("3]")], "TOML syntax error"),                 # truncated in a list
    ("\udcff".encode("utf-8", "surrogateescape") + TINY.encode(), "cannot read"),
])
def test_render_bad_scene(outdir, tmp_path, text, field):
    path = tmp_path / "bad.toml"
    path.write_bytes(text if isinstance(text, bytes) else text.encode())
    res = render(outdir, scene=path)
    check_error(res, str(path), field)
    assert files_under(outdir) == set()


def test_render_bad_png_map(outdir, tmp_path):
    (tmp_path / "map.png").write_bytes(b"\x89PNG\r\n\x1a\n" + b"\x00" * 40)
    path = tmp_path / "s.toml"
    path.write_text(TINY.replace("[material.m]", '[material.m]\ntexture = "t"')
                    + '[texture.t]\nfile = "map.png"\n')
    res = render(outdir, scene=path)
    check_error(res, str(path), "texture.t.file", str(tmp_path / "map.png"))
    assert files_under(outdir) == set()


@pytest.mark.parametrize("option", ["--out", "--report"])
@pytest.mark.parametrize("where", ["under_a_file", "a_directory"])
def test_render_unwritable_output(outdir, tmp_path, tiny, option, where):
    """Refused before the frame is rendered (root can write anywhere, so the paths are
    ones that nobody can write)."""
    blocker = tmp_path / "file"
    blocker.write_text("x")
    if where == "under_a_file":
        target = blocker / ("f.png" if option == "--out" else "f.json")
    else:
        target = outdir / ("d.png" if option == "--out" else "d.json")
        target.mkdir()
    res = render(outdir, option, target, scene=tiny)
    check_error(res, option, str(target))
    assert "setup:" not in res.stdout                  # nothing was rendered
    assert files_under(outdir) == ({target.name} if where == "a_directory" else set())
    assert blocker.read_text() == "x"


def test_render_out_and_report_the_same(outdir, tiny):
    res = run("tb.render", "--backend", "model", "--scene", tiny, "--out", outdir / "x.png",
              "--report", outdir / "x.png")
    check_error(res, "--out", "--report")
    assert files_under(outdir) == set()


def test_render_failure_keeps_old_outputs(outdir, tiny, tmp_path):
    """A run that fails leaves the files of the last good run as they were."""
    assert render(outdir, scene=tiny).returncode == 0
    before = {p: (outdir / p).read_bytes() for p in ("frame.png", "frame.json")}
    bad = tmp_path / "bad.toml"
    bad.write_text(TINY.replace("height = 6", "height = -6"))
    check_error(render(outdir, scene=bad), str(bad), "frame.height")
    assert {p: (outdir / p).read_bytes() for p in before} == before
    assert files_under(outdir) == set(before)


def test_write_atomic_all_or_nothing(tmp_path):
    """The tools' writer (model/output_paths.py, tb.render's outputs): when the second file
    cannot be written, the first is not written either, an existing one is untouched and
    no temporary file is left."""
    from model.output_paths import write_atomic as _write_atomic
    good = tmp_path / "a" / "frame.png"
    good.parent.mkdir()
    good.write_bytes(b"old")
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(OSError):
        _write_atomic({good: b"new", blocker / "r.json": b"{}"})
    assert good.read_bytes() == b"old"
    assert files_under(tmp_path) == {"a", "a/frame.png", "file"}
    _write_atomic({good: b"new", tmp_path / "b" / "r.json": b"{}"})
    assert good.read_bytes() == b"new" and (tmp_path / "b" / "r.json").read_bytes() == b"{}"
    assert files_under(tmp_path) == {"a", "a/frame.png", "b", "b/r.json", "file"}


# ---------------------------------------------------------------------------------------
# model.accuracy, hdl.export


def test_accuracy_bad_unit(outdir):
    res = run("model.accuracy", "--unit", "fpu", "--out", outdir / "a.json")
    check_error(res, "--unit", "'fpu'", one_line=False)
    assert files_under(outdir) == set()


@pytest.mark.parametrize("where", ["under_a_file", "a_directory"])
def test_accuracy_unwritable_out(outdir, tmp_path, where):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    target = blocker / "a.json" if where == "under_a_file" else outdir
    res = run("model.accuracy", "--unit", "arctan", "--out", target)
    check_error(res, "--out", str(target), one_line=False)
    assert files_under(outdir) == set()


def test_export_bad_unit(outdir):
    res = run("hdl.export", "--unit", "fpu", "--out", outdir)
    check_error(res, "--unit", "'fpu'", one_line=False)
    assert files_under(outdir) == set()


def test_export_out_is_a_file(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    res = run("hdl.export", "--unit", "arctan", "--out", blocker)
    check_error(res, "--out", str(blocker), one_line=False)
    assert blocker.read_text() == "x"


# ---------------------------------------------------------------------------------------
# hdl.synth (no tool may start: the executables named do not exist)

NO_TOOLS = ("--unit", "reciprocal", "--yosys", "/nonexistent/yosys", "--nextpnr",
            "/nonexistent/nextpnr")

BAD_SYNTH = {
    "jobs_zero": (["--jobs", "0"], ["--jobs"]),
    "jobs_negative": (["--jobs", "-3"], ["--jobs"]),
    "jobs_text": (["--jobs", "many"], ["--jobs", "'many'"]),
    "seeds_empty": (["--seeds", ""], ["--seeds"]),
    "seeds_text": (["--seeds", "1,x"], ["--seeds"]),
    "seeds_repeated": (["--seeds", "2,2"], ["--seeds"]),
    "speeds_out_of_range": (["--speeds", "6,9"], ["--speeds", "9"]),
    "speeds_zero": (["--speeds", "0"], ["--speeds"]),
    "unit": (["--unit", "fpu"], ["--unit", "'fpu'"]),
    "freq_text": (["--freq", "fast"], ["--freq", "'fast'"]),
    "freq_zero": (["--freq", "0"], ["--freq"]),
    "freq_negative": (["--freq", "-100"], ["--freq"]),
    "freq_nan": (["--freq", "nan"], ["--freq"]),
    "freq_inf": (["--freq", "inf"], ["--freq"]),
}


@pytest.mark.parametrize("name", list(BAD_SYNTH))
def test_synth_bad_option(tmp_path, name):
    args, named = BAD_SYNTH[name]
    build = tmp_path / "build"
    res = run("hdl.synth", *NO_TOOLS, "--build", build, "--out", tmp_path / "s.json", *args)
    check_error(res, *named, one_line=False)
    assert files_under(tmp_path) == set()


def test_synth_missing_tool(tmp_path):
    res = run("hdl.synth", *NO_TOOLS, "--build", tmp_path / "b", "--out", tmp_path / "s.json")
    check_error(res, "/nonexistent/yosys", one_line=False)
    assert files_under(tmp_path) == set()


def test_synth_unwritable_out(tmp_path):
    """The report path is checked before any tool is looked for."""
    blocker = tmp_path / "file"
    blocker.write_text("x")
    res = run("hdl.synth", *NO_TOOLS, "--build", tmp_path / "b", "--out", blocker / "s.json")
    check_error(res, "--out", str(blocker / "s.json"), one_line=False)
    assert files_under(tmp_path) == {"file"}


# ---------------------------------------------------------------------------------------
# tb.formal


def test_formal_unknown_check(tmp_path):
    res = run("tb.formal", "reciprocal.stream", "no.such_check", cwd=tmp_path)
    check_error(res, "no.such_check", one_line=False)
    assert "reciprocal.stream" not in res.stdout          # nothing ran
    assert files_under(tmp_path) == set()


def test_formal_bad_option(tmp_path):
    res = run("tb.formal", "--deep", cwd=tmp_path)
    check_error(res, "--deep", one_line=False)


def test_formal_unwritable_out(tmp_path):
    """The JSON path is checked before any check runs."""
    blocker = tmp_path / "file"
    blocker.write_text("x")
    res = run("tb.formal", "arctan.stall_rule", "--out", blocker / "f.json", cwd=tmp_path)
    check_error(res, "--out", str(blocker / "f.json"), one_line=False)
    assert "arctan.stall_rule" not in res.stdout


# ---------------------------------------------------------------------------------------
# tb.bench (only the model and the Amaranth unit run: no simulator is built)

BAD_BENCH = {
    "size_small": (["--size", "8"], ["--size", "8"]),
    "slow_size_big": (["--slow-size", "5000"], ["--slow-size", "5000"]),
    "unit": (["--unit", "fpu"], ["--unit", "'fpu'"]),
    "vectors": (["--vectors", "0"], ["--vectors"]),
    "only": (["--only", "frame:vcs"], ["--only", "'frame:vcs'"]),
    "scene": (["--scene", "/nonexistent.toml"], ["--scene", "/nonexistent.toml"]),
}


@pytest.mark.parametrize("case", list(BAD_BENCH))
def test_bench_bad_option(outdir, case):
    args, names = BAD_BENCH[case]
    res = run("tb.bench", *args, "--out", outdir / "b.json")
    check_error(res, *names, one_line=False)
    assert files_under(outdir) == set()


def test_bench_unwritable_out(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    res = run("tb.bench", "--only", "frame:model", "--out", blocker / "b.json")
    check_error(res, "--out", str(blocker), one_line=False)


def test_bench_runs(outdir):
    """The model's frame and the unit on Amaranth's simulator, small: the report has the
    figures, and the unit's results were checked (run_cycle_check raises otherwise)."""
    out = outdir / "b.json"
    res = run("tb.bench", "--only", "frame:model", "--only", "unit:amaranth", "--size", "32",
              "--vectors", "200", "--out", out)
    assert res.returncode == 0, res.stderr
    report = json.loads(out.read_text())
    (u,) = report["unit"]["runs"]
    assert u["run"] == "amaranth" and u["vectors"] > 200 and u["clocks"] >= u["vectors"]
    (f,) = report["frame"]["runs"]
    assert f["run"] == "model" and f["pixels"] == 32 * 32 and f["equals_model"]
    assert f["pixels_per_second"] > 0
    assert "| amaranth |" in res.stdout and "| model | 32x32 |" in res.stdout
