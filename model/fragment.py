"""The fragment-stream wrapper of ``hdl/fragment.py``, on the models' dictionaries."""

from __future__ import annotations

__all__ = ["fragment_stage"]


def fragment_stage(model, fragment: dict, *, unit_inputs, inputs=None, outputs=None,
                   drop=()) -> dict:
    """Apply ``model(dict) -> dict`` to the fragment fields the unit reads.

    ``unit_inputs``: the unit's input field names; ``inputs``/``outputs`` map unit
    fields to fragment fields where the names differ, as in ``FragmentStage``.
    """
    inputs = dict(inputs or {})
    outputs = dict(outputs or {})
    result = model({f: fragment[inputs.get(f, f)] for f in unit_inputs})
    out = {k: v for k, v in fragment.items() if k not in set(drop)}
    for f, v in result.items():
        out[outputs.get(f, f)] = v
    return out
