"""Depth test and frame-buffer writes: golden model.

Contract (shared with ``hdl/depth_framebuffer.py``)
---------------------------------------------------
Fragments arrive in order with ``x``, ``y`` (PIXEL), ``depth`` (DEPTH, UQ0.24) and the
blended colour ``red``, ``green``, ``blue`` (8 bits). The buffers are addressed
``addr = y * 2**x_bits + x`` (a power-of-two stride, so the address is the bit
concatenation {y, x}); the depth buffer holds one DEPTH word per pixel, the frame
buffer one RGB888 word (red in the low byte).

A fragment passes when ``depth < stored depth`` (OpenGL's GL_LESS; an equal depth
does not overwrite, so of two coplanar fragments the first drawn stays). A passing
fragment writes its depth and colour. Clearing (the simulation top's job) sets every
depth word to all ones, the far plane, which no fragment can be behind.

The unit reports every fragment on its output with ``passed``; the buffers are the
memories behind its ports.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from model.formats import DEPTH, PIXEL, check_width

__all__ = [
    "DepthFramebufferParams",
    "depth_framebuffer_model",
    "edge_inputs",
    "pack_rgb",
    "random_inputs",
]


@dataclass(frozen=True)
class DepthFramebufferParams:
    """x_bits, y_bits: address bits of the buffers (each in [1, PIXEL.width])."""

    x_bits: int = 9
    y_bits: int = 9

    def __post_init__(self):
        check_width("x_bits", self.x_bits, lo=1, hi=PIXEL.width)
        check_width("y_bits", self.y_bits, lo=1, hi=PIXEL.width)

    @property
    def addr_bits(self) -> int:
        return self.x_bits + self.y_bits

    @property
    def pixels(self) -> int:
        return 1 << self.addr_bits


def pack_rgb(red, green, blue) -> np.ndarray:
    return (np.asarray(red, np.int64) | (np.asarray(green, np.int64) << 8)
            | (np.asarray(blue, np.int64) << 16))


def depth_framebuffer_model(p: DepthFramebufferParams, inputs: dict, depth_buffer=None,
                            color_buffer=None) -> dict:
    """Outputs per fragment (the inputs plus ``passed``), and the buffers after them.

    ``depth_buffer``/``color_buffer``: int64 arrays of ``p.pixels`` words (default: cleared
    depth, black colour); they are updated in place and returned under "depth_buffer" and
    "color_buffer".
    """
    x = np.asarray(inputs["x"], np.int64)
    y = np.asarray(inputs["y"], np.int64)
    depth = DEPTH.check_codes(np.asarray(inputs["depth"], np.int64), "depth")
    if x.size and (x.min() < 0 or y.min() < 0 or x.max() >= 1 << p.x_bits
                   or y.max() >= 1 << p.y_bits):
        raise ValueError(f"fragment outside the {1 << p.x_bits}x{1 << p.y_bits} buffers")
    if depth_buffer is None:
        depth_buffer = np.full(p.pixels, DEPTH.max_code, np.int64)
    if color_buffer is None:
        color_buffer = np.zeros(p.pixels, np.int64)
    addr = (y << p.x_bits) | x
    n = addr.size
    passed = np.zeros(n, np.int64)
    if n:
        # Running minimum of the depth at each address, in arrival order: sort by
        # (address, order) (a stable sort by address); offsetting each address group by
        # a decreasing multiple of 2**25 restarts a global cumulative minimum at every
        # group: every key (and buffer word, < 2**24) of an address is below every key
        # of a smaller address.
        order = np.argsort(addr, kind="stable")
        a, d = addr[order], depth[order]
        offset = (p.pixels - a) << 25
        key = d + offset
        init_key = depth_buffer[a] + offset
        # each fragment compares with the minimum of the buffer word (read before the
        # frame's writes: init_key) and the group's earlier fragments; the minimum of
        # the keys before a group's first fragment is above its init_key (see above)
        prev = np.empty(n, dtype=np.int64)
        prev[0] = init_key[0]
        np.minimum.accumulate(key[:-1], out=prev[1:])
        np.minimum(prev, init_key, out=prev)
        ok = key < prev
        passed[order] = ok
        # the last passing fragment of each address is what the buffers hold
        sel = order[ok]
        a_sel = a[ok]
        if sel.size:  # (none passing: no writes)
            last = np.r_[a_sel[1:] != a_sel[:-1], True]
            win = sel[last]
            depth_buffer[a_sel[last]] = depth[win]
            color_buffer[a_sel[last]] = pack_rgb(np.asarray(inputs["red"], np.int64)[win],
                                                 np.asarray(inputs["green"], np.int64)[win],
                                                 np.asarray(inputs["blue"], np.int64)[win])
    out = {k: np.asarray(inputs[k], np.int64) for k in ("x", "y", "depth", "red", "green", "blue")}
    out["passed"] = passed
    out["depth_buffer"] = depth_buffer
    out["color_buffer"] = color_buffer
    return out


def random_inputs(p: DepthFramebufferParams, rng: np.random.Generator, n: int,
                  pixels: int = 16) -> dict:
    """Fragments on a few pixels, so that depth fights and back-to-back hits are common."""
    where = rng.integers(0, pixels, n)
    return {"x": where % (1 << p.x_bits), "y": (where >> p.x_bits) % (1 << p.y_bits),
            "depth": rng.integers(0, 1 << DEPTH.width, n),
            "red": rng.integers(0, 256, n), "green": rng.integers(0, 256, n),
            "blue": rng.integers(0, 256, n)}


def edge_inputs(p: DepthFramebufferParams) -> dict:
    top = DEPTH.max_code
    xs = [0, 0, 0, 0, 0, 1, (1 << p.x_bits) - 1, 0]
    ys = [0, 0, 0, 0, 0, 0, (1 << p.y_bits) - 1, (1 << p.y_bits) - 1]
    ds = [top, top - 1, top - 1, 5, 0, 0, 0, top]
    k = len(xs)
    return {"x": np.array(xs), "y": np.array(ys), "depth": np.array(ds),
            "red": np.arange(k) * 30, "green": np.full(k, 255), "blue": np.arange(k)}
