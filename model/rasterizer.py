"""Rasterizer and attribute interpolator: golden model, cycle model and coverage reference.

Contract (shared with ``hdl/rasterizer.py``; the records come from ``model/setup.py``)
--------------------------------------------------------------------------------------
Input: a stream of triangle *setup records*, one per triangle, each consumed in one
clock. Output: a stream of screen-space *fragments*, one per covered pixel, one per
clock. Per-frame state: ``x_max`` = screen width - 1 (PIXEL code).

Coverage. The host snaps the vertices to SUBPIXEL (S13.8, 1/256 pixel), sorts them by
y (V0 top, then V1, V2; ties by x) and splits the triangle at V1 into an upper half
(rows V0..V1) and a lower half (rows V1..V2). The pixel (x, y) has its centre at
(x + 0.5, y + 0.5), i.e. subpixel (256 x + 128, 256 y + 128). It is covered when its
centre is inside all three edge functions with the *top-left rule* (Direct3D, Vulkan):
a centre exactly on an edge counts only for a left edge (interior on its +x side) or a
top edge (horizontal, interior below, +y is down). ``edge_coverage`` evaluates exactly
that, per pixel, in integers: it is the reference the records are checked against.

On a row, each non-horizontal edge bounds x from one side. For an edge from (Xa, Ya)
down to (Xb, Yb) (dY = Yb - Ya > 0, dX = Xb - Xa, D = 256 dY) and row centre Yc,

    N(y) = dX (Yc - Ya) + Xa dY        (the edge's x at Yc, times dY)
    left edge:  x >= ceil((N - 128 dY) / D)   = floor(M / D), M = N + 128 dY - 1
    right edge: x <= floor((N - 128 dY - 1) / D) = floor(M / D), M = N - 128 dY - 1

and M grows by 256 dX = k D + m per row (k = floor(dX / dY), m = 256 (dX mod dY)).
So every bound is a Bresenham DDA: x += k, plus 1 when the error term crosses zero.
The record holds, per edge, the first row's x and error e = (M mod D) - D in [-D, 0),
and k, m, md = m - D; a step is ``e + m >= 0 ? (x + k + 1, e + md) : (x + k, e + m)``.
The *long* edge V0-V2 bounds every row from one side (``dir`` 0: it is the left edge,
spans run left to right; ``dir`` 1: it is the right edge, spans run right to left);
the upper short edge V0-V1 (``u``) and then the lower short edge V1-V2 (``b``) bound
the other side. Horizontal edges need no DDA: rows are those with Y0 <= Yc < Y2 (a
top edge's row is kept, a bottom edge's row is not), the upper half being the rows
with Yc < Y1. Rows above and below the screen are clipped by the host (``y_start``,
``rows_upper``, ``rows_lower``; ``b`` starts at row ``y_start + rows_upper``); columns
are clamped in hardware to [0, ``x_max``] on every row.

Attributes. Every attribute is a *plane* in wide fixed point, ``acc_bits`` (A = 40)
two's-complement bits that wrap (adds only, nothing rounds, so the walk is exact and
the value at a covered pixel is correct modulo 2**A, which is all that is needed since
covered values are in range). Per plane the record holds
``col`` (its value at the clip column, x = 0 for dir 0, x = x_max for dir 1, on row
``y_start``), ``edge`` (its value at the long edge's first pixel), ``step`` (change per
fragment along the span, sign folded in), ``dy`` (change per row), and ``inc0``, ``inc1``
(change along the long edge per row when it moves k or k + 1 pixels: dy + k dA/dx and
dy + (k + 1) dA/dx). A span starts from the edge walk, or from the clip-column walk
when the long edge is off screen; then adds ``step`` per fragment. The plane values
mean (see ``model/setup.py``): q = q_hat * 2**(A-2), every other plane
V_norm * 2**(A-2) with V_norm = V/R (linear mode) or V q_hat / R (homogeneous mode),
R = 2**int_bits of the attribute's WC format; |V_norm| <= 1, so one integer bit of
headroom is left.

Fragment fields: ``x``, ``y`` (PIXEL), per plane the top ``frag_bits`` (F = 32) bits of
its accumulator, ``acc >> (A - F)`` (floor; the host adds half an output LSB to
``col`` and ``edge``, so this is round-half-up of the exact plane), so plane codes are
q_hat * 2**(F-2) and V_norm * 2**(F-2); the per-triangle bump matrix ``a00..a21``
(BUMP_MATRIX) and ``material``.

Order: triangles in input order, rows top to bottom, pixels along ``dir``.

The model (``rasterizer_model``) evaluates each edge bound in closed form,
x(j) = x0 + j k + floor((e0 + D + j m) / D) at row j (the edge function solved for
x: no walk), and each plane's start value in closed form from the number of carries;
``walk_rows`` and :class:`RasterizerCycleModel` are the pure-Python DDA walk (the cycle
model also predicts every handshake of the RTL). Tests prove all three equal, and the
records' coverage equal to ``edge_coverage``, on thousands of random triangles.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from model.formats import (
    BUMP_MATRIX,
    COLOR,
    DEPTH,
    PIXEL,
    PLANE_ACC_BITS,
    PLANE_FRAG_BITS,
    POSITION,
    TEXCOORD,
    VECTOR,
    Fixed,
    check_width,
)

__all__ = [
    "EDGES",
    "EDGE_FIELDS",
    "MATRIX_FIELDS",
    "PLANES",
    "PLANE_ATTRIBUTE",
    "PLANE_FIELDS",
    "PLANE_FORMAT",
    "RasterizerCycleModel",
    "RasterizerParams",
    "accuracy",
    "edge_coverage",
    "edge_inputs",
    "random_inputs",
    "rasterize",
    "rasterize_rows",
    "rasterizer_model",
    "rasterizer_reference",
    "rasterizer_state",
    "run_cycle_model",
    "walk_rows",
]

#: The interpolated planes, in fragment order; q = 1/w (scaled) comes first.
PLANES = ("q", "depth", "u", "v", "s", "t", "nx", "ny", "nz", "ex", "ey", "ez",
          "px", "py", "pz", "cr", "cg", "cb")
#: The Scene.interpolation key that sets each plane's mode (q has none).
PLANE_ATTRIBUTE = {"q": None, "depth": "depth", "u": "texcoord", "v": "texcoord",
                   "s": "bumpcoord", "t": "bumpcoord", "nx": "normal", "ny": "normal",
                   "nz": "normal", "ex": "eye", "ey": "eye", "ez": "eye", "px": "light",
                   "py": "light", "pz": "light", "cr": "color", "cg": "color", "cb": "color"}
#: WC (perspective output) format of each attribute plane.
PLANE_FORMAT = {"depth": DEPTH, "u": TEXCOORD, "v": TEXCOORD, "s": TEXCOORD, "t": TEXCOORD,
                "nx": VECTOR, "ny": VECTOR, "nz": VECTOR, "ex": VECTOR, "ey": VECTOR,
                "ez": VECTOR, "px": POSITION, "py": POSITION, "pz": POSITION,
                "cr": COLOR, "cg": COLOR, "cb": COLOR}
#: Record fields of each plane (``<plane>_<field>``).
PLANE_FIELDS = ("edge", "col", "step", "dy", "inc0", "inc1")
#: The three edge DDAs: long edge, upper and lower short edge.
EDGES = ("l", "u", "b")
#: Record fields of each edge (``<edge>_<field>``).
EDGE_FIELDS = ("x", "k", "e", "m", "md")
#: The per-triangle bump matrix A (3x2), a<row><column>: column 0 is +du, 1 is +dv.
MATRIX_FIELDS = ("a00", "a10", "a20", "a01", "a11", "a21")


@dataclass(frozen=True)
class RasterizerParams:
    """Widths of the rasterizer (all validated on construction).

    pixel_bits : bits of x, y (PIXEL), in [2, 13]: screens up to 2**pixel_bits square.
    x_bits : signed bits of an edge's x (a pixel column inside the guard band), in
        [pixel_bits + 1, 24]; 15 holds the SUBPIXEL guard band (|x| <= 8193).
    err_bits : signed bits of the Bresenham terms e, m, md, in [4, 40]; an edge's
        D = 256 dY must be <= 2**(err_bits-1): 32 holds any SUBPIXEL edge (D < 2**30).
    acc_bits : A, bits of each plane accumulator, in [8, 48] (the model's int64 holds
        2**pixel_bits * 2**A products); default ``PLANE_ACC_BITS`` (40).
    frag_bits : F, top accumulator bits sent per plane with each fragment, in [4, A];
        default ``PLANE_FRAG_BITS`` (32). Both chosen in ``model/formats.py``.
    matrix_bits : bits of each bump matrix entry, in [2, 18] (BUMP_MATRIX: 16).
    material_bits : bits of the material index, in [1, 8] (3).
    """

    pixel_bits: int = PIXEL.width
    x_bits: int = 15
    err_bits: int = 32
    acc_bits: int = PLANE_ACC_BITS
    frag_bits: int = PLANE_FRAG_BITS
    matrix_bits: int = BUMP_MATRIX.width
    material_bits: int = 3

    def __post_init__(self):
        check_width("pixel_bits", self.pixel_bits, lo=2, hi=13)
        check_width("x_bits", self.x_bits, lo=self.pixel_bits + 1, hi=24)
        check_width("err_bits", self.err_bits, lo=4, hi=40)
        check_width("acc_bits", self.acc_bits, lo=8, hi=48)
        check_width("frag_bits", self.frag_bits, lo=4, hi=self.acc_bits)
        check_width("matrix_bits", self.matrix_bits, lo=2, hi=18)
        check_width("material_bits", self.material_bits, lo=1, hi=8)

    @property
    def row_bits(self) -> int:
        """Bits of a row count, 0 .. 2**pixel_bits."""
        return self.pixel_bits + 1

    @property
    def pixel_format(self) -> Fixed:
        return Fixed(self.pixel_bits, 0, False)

    @property
    def record_formats(self) -> dict[str, Fixed]:
        """Every record field and its integer format, in layout order."""
        f = {"y_start": self.pixel_format,
             "rows_upper": Fixed(self.row_bits, 0, False),
             "rows_lower": Fixed(self.row_bits, 0, False),
             "dir": Fixed(1, 0, False)}
        for e in EDGES:
            f[f"{e}_x"] = Fixed(self.x_bits, 0, True)
            f[f"{e}_k"] = Fixed(self.x_bits, 0, True)
            for name in ("e", "m", "md"):
                f[f"{e}_{name}"] = Fixed(self.err_bits, 0, True)
        for pl in PLANES:
            for name in PLANE_FIELDS:
                f[f"{pl}_{name}"] = Fixed(self.acc_bits, 0, True)
        f.update(self.constant_formats)
        return f

    @property
    def constant_formats(self) -> dict[str, Fixed]:
        f = {a: Fixed(self.matrix_bits, self.matrix_bits - 2, True) for a in MATRIX_FIELDS}
        f["material"] = Fixed(self.material_bits, 0, False)
        return f

    @property
    def fragment_formats(self) -> dict[str, Fixed]:
        """Every fragment field and its format (planes: raw top accumulator bits)."""
        f = {"x": self.pixel_format, "y": self.pixel_format}
        for pl in PLANES:
            f[pl] = Fixed(self.frag_bits, self.frag_bits - 2, True)
        f.update(self.constant_formats)
        return f

    @property
    def state_formats(self) -> dict[str, Fixed]:
        return {"x_max": self.pixel_format}

    @property
    def record_bits(self) -> int:
        return sum(f.width for f in self.record_formats.values())


def _wrap(v, bits: int):
    """Two's-complement wrap of int64 arrays (or Python ints) to ``bits`` bits."""
    half = 1 << (bits - 1)
    return ((v + half) & ((1 << bits) - 1)) - half


def _wrap_top(v, bits: int, top: int) -> np.ndarray:
    """``_wrap(v, bits) >> (bits - top)`` for int64 arrays: the top ``top`` of the low
    ``bits`` bits, sign-extended. Shifted up to bit 63 as unsigned words (modulo 2**64,
    which keeps the low bits' residue mod 2**bits) and back down arithmetically."""
    u = v.view(np.uint64) << np.uint64(64 - bits)
    return u.view(np.int64) >> (64 - top)


def rasterizer_state(scene) -> dict:
    """Per-frame state of the rasterizer from a Scene: the clip column x_max."""
    return {"x_max": int(scene.width) - 1}


def _check_state(p: RasterizerParams, state: dict) -> int:
    x_max = np.asarray(state["x_max"])
    p.pixel_format.check_codes(x_max, "state x_max")
    return int(x_max)


def _check_records(p: RasterizerParams, records: dict) -> dict:
    formats = p.record_formats
    missing = [k for k in formats if k not in records]
    if missing:
        raise ValueError(f"records lack field(s) {', '.join(missing[:5])}"
                         f"{' ...' if len(missing) > 5 else ''}")
    rec = {k: fmt.check_codes(np.asarray(records[k], dtype=np.int64).ravel(), k)
           for k, fmt in formats.items()}
    for e in EDGES:
        d = rec[f"{e}_m"] - rec[f"{e}_md"]
        bad = ((d < 1) | (d > 1 << (p.err_bits - 1)) | (rec[f"{e}_m"] < 0)
               | (rec[f"{e}_e"] < -d) | (rec[f"{e}_e"] >= 0))
        if bad.any():
            t = int(np.argmax(bad))
            raise ValueError(
                f"record {t}: edge {e!r} is not a valid DDA (need D = m - md in "
                f"[1, 2^{p.err_bits - 1}], 0 <= m < D, -D <= e < 0; got m={rec[f'{e}_m'][t]}, "
                f"md={rec[f'{e}_md'][t]}, e={rec[f'{e}_e'][t]})")
    end = rec["y_start"] + rec["rows_upper"] + rec["rows_lower"]
    if (end > 1 << p.pixel_bits).any():
        t = int(np.argmax(end > 1 << p.pixel_bits))
        raise ValueError(f"record {t}: rows run past y = {(1 << p.pixel_bits) - 1} "
                         f"(y_start {rec['y_start'][t]} + {rec['rows_upper'][t]} + "
                         f"{rec['rows_lower'][t]} rows)")
    return rec


def _edge_closed_form(p, rec, edge, tri, j):
    """x of ``edge`` at row j of its half (closed form) and its number of carries."""
    x0, k, e0 = rec[f"{edge}_x"][tri], rec[f"{edge}_k"][tri], rec[f"{edge}_e"][tri]
    m, md = rec[f"{edge}_m"][tri], rec[f"{edge}_md"][tri]
    d = m - md
    carries = (e0 + d + j * m) // d
    return _wrap(x0 + j * k + carries, p.x_bits), carries


def rasterize_rows(p: RasterizerParams, records: dict, state: dict) -> dict:
    """Every row of every record, in closed form: the spans and the planes' start values.

    Returns arrays over rows: ``tri`` (record index), ``y``, ``start``, ``end`` (first
    and last pixel along ``dir``), ``length`` (0 for an empty row), ``dir``, and
    ``<plane>`` (the accumulator at the span's first pixel, wrapped to A bits).
    """
    spans = _row_spans(p, records, state)
    out = {k: spans[k] for k in ("tri", "y", "start", "end", "length", "dir")}
    out.update(_row_planes(p, spans, spans["_rec"]))
    out["_rec"] = spans["_rec"]
    return out


def _row_spans(p: RasterizerParams, records: dict, state: dict) -> dict:
    """rasterize_rows without the planes, and what they are made from (``_j``,
    ``_carries``, ``_use_col``, ``_rec``)."""
    rec = _check_records(p, records)
    x_max = _check_state(p, state)
    ru, rl = rec["rows_upper"], rec["rows_lower"]
    rows = ru + rl
    tri = np.repeat(np.arange(rows.size), rows)
    j = np.arange(tri.size) - np.repeat(np.cumsum(rows) - rows, rows)
    lower = j >= ru[tri]
    xl, carries = _edge_closed_form(p, rec, "l", tri, j)
    xu, _ = _edge_closed_form(p, rec, "u", tri, j)
    xb, _ = _edge_closed_form(p, rec, "b", tri, np.maximum(j - ru[tri], 0))
    xs = np.where(lower, xb, xu)
    d = rec["dir"][tri]
    start = np.where(d == 0, np.maximum(xl, 0), np.minimum(xl, x_max))
    end = np.where(d == 0, np.minimum(xs, x_max), np.maximum(xs, 0))
    length = np.maximum(np.where(d == 0, end - start, start - end) + 1, 0)
    use_col = np.where(d == 0, xl < 0, xl > x_max)
    return {"tri": tri, "y": rec["y_start"][tri] + j, "start": start, "end": end,
            "length": length, "dir": d, "_j": j, "_carries": carries, "_use_col": use_col,
            "_rec": rec}


def _row_planes(p: RasterizerParams, spans: dict, rec: dict, r0: int = 0,
                r1: int | None = None, planes=PLANES) -> dict:
    """The planes' start values (wrapped to A bits) of rows r0 to r1 of ``_row_spans``."""
    tri, j = spans["tri"][r0:r1], spans["_j"][r0:r1]
    carries, use_col = spans["_carries"][r0:r1], spans["_use_col"][r0:r1]
    out = {}
    A = p.acc_bits
    for pl in planes:
        a_edge = (rec[f"{pl}_edge"][tri] + (j - carries) * rec[f"{pl}_inc0"][tri]
                  + carries * rec[f"{pl}_inc1"][tri])
        a_col = rec[f"{pl}_col"][tri] + j * rec[f"{pl}_dy"][tri]
        out[pl] = _wrap(np.where(use_col, a_col, a_edge), A)
    return out


def rasterize(p: RasterizerParams, records: dict, state: dict) -> tuple[dict, np.ndarray]:
    """Every fragment in output order, and the index of the record each comes from."""
    frags, tri = rasterize_fragments(p, rasterize_plan(p, records, state))
    return {k: v.astype(np.int64) for k, v in frags.items()}, tri


def rasterize_plan(p: RasterizerParams, records: dict, state: dict) -> dict:
    """The row spans of :func:`rasterize_rows` (their planes are made with the
    fragments, by :func:`rasterize_fragments`) and, for each fragment in output order,
    its row (``row``); ``first``: the index of each row's first fragment; ``count``."""
    rows = _row_spans(p, records, state)
    rec = rows.pop("_rec")
    length = rows["length"]
    return {"rows": rows, "rec": rec, "row": np.repeat(np.arange(length.size), length),
            "first": np.cumsum(length) - length, "count": int(length.sum())}


def rasterize_fragments(p: RasterizerParams, plan: dict, lo: int = 0,
                        hi: int | None = None, *, index=None, planes=PLANES,
                        constants: bool = True) -> tuple[dict, np.ndarray]:
    """Fragments ``lo`` to ``hi`` (default: all) of a :func:`rasterize_plan`, or the
    fragments numbered ``index`` (increasing), and the index of the record each comes
    from: each fragment is a function of its row and its position n along the span
    alone, so any of them can be made on its own (with the planes of its rows only).
    ``planes``, ``constants``: the fields to make (default all: x, y are always made)."""
    rows, rec = plan["rows"], plan["rec"]
    if index is None:
        row = plan["row"][lo:hi]
        num = np.arange(lo, lo + row.size)
    else:
        num = np.asarray(index, dtype=np.int64)
        row = plan["row"][num]
    fields = ["x", "y", *planes, *(p.constant_formats if constants else ())]
    if not row.size:
        return {k: np.zeros(0, dtype=np.int64) for k in fields}, row
    r0 = int(row.min())
    start = _row_planes(p, rows, rec, r0, int(row.max()) + 1, planes)
    n = num - plan["first"][row]
    d = rows["dir"][row]
    tri = rows["tri"][row]
    frags = {"x": rows["start"][row] + np.where(d == 0, n, -n), "y": rows["y"][row]}
    local = row - r0
    for pl in planes:
        acc = start[pl].take(local)
        acc += n * rec[f"{pl}_step"].take(tri)
        frags[pl] = _wrap_top(acc, p.acc_bits, p.frag_bits)
    if constants:
        for c in p.constant_formats:
            frags[c] = rec[c][tri]
    return frags, tri


def rasterizer_model(p: RasterizerParams, records: dict, state: dict) -> dict:
    """Bit-exact fragment stream (dict of int64 arrays) of a stream of records."""
    return rasterize(p, records, state)[0]


# ---------------------------------------------------------------------------------------
# The DDA walk, in pure Python: row by row, and clock by clock.


class _Walk:
    """Row state of one record, stepped exactly as the hardware's edge stepper does."""

    def __init__(self, p: RasterizerParams, rec: dict, x_max: int):
        self.p, self.rec, self.x_max = p, rec, x_max
        ru, rl = rec["rows_upper"], rec["rows_lower"]
        self.busy = ru + rl > 0
        self.y = rec["y_start"]
        self.lower = ru == 0
        self.left = ru if ru > 0 else rl
        self.xl, self.el = rec["l_x"], rec["l_e"]
        s = "b" if self.lower else "u"
        self.xs, self.es = rec[f"{s}_x"], rec[f"{s}_e"]
        self.acc_edge = {pl: rec[f"{pl}_edge"] for pl in PLANES}
        self.acc_col = {pl: rec[f"{pl}_col"] for pl in PLANES}

    def span(self):
        """(start, end, empty, start values) of the current row."""
        d, xm = self.rec["dir"], self.x_max
        if d == 0:
            start, end = max(self.xl, 0), min(self.xs, xm)
            empty, use_col = start > end, self.xl < 0
        else:
            start, end = min(self.xl, xm), max(self.xs, 0)
            empty, use_col = start < end, self.xl > xm
        acc = self.acc_col if use_col else self.acc_edge
        return start, end, empty, dict(acc)

    @property
    def last(self) -> bool:
        return self.left == 1 and (self.lower or self.rec["rows_lower"] == 0)

    def _dda(self, x, e, edge):
        r, p = self.rec, self.p
        t = e + r[f"{edge}_m"]
        if t >= 0:
            return _wrap(x + r[f"{edge}_k"] + 1, p.x_bits), _wrap(e + r[f"{edge}_md"],
                                                                  p.err_bits), True
        return _wrap(x + r[f"{edge}_k"], p.x_bits), t, False

    def advance(self):
        """Step to the next row (the caller checks ``last`` first)."""
        r, A = self.rec, self.p.acc_bits
        self.y += 1
        self.xl, self.el, carry = self._dda(self.xl, self.el, "l")
        inc = "inc1" if carry else "inc0"
        for pl in PLANES:
            self.acc_edge[pl] = _wrap(self.acc_edge[pl] + r[f"{pl}_{inc}"], A)
            self.acc_col[pl] = _wrap(self.acc_col[pl] + r[f"{pl}_dy"], A)
        if self.left == 1 and not self.lower:
            self.lower, self.left = True, r["rows_lower"]
            self.xs, self.es = r["b_x"], r["b_e"]
        else:
            self.left -= 1
            self.xs, self.es, _ = self._dda(self.xs, self.es, "b" if self.lower else "u")


def _record_list(p: RasterizerParams, records: dict) -> list[dict]:
    rec = _check_records(p, records)
    n = len(rec["y_start"])
    return [{k: int(v[t]) for k, v in rec.items()} for t in range(n)]


def walk_rows(p: RasterizerParams, records: dict, state: dict) -> dict:
    """The DDA walk row by row (pure Python): same keys as ``rasterize_rows``."""
    x_max = _check_state(p, state)
    out = {k: [] for k in ("tri", "y", "start", "end", "length", "dir", *PLANES)}
    for t, rec in enumerate(_record_list(p, records)):
        w = _Walk(p, rec, x_max)
        while w.busy:
            start, end, empty, acc = w.span()
            length = 0 if empty else abs(end - start) + 1
            for k, v in (("tri", t), ("y", w.y), ("start", start), ("end", end),
                         ("length", length), ("dir", rec["dir"])):
                out[k].append(v)
            for pl in PLANES:
                out[pl].append(acc[pl])
            if w.last:
                w.busy = False
            else:
                w.advance()
    return {k: np.array(v, dtype=np.int64) for k, v in out.items()}


class RasterizerCycleModel:
    """Clock-by-clock model of ``hdl/rasterizer.py``: handshakes and fragments.

    Four registered stages, each moving when the next one is free (the decisions of a
    clock are taken on the registers alone: ``o.ready`` only fills or empties the skid).

    * The *stepper* (a :class:`_Walk`) holds one row of the current record, loaded
      straight from the record; it moves on (steps one row, becomes idle, or loads the
      next record) when the row stage is free.
    * The *row stage* holds the next non-empty span (start, fragments left, start
      values, the triangle's steps and constants); it takes the stepper's row when it
      is empty or the emitter takes its span, and drops an empty row.
    * The *emitter* holds the current span and sends one fragment per clock; with a
      span's last fragment (or when idle) it takes the row stage's span in the same
      clock. It moves whenever the skid register is empty.
    * The *skid register* takes the emitter's fragment when ``o`` does not; ``o`` shows
      it first, and the emitter waits while it is full.

    So a covered pixel, a row and a triangle never cost a clock; an empty row costs one
    stepper clock (hidden while the emitter is busy); a record's first fragment comes 3
    clocks after it is accepted when the unit was idle; the record is accepted in the
    clock its last row moves to the row stage, so triangles follow each other without a
    gap.

    ``outputs(o_ready)`` gives (o.valid, fragment or None, i.ready) for the current
    clock (none of them depends on ``o_ready``); ``clock(i_valid, record, o_ready)``
    advances one edge and returns whether the record was accepted; ``busy`` is the
    unit's ``busy`` output.
    """

    def __init__(self, p: RasterizerParams, state: dict):
        self.p = p
        self.x_max = _check_state(p, state)
        self.walk: _Walk | None = None
        self.row: dict | None = None  # the row stage's span, None when not valid
        self.active = False
        self.x = self.left = self.y = self.dir = 0  # left: fragments after this one
        self.acc: dict = {}
        self.step: dict = {}
        self.consts: dict = {}
        self.skid: dict | None = None

    @property
    def busy(self) -> bool:
        return bool((self.walk is not None and self.walk.busy) or self.row is not None
                    or self.active or self.skid is not None)

    def _fragment(self) -> dict:
        shift = self.p.acc_bits - self.p.frag_bits
        f = {"x": self.x, "y": self.y}
        f.update({pl: self.acc[pl] >> shift for pl in PLANES})
        f.update(self.consts)
        return f

    def _decide(self):
        w = self.walk
        busy = w is not None and w.busy
        e_go = self.skid is None
        take = e_go and (not self.active or self.left == 0)
        r_free = self.row is None or take
        i_ready = (not busy) or (w.last and r_free)
        return busy, e_go, take, r_free, i_ready

    def outputs(self, o_ready: bool) -> tuple[bool, dict | None, bool]:
        *_, i_ready = self._decide()
        if self.skid is not None:
            return True, dict(self.skid), i_ready
        return self.active, (self._fragment() if self.active else None), i_ready

    def clock(self, i_valid: bool, record: dict | None, o_ready: bool) -> bool:
        busy, e_go, take, r_free, i_ready = self._decide()
        w = self.walk
        # skid register
        if self.skid is None:
            if self.active and not o_ready:
                self.skid = self._fragment()
        elif o_ready:
            self.skid = None
        # emitter
        if take:
            r = self.row
            self.active = r is not None
            if r is not None:
                self.x, self.left, self.y, self.dir = r["x"], r["left"], r["y"], r["dir"]
                self.acc, self.step, self.consts = r["acc"], r["step"], r["consts"]
        elif e_go and self.active:
            self.x += -1 if self.dir else 1
            self.left -= 1
            A = self.p.acc_bits
            self.acc = {pl: _wrap(self.acc[pl] + self.step[pl], A) for pl in PLANES}
        # row stage
        if r_free:
            self.row = None
            if busy:
                start, end, empty, acc = w.span()
                if not empty:
                    self.row = {"x": start, "left": abs(end - start), "y": w.y,
                                "dir": w.rec["dir"], "acc": acc,
                                "step": {pl: w.rec[f"{pl}_step"] for pl in PLANES},
                                "consts": {c: w.rec[c] for c in self.p.constant_formats}}
        # stepper
        accepted = bool(i_valid and i_ready)
        if accepted:
            self.walk = _Walk(self.p, record, self.x_max)
        elif busy and r_free:
            if w.last:
                w.busy = False
            else:
                w.advance()
        return accepted


def run_cycle_model(p: RasterizerParams, records: dict, state: dict) -> tuple[dict, int]:
    """All fragments and the clock count with the input always valid and the output
    always ready (the rasterizer's own throughput)."""
    recs = _record_list(p, records)
    model = RasterizerCycleModel(p, state)
    out = {k: [] for k in p.fragment_formats}
    sent, clocks = 0, 0
    while True:
        valid, frag, _ = model.outputs(True)
        if valid:
            for k, v in frag.items():
                out[k].append(v)
        if sent == len(recs) and not model.busy:
            break
        if model.clock(sent < len(recs), recs[sent] if sent < len(recs) else None, True):
            sent += 1
        clocks += 1
    return {k: np.array(v, dtype=np.int64) for k, v in out.items()}, clocks


# ---------------------------------------------------------------------------------------
# Reference: coverage straight from the edge functions, planes in float64.


def edge_coverage(sub: np.ndarray, width: int, height: int) -> np.ndarray:
    """(height, width) bool mask of one triangle's pixels, from its three SUBPIXEL
    vertices ``sub`` (3, 2) (integer codes, any order or winding), by the edge
    functions and the top-left rule evaluated at every pixel centre in exact integers.
    A zero-area triangle covers nothing."""
    X = [int(v) for v in sub[:, 0]]
    Y = [int(v) for v in sub[:, 1]]
    area2 = (X[1] - X[0]) * (Y[2] - Y[0]) - (X[2] - X[0]) * (Y[1] - Y[0])
    mask = np.zeros((height, width), dtype=bool)
    if area2 == 0:
        return mask
    sgn = 1 if area2 > 0 else -1
    xc = (256 * np.arange(width, dtype=np.int64) + 128)[None, :]
    yc = (256 * np.arange(height, dtype=np.int64) + 128)[:, None]
    mask[:] = True
    for a, b in ((0, 1), (1, 2), (2, 0)):
        # E > 0 inside; dE/dx = -sgn dYab, dE/dy = sgn dXab
        dxab, dyab = X[b] - X[a], Y[b] - Y[a]
        e = sgn * (dxab * (yc - Y[a]) - dyab * (xc - X[a]))
        top_left = (-sgn * dyab > 0) or (dyab == 0 and sgn * dxab > 0)
        mask &= (e > 0) | ((e == 0) if top_left else False)
    return mask


def rasterizer_reference(p: RasterizerParams, fs) -> dict:
    """The ideal fragments of a FrameSetup: coverage by ``edge_coverage``, and each
    plane's exact value at the pixel centre in float64, in fragment code units
    (q_hat * 2**(F-2), V_norm * 2**(F-2)), in the rasterizer's output order."""
    from model.setup import plane_values  # setup builds on this module

    out = {k: [] for k in ("tri", "x", "y")}
    for t in range(len(fs.subpixel)):
        mask = edge_coverage(fs.subpixel[t], fs.width, fs.height)
        ys, xs = np.nonzero(mask)
        d = int(fs.records["dir"][t])
        order = np.lexsort((-xs if d else xs, ys))
        out["tri"].append(np.full(ys.size, t))
        out["x"].append(xs[order])
        out["y"].append(ys[order])
    res = {k: np.concatenate(v).astype(np.int64) if v else np.zeros(0, np.int64)
           for k, v in out.items()}
    vals = plane_values(fs, res["tri"], res["x"], res["y"], normalised=True)
    for pl in PLANES:
        res[pl] = vals[pl] * 2.0 ** (p.frag_bits - 2)
    return res


def random_inputs(p: RasterizerParams, rng: np.random.Generator, n: int,
                  width: int = 64, height: int = 48) -> tuple[dict, dict]:
    """(records, state) of ``n`` random screen-space triangles (``model.setup``'s random
    triangle mix: small, large, slivers, vertices on pixel centres, off screen)."""
    from model.setup import random_screen_triangles

    fs = random_screen_triangles(rng, n, width, height, p=p)
    return fs.records, fs.state


def edge_inputs(p: RasterizerParams, width: int = 16, height: int = 12) -> tuple[dict, dict]:
    """(records, state) of hand-made edge cases: vertices on pixel centres, horizontal
    top and bottom edges, one-pixel and sub-pixel triangles, slivers, triangles that
    share an edge, off-screen left, right and above, and a guard-band giant."""
    from model.setup import edge_screen_triangles

    fs = edge_screen_triangles(width, height, p=p)
    return fs.records, fs.state


def accuracy(p: RasterizerParams | None = None) -> dict:
    """Coverage exactness and plane error against float64 on random triangles, plus the
    measured throughput of the DDA walk (cycle model)."""
    from model.setup import random_screen_triangles

    p = p or RasterizerParams()
    rng = np.random.default_rng(2024)
    fs = random_screen_triangles(rng, 3000, 160, 120, p=p)
    frags, tri = rasterize(p, fs.records, fs.state)
    ref = rasterizer_reference(p, fs)
    same = (tri.size == ref["tri"].size and np.array_equal(tri, ref["tri"])
            and np.array_equal(frags["x"], ref["x"]) and np.array_equal(frags["y"], ref["y"]))
    err = {pl: np.abs(frags[pl] - ref[pl]) for pl in PLANES} if same else {}
    allerr = np.concatenate([e for e in err.values()]) if err else np.zeros(1)
    worst_pl = max(err, key=lambda k: err[k].max()) if err else "q"
    worst = int(np.argmax(err[worst_pl])) if err else 0
    rows = rasterize_rows(p, fs.records, fs.state)
    # throughput on a smaller set, through the clock-by-clock model
    small = random_screen_triangles(np.random.default_rng(7), 200, 64, 48, p=p)
    cyc_frags, clocks = run_cycle_model(p, small.records, small.state)
    nfrag = len(cyc_frags["x"])
    return {
        "unit": "rasterizer",
        "formats": {"x, y": str(p.pixel_format), "record": f"{p.record_bits} bits",
                    "plane accumulator": f"{p.acc_bits}-bit two's complement",
                    "fragment plane": f"top {p.frag_bits} bits (S1.{p.frag_bits - 2})",
                    "edge x": f"{p.x_bits}-bit signed", "DDA terms": f"{p.err_bits}-bit"},
        "inputs": len(fs.records["y_start"]),
        "domain": "random triangles on 160x120 (small, large, slivers, on-centre vertices, "
                  "off screen, guard band); fragments compared in order",
        "fragments": int(tri.size),
        "coverage_equals_edge_functions": bool(same),
        "max_err_ulp": float(allerr.max()),
        "mean_err_ulp": float(allerr.mean()),
        "max_abs_err": float(allerr.max() * 2.0 ** -(p.frag_bits - 2)),
        "mean_abs_err": float(allerr.mean() * 2.0 ** -(p.frag_bits - 2)),
        "max_err_ulp_by_plane": {pl: float(e.max()) for pl, e in err.items()},
        "worst_input": {"record": int(tri[worst]), "x": int(frags["x"][worst]),
                        "y": int(frags["y"][worst]), "plane": worst_pl},
        "rows": int(rows["tri"].size),
        "empty_rows": int((rows["length"] == 0).sum()),
        "throughput_test": {"records": len(small.records["y_start"]),
                            "fragments": nfrag, "clocks": clocks,
                            "clocks_per_fragment": clocks / max(nfrag, 1)},
        "multipliers": [],
        "rom_bits": 0,
    }
