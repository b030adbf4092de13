import numpy as np
import pytest
from amaranth.hdl import signed, unsigned
from amaranth.lib import data

from tb.payload import fields_of, pack, pack_all, unpack

LAYOUT = data.StructLayout({"a": signed(5), "b": unsigned(3), "c": signed(70)})


def test_first_field_at_lsb_and_round_trip():
    assert [f[:3] for f in fields_of(LAYOUT)] == [("a", 0, 5), ("b", 5, 3), ("c", 8, 70)]
    values = {"a": np.array([-16, 15]), "b": np.array([7, 0]),
              "c": np.array([-(1 << 69), (1 << 69) - 1], dtype=object)}
    for k in range(2):
        word = pack(LAYOUT, values, k)
        assert unpack(LAYOUT, word) == {n: int(v[k]) for n, v in values.items()}
    assert pack(LAYOUT, {"a": [-1], "b": [0], "c": [0]}, 0) == 0b11111


def test_pack_refuses_values_that_do_not_fit():
    with pytest.raises(ValueError, match="field 'a' value 16 does not fit 5 bits"):
        pack(LAYOUT, {"a": [16], "b": [0], "c": [0]}, 0)


def test_nested_layouts_are_named_by_path():
    outer = data.StructLayout({"x": unsigned(2), "inner": LAYOUT})
    assert [f[:3] for f in fields_of(outer)][:2] == [("x", 0, 2), ("inner.a", 2, 5)]
    word = pack(outer, {"x": [3], "inner.a": [-1], "inner.b": [1], "inner.c": [0]}, 0)
    assert unpack(outer, word) == {"x": 3, "inner.a": -1, "inner.b": 1, "inner.c": 0}


def test_pack_all_equals_pack_per_element():
    rng = np.random.default_rng(3)
    n = 500
    values = {"a": rng.integers(-16, 16, n), "b": rng.integers(0, 8, n),
              "c": np.array([int(x) << 40 for x in rng.integers(-(1 << 29), 1 << 29, n)],
                            dtype=object)}
    values["a"][:2] = [-16, 15]
    assert pack_all(LAYOUT, values) == [pack(LAYOUT, values, k) for k in range(n)]


def test_pack_all_refuses_values_that_do_not_fit():
    with pytest.raises(ValueError, match=r"field 'b' value 8 \(element 1\) does not fit 3"):
        pack_all(LAYOUT, {"a": [0, 0], "b": [0, 8], "c": [0, 0]})
    with pytest.raises(ValueError, match="field 'c' value"):
        pack_all(LAYOUT, {"a": [0], "b": [0], "c": [1 << 69]})
