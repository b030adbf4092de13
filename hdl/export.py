"""Export every datapath unit as Verilog, one file per unit.

    python -m hdl.export [--out build/verilog] [--unit NAME ...]

Each file ``visaplus_<unit>.v`` holds one module of that name, with ports ``clk``, ``rst``
(synchronous, active high) and the flattened stream ports ``i__valid``, ``i__ready``,
``i__payload``, ``o__valid``, ``o__ready``, ``o__payload``; a payload is one vector
packed by its struct layout, first field at the least significant bit. Source
locations are left out, so the files hold no paths and are the same on every machine.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from amaranth.back import verilog

from tb.units import UNITS, component

__all__ = ["export_unit", "main", "module_name"]


def module_name(unit: str) -> str:
    return f"visaplus_{unit}"


def export_unit(unit: str, out_dir: Path, **params) -> Path:
    """Write ``out_dir/visaplus_<unit>.v`` for the unit built with ``params``; returns the path."""
    dut = component(unit, **params)
    text = verilog.convert(dut, name=module_name(unit), emit_src=False)
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / f"{module_name(unit)}.v"
    path.write_text(text)
    return path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m hdl.export", description=__doc__.split("\n")[1],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=Path("build/verilog"),
                    help="output directory (default: build/verilog)")
    ap.add_argument("--unit", action="append", choices=list(UNITS),
                    help="unit to export (repeatable; default: all)")
    args = ap.parse_args(argv)
    for unit in args.unit or list(UNITS):
        path = export_unit(unit, args.out)
        print(f"{unit:12s} -> {path} ({path.stat().st_size} bytes)", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
