"""The datapath units, by name: where each one's component and model live.

Layout convention: unit ``name`` is ``hdl/<name>.py`` (its component class below),
``model/<name>.py`` (``<name>_model``, ``random_inputs``, ``edge_inputs``,
``accuracy``, and the widths as ``<Name>Params``: ``cube_face`` -> ``CubeFaceParams``)
and ``tests/test_<name>.py``.
"""

from __future__ import annotations

import importlib
from types import ModuleType

__all__ = ["UNITS", "component", "model_fn", "model_module", "params_class", "unit_vectors"]

#: unit name -> component class in hdl/<name>.py
UNITS: dict[str, str] = {
    "reciprocal": "Reciprocal",
    "reflect": "ReflectedRay",
    "cube_face": "CubeFaceSelector",
    "arctan": "ArctanRom",
    "phong": "DirectPhong",
}


def _check(name: str) -> None:
    if name not in UNITS:
        raise ValueError(f"unknown unit {name!r}; the units are {', '.join(UNITS)}")


def component(name: str, **params):
    """A fresh component of unit ``name`` built with ``params`` (defaults otherwise)."""
    _check(name)
    return getattr(importlib.import_module(f"hdl.{name}"), UNITS[name])(**params)


def model_module(name: str) -> ModuleType:
    _check(name)
    return importlib.import_module(f"model.{name}")


def model_fn(name: str):
    """The bit-exact model ``<name>_model(params, inputs) -> outputs``."""
    return getattr(model_module(name), f"{name}_model")


def params_class(name: str) -> type:
    """The dataclass of unit ``name``'s widths in its model (``model.reciprocal.
    ReciprocalParams``, ...): the one that validates them, and that the component builds."""
    camel = "".join(part.capitalize() for part in name.split("_"))
    return getattr(model_module(name), f"{camel}Params")


def unit_vectors(name: str, params, n: int, seed: int, exhaustive: bool = False) -> dict:
    """The benches' input vectors of unit ``name``: its model's documented edge vectors,
    then ``n`` random ones (``numpy.random.default_rng(seed)``); with ``exhaustive``,
    the model's ``exhaustive_inputs`` instead."""
    import numpy as np
    mod = model_module(name)
    if exhaustive:
        return mod.exhaustive_inputs(params)
    edges = mod.edge_inputs(params)
    rand = mod.random_inputs(params, np.random.default_rng(seed), n)
    return {k: np.concatenate([np.asarray(edges[k]), np.asarray(rand[k])]) for k in edges}
