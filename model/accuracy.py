"""Accuracy report of every datapath unit: the model's bits against float64.

    python -m model.accuracy [--out build/reports/accuracy.json] [--unit NAME ...] [--markdown]

For each unit: its formats, the inputs measured (exhaustive where the unit's input
space allows), maximum and mean error in output ulps and in absolute terms, and the
input where the maximum occurs, plus the unit's own figures (ROM bits, multipliers,
correctly rounded share, comparisons). The RTL equals the model bit for bit (see the
tests), so these are the hardware's figures too.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from model.output_paths import file_problem, write_atomic
from tb.units import UNITS, model_module

__all__ = ["collect", "main", "markdown_table"]

_COMMON = ("unit", "formats", "inputs", "domain", "max_err_ulp", "mean_err_ulp",
           "max_abs_err", "mean_abs_err", "worst_input")


def collect(units, progress=print) -> dict:
    reports = {}
    for unit in units:
        t0 = time.perf_counter()
        progress(f"measuring {unit} ...")
        reports[unit] = model_module(unit).accuracy()
        reports[unit]["seconds"] = round(time.perf_counter() - t0, 2)
    return reports


def _g(x) -> str:
    return f"{x:.3g}" if isinstance(x, float) else str(x)


def markdown_table(reports: dict) -> str:
    """The summary table, then one line per unit saying what was measured."""
    lines = ["| unit | inputs measured | max err (ulp) | mean err (ulp) | max abs err "
             "| mean abs err | worst input |",
             "|---|---|---|---|---|---|---|"]
    for unit, r in reports.items():
        worst = ", ".join(f"{k}={v}" for k, v in r["worst_input"].items())
        lines.append(f"| {unit} | {r['inputs']:,} | {_g(r['max_err_ulp'])} "
                     f"| {_g(r['mean_err_ulp'])} | {_g(r.get('max_abs_err', '-'))} "
                     f"| {_g(r.get('mean_abs_err', '-'))} | {worst} |")
    lines.append("")
    lines += [f"- {unit}: {r['domain']}." for unit, r in reports.items()]
    return "\n".join(lines)


def _extras(r: dict) -> list[str]:
    out = []
    for k, v in r.items():
        if k in _COMMON or k == "seconds":
            continue
        out.append(f"    {k}: {json.dumps(v) if isinstance(v, dict | list) else _g(v)}")
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m model.accuracy",
                                 description="Per-unit error of the bit-exact model against "
                                             "float64, written as JSON.")
    ap.add_argument("--out", type=Path, default=Path("build/reports/accuracy.json"),
                    help="JSON report path (default: build/reports/accuracy.json)")
    ap.add_argument("--unit", action="append", choices=list(UNITS),
                    help="unit to measure (repeatable; default: all)")
    ap.add_argument("--markdown", action="store_true",
                    help="print the summary as a Markdown table (as in the README)")
    args = ap.parse_args(argv)
    problem = file_problem(args.out)
    if problem:
        ap.error(f"argument --out: cannot write '{args.out}': {problem}")
    reports = collect(args.unit or list(UNITS), progress=lambda s: print(s, flush=True))
    print()
    print(markdown_table(reports))
    if not args.markdown:
        for unit, r in reports.items():
            print(f"\n{unit} ({r['seconds']} s):")
            print("    formats: " + ", ".join(f"{k} {v}" for k, v in r["formats"].items()))
            print("\n".join(_extras(r)))
    write_atomic({args.out: (json.dumps(reports, indent=2) + "\n").encode()})
    print(f"\nwrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
