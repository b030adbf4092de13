"""Verilog export: one clean file per unit, no absolute paths, Verilator -Wall clean."""

import shutil
import subprocess
from pathlib import Path

import pytest
from amaranth.back import verilog
from amaranth.hdl import Module, Signal
from amaranth.lib import wiring
from amaranth.lib.wiring import Out

from hdl.export import export_design, export_unit, main, module_name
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


class _HeldMux(wiring.Component):
    """A multiplexer of registers that keep their initial values (as a state copy of
    a light never enabled): its ``always @*`` block has no input that ever changes."""

    y: Out(4)

    def elaborate(self, platform):
        m = Module()
        sel = Signal(2, init=2)
        regs = [Signal(4, init=v) for v in (1, 3, 5, 7)]
        m.d.sync += [sel.eq(sel), *(r.eq(r) for r in regs)]
        with m.Switch(sel):
            for k, r in enumerate(regs):
                with m.Case(k):
                    m.d.comb += self.y.eq(r)
        return m


_HELD_BENCH = """module bench;
  reg clk = 0, rst = 0;
  wire [3:0] y;
  top dut(.clk(clk), .rst(rst), .y(y));
  always #5 clk = ~clk;
  initial begin #42 $display("y=%b", y); $finish; end
endmodule
"""


@pytest.mark.parametrize("standard", ["2005", "2012"])
def test_exported_verilog_sets_combinational_outputs_at_time_0(tmp_path, standard):
    """Under Icarus -g2012 (cocotb's default) Yosys's own time-0 trigger of the
    ``always @*`` blocks wakes nobody and the multiplexer's output stays X (checked
    here on Yosys's text as it comes); the exported file sets it."""
    if shutil.which("iverilog") is None:
        pytest.fail("iverilog is not on PATH: install it (`make setup`)")

    def run(path):
        (tmp_path / "bench.v").write_text(_HELD_BENCH)
        exe = tmp_path / "sim"
        subprocess.run(["iverilog", f"-g{standard}", "-s", "bench", "-o", str(exe),
                        str(tmp_path / "bench.v"), str(path)], check=True)
        return subprocess.run(["vvp", "-n", str(exe)], capture_output=True, text=True,
                              check=True).stdout

    assert "y=0101" in run(export_design(_HeldMux(), "top", tmp_path / "top.v"))
    raw = tmp_path / "raw.v"
    raw.write_text(verilog.convert(_HeldMux(), name="top", emit_src=False))
    assert ("y=0101" if standard == "2005" else "y=xxxx") in run(raw)
