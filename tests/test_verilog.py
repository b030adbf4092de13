"""Verilog export: one clean file per unit, no absolute paths, Verilator -Wall clean."""

import shutil
import subprocess
from pathlib import Path

import pytest

from hdl.export import export_unit, main, module_name
from tb.lint import waiver_args
from tb.units import UNITS

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def verilog_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("verilog")
    assert main(["--out", str(out)]) == 0
    return out


@pytest.mark.parametrize("unit", list(UNITS))
def test_export_has_no_paths(verilog_dir, unit):
    text = (verilog_dir / f"{module_name(unit)}.v").read_text()
    assert f"module {module_name(unit)}(" in text
    for needle in (str(ROOT), "/work/", "/home/", "/root/", "/tmp/", "site-packages", ".py:"):
        assert needle not in text


def test_export_is_reproducible(verilog_dir, tmp_path):
    again = export_unit("reciprocal", tmp_path)
    assert again.read_text() == (verilog_dir / again.name).read_text()


@pytest.mark.parametrize("unit", list(UNITS))
def test_verilator_lint(verilog_dir, unit):
    verilator = shutil.which("verilator")
    if verilator is None:
        pytest.fail("verilator is not on PATH: run the tests through `make test`")
    path = verilog_dir / f"{module_name(unit)}.v"
    proc = subprocess.run([verilator, "--lint-only", "-Wall", *waiver_args(),
                           "--top-module", module_name(unit), str(path)],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr


def test_lint_catches_a_real_warning(tmp_path):
    """The waivers are narrow: an undriven output still fails."""
    verilator = shutil.which("verilator")
    if verilator is None:
        pytest.fail("verilator is not on PATH: run the tests through `make test`")
    path = tmp_path / "bad.v"
    path.write_text("module bad(output [3:0] y);\nendmodule\n")
    proc = subprocess.run([verilator, "--lint-only", "-Wall", *waiver_args(), str(path)],
                          capture_output=True, text=True)
    assert proc.returncode != 0 and "UNDRIVEN" in proc.stderr
