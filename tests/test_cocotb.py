"""Exported Verilog of every unit, on Icarus and on Verilator, against the golden model."""

import json
import os
import shutil
from pathlib import Path

import pytest
from cocotb_tools.runner import get_runner

from hdl.export import export_unit, module_name
from tb.lint import waiver_args
from tb.units import UNITS

ROOT = Path(__file__).resolve().parent.parent
SIMULATORS = ["icarus", "verilator"]


def run_bench(sim: str, unit: str, *, params=None, vectors=5000, seed=1, exhaustive=False,
              tag="default") -> None:
    if shutil.which("iverilog" if sim == "icarus" else "verilator") is None:
        pytest.fail(f"{sim} is not on PATH: run the tests through `make test`")
    build = ROOT / "build" / "cocotb" / f"{unit}-{tag}-{sim}"
    src = export_unit(unit, build / "src", **(params or {}))
    runner = get_runner(sim)
    runner.build(sources=[src], hdl_toplevel=module_name(unit), build_dir=build,
                 timescale=("1ns", "1ps"), always=True,
                 build_args=waiver_args() if sim == "verilator" else [])
    runner.test(test_module="tb.cocotb_unit", hdl_toplevel=module_name(unit),
                hdl_toplevel_lang="verilog", build_dir=build, test_dir=build,
                extra_env={
                    "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]),
                    "VISAPLUS_UNIT": unit,
                    "VISAPLUS_PARAMS": json.dumps(params or {}),
                    "VISAPLUS_VECTORS": str(vectors),
                    "VISAPLUS_SEED": str(seed),
                    "VISAPLUS_EXHAUSTIVE": "1" if exhaustive else "0",
                })


@pytest.mark.parametrize("unit", list(UNITS))
@pytest.mark.parametrize("sim", SIMULATORS)
def test_unit_on_simulator(sim, unit):
    run_bench(sim, unit)


@pytest.mark.long
@pytest.mark.parametrize("unit", ["reciprocal", "arctan"])
def test_unit_exhaustive_on_verilator(unit):
    """Every input the unit's model calls exhaustive (all mantissas, all codes)."""
    run_bench("verilator", unit, exhaustive=True, tag="exhaustive")
