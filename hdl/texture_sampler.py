"""Texture sampler: RGB888 map lookup by (u, v), nearest or bilinear, wrap addressing.

The helpers here are shared by the three map readers (``hdl/bump.py`` and
``hdl/cube_sampler.py`` import them): the read-port signature, the per-material state
layout, the wrap coordinate, and the four-bank footprint fetch with the bilinear
filter stages.
"""

from amaranth.hdl import Cat, Module, Mux, Signal, signed, unsigned
from amaranth.lib import data, stream, wiring
from amaranth.lib.wiring import In, Out

from hdl.formats import round_shift
from hdl.pipeline import StallPipeline
from model.formats import TEXEL_CHANNEL
from model.texture_sampler import MATERIALS, NO_TEXTURE, TextureSamplerParams

__all__ = [
    "FILTER_PRODUCT_STAGES",
    "FILTER_STAGES",
    "MATERIAL_STATE",
    "TEXTURE_SAMPLER_LATENCY",
    "TextureSampler",
    "bilinear_fetch",
    "map_read_port",
    "round_half_away",
    "state_layout",
    "wrap_coordinate",
]

#: Clocks of each of the filter's products (``StallPipeline.product``): a fabric adder
#: tree over at most 7 weight bits (3 levels), or a MULT18X18D's two clocks and a delay.
FILTER_PRODUCT_STAGES = 3

#: Stages from the footprint (i0, j0, fx, fy) registers to the registered filtered value:
#: 1 memory read, 1 x differences, P x products, 1 x sums, 1 y difference, P y products,
#: 1 y sum (the caller's register); at most one carry chain in each.
FILTER_STAGES = 5 + 2 * FILTER_PRODUCT_STAGES

#: Clocks from (u, v) to (tr, tg, tb): 1 coordinate, then the filter.
TEXTURE_SAMPLER_LATENCY = 1 + FILTER_STAGES

#: One material's sampler state: has the map, and bilinear (1) or nearest (0).
MATERIAL_STATE = data.StructLayout({"enable": unsigned(1), "bilinear": unsigned(1)})


def state_layout() -> data.ArrayLayout:
    """The per-frame state table, one ``MATERIAL_STATE`` per material index."""
    return data.ArrayLayout(MATERIAL_STATE, MATERIALS)


def map_read_port(addr_bits: int, data_bits: int) -> wiring.Signature:
    """A map memory read port as the reader sees it, with the semantics of an
    ``amaranth.lib.memory`` synchronous read port: ``data`` is the word at ``addr`` one
    clock after a clock with ``en`` high, and holds while ``en`` is low."""
    return wiring.Signature({
        "addr": Out(unsigned(addr_bits)),
        "en": Out(1),
        "data": In(unsigned(data_bits)),
    })


def round_half_away(m, x, shift: int, shape, *, name: str) -> Signal:
    """``x / 2**shift`` rounded to nearest, ties away from zero (``round_shift``)."""
    out = Signal(shape, name=name)
    if shift == 0:
        m.d.comb += out.eq(x)
    elif x.shape().signed:
        # hdl.formats' form: x + half - (x < 0) as a sum would be a carry chain over all
        # of x (and a three-operand adder)
        m.d.comb += out.eq(round_shift(x, shift))
    else:
        m.d.comb += out.eq((x + (1 << (shift - 1))) >> shift)
    return out


def wrap_coordinate(m, code, *, frac: int, size_bits: int, weight_bits: int, bilinear,
                    name: str):
    """Texel index and weight of one wrapped axis (see ``model/texture_sampler.py``).

    Returns ``(i0, f)``: for ``bilinear`` the footprint's first texel and the sub-texel
    weight (``weight_bits``), else the nearest texel and 0. Combinational.
    """
    C, n, W = frac, size_bits, weight_bits
    F = C - n
    r = F - W
    # x = code - 0.5 texel, mod 2**C: the assignment keeps the C low bits (the wrap)
    x = Signal(unsigned(C), name=f"{name}_x")
    m.d.comb += x.eq(code - (1 << (F - 1)))
    if r:
        # round half up on the wrapped code; keeping n + W bits drops (wraps) the carry
        xr = Signal(unsigned(n + W), name=f"{name}_xr")
        m.d.comb += xr.eq((x + (1 << (r - 1))) >> r)
    else:
        xr = x
    i0 = Signal(unsigned(n), name=f"{name}_i0")
    f = Signal(unsigned(W), name=f"{name}_f")
    m.d.comb += [
        i0.eq(Mux(bilinear, xr[W:], code[F:C])),  # nearest: floor(code * 2**(n-C)) mod 2**n
        f.eq(Mux(bilinear, xr[:W], 0)),
    ]
    return i0, f


def bilinear_fetch(m, pipe: StallPipeline, banks, i0, j0, fx, fy, *, nx: int, ny: int,
                   weight_bits: int, channels, high=None, half_up: bool = False,
                   prefix: str):
    """Four-bank 2x2 footprint read and bilinear filter inside a unit's pipeline.

    Takes the registered footprint ``(i0, j0, fx, fy)`` of stage k (texel indices of
    ``nx``/``ny`` bits, weights of ``weight_bits``) and drives the four read ports
    ``banks[px + 2 py]`` (addresses ``Cat(col, row, high)``, ``en`` = ``pipe.en``, so the
    memories' data registers are stage k + 1 and hold while stalled). ``channels`` lists
    ``(lo, signed)`` of each 8-bit channel in the data word. Returns, per channel, the
    exact sum S = sum t_ij wx_i wy_j at 2 Wb fraction bits, or with ``half_up``
    S + 2**(2 Wb - 1) (so that its bits from 2 Wb up are S rounded half up, without an
    adder of the caller's), as a combinational value of stage k + FILTER_STAGES - 1
    registers (one adder; the caller registers it as stage k + FILTER_STAGES).
    """
    W = weight_bits

    def reg(value, name, shape=None):
        return pipe.reg(value, name=f"{prefix}_{name}", shape=shape)

    # k -> k+1: addresses. Odd-parity bank: column i0 >> 1; even-parity bank: column
    # (i0 + 1) >> 1 mod 2**(nx-1) (equal to i0 >> 1 when i0 is even). Rows alike.
    col = [(i0 + 1)[1:nx], i0[1:nx]]
    row = [(j0 + 1)[1:ny], j0[1:ny]]
    for py in (0, 1):
        for px in (0, 1):
            port = banks[px + 2 * py]
            parts = [col[px], row[py]] + ([high] if high is not None else [])
            m.d.comb += [port.addr.eq(Cat(*parts)), port.en.eq(pipe.en)]
    px1, py1 = reg(i0[0], "px1"), reg(j0[0], "py1")
    fx1, fy1 = reg(fx, "fx1"), reg(fy, "fy1")
    b = [port.data for port in banks]
    # corners by parity: row j0 is the bank row of parity py1, row j1 the other one;
    # texel i0 is in the bank column of parity px1
    row0 = [Mux(py1, b[2], b[0]), Mux(py1, b[3], b[1])]
    row1 = [Mux(py1, b[0], b[2]), Mux(py1, b[1], b[3])]
    quad = [Mux(px1, row0[1], row0[0]), Mux(px1, row0[0], row0[1]),   # t00, t10
            Mux(px1, row1[1], row1[0]), Mux(px1, row1[0], row1[1])]   # t01, t11
    quad_w = []
    for k, word in enumerate(quad):
        sig = Signal.like(b[0], name=f"{prefix}_t{k // 2}{k % 2}_word")
        m.d.comb += sig.eq(word)
        quad_w.append(sig)
    t00_w, t10_w, t01_w, t11_w = quad_w

    P = FILTER_PRODUCT_STAGES
    fx2 = reg(fx1, "fx2")
    fy_y = pipe.delay(fy1, 3 + P, name=f"{prefix}_fy")  # the y product's stage, k+4+P
    sums = []
    for c, (lo, is_signed) in enumerate(channels):
        def channel(word, lo=lo, is_signed=is_signed):
            v = word[lo:lo + TEXEL_CHANNEL.width]
            return v.as_signed() if is_signed else v
        t00, t10, t01, t11 = (channel(w) for w in (t00_w, t10_w, t01_w, t11_w))
        # k+2: the x differences, 9 bits signed, and the row's first texels
        dx0 = reg(t10 - t00, f"c{c}_dx0", signed(9))
        dx1 = reg(t11 - t01, f"c{c}_dx1", signed(9))
        b0 = pipe.delay(reg(t00, f"c{c}_b0", signed(9)), P, name=f"{prefix}_c{c}_b0")
        b1 = pipe.delay(reg(t01, f"c{c}_b1", signed(9)), P, name=f"{prefix}_c{c}_b1")
        # k+2+P: x products, 9 bits signed x fx Wb bits unsigned; |p| <= 255 (2**Wb - 1)
        # fits 9 + Wb bits signed
        p0 = pipe.product(dx0, fx2, name=f"{prefix}_c{c}_px0", stages=P, shape=signed(9 + W))
        p1 = pipe.product(dx1, fx2, name=f"{prefix}_c{c}_px1", stages=P, shape=signed(9 + W))
        # k+3+P: a_j = t0j 2**Wb + p_j, a convex combination of two texels: within the
        # texel range times 2**Wb, 8 + Wb bits (unsigned or signed), kept at 9 + Wb signed
        a0 = reg((b0 << W) + p0, f"c{c}_a0", signed(9 + W))
        a1 = reg((b1 << W) + p1, f"c{c}_a1", signed(9 + W))
        # k+4+P: the y difference (|.| <= 255 2**Wb: 9 + Wb bits signed) and a0, with
        # the rounding's half (2**(2 Wb - 1) in S is 2**(Wb - 1) in a0) when asked:
        # a0 + 2**(Wb-1) <= 255.5 2**Wb still fits
        dy = reg(a1 - a0, f"c{c}_dy", signed(9 + W))
        a0y = reg(a0 + (1 << (W - 1)) if half_up else a0, f"c{c}_a0y", signed(9 + W))
        # k+4+2P: y product, (9 + Wb) x Wb
        q = pipe.product(dy, fy_y, name=f"{prefix}_c{c}_py", stages=P,
                         shape=signed(9 + 2 * W))
        a0q = pipe.delay(a0y, P, name=f"{prefix}_c{c}_a0q")
        # S = a0 2**Wb + q: the texel range times 2**(2 Wb), 9 + 2 Wb bits signed
        s = Signal(signed(9 + 2 * W), name=f"{prefix}_c{c}_sum")
        m.d.comb += s.eq((a0q << W) + q)
        sums.append(s)
    return sums


class TextureSampler(wiring.Component):
    """Texture lookup (u, v) -> (tr, tg, tb) from an RGB888 map in four parity banks.

    The contract (addressing, filtering, rounding, memory organisation) and the measured
    error are documented in ``model/texture_sampler.py``; the unit is bit-exact with
    ``texture_sampler_model``.

    Parameters
    ----------
    coord_width, coord_frac : int
        Format of u and v, signed S(coord_width - coord_frac - 1).coord_frac (default 18,
        13: TEXCOORD S4.13).
    map_width, map_height : int
        Texels, powers of two in [2, 2**(coord_frac - 1)] (default 256 x 256).
    subtexel_bits : int
        Most bilinear weight bits, in [1, 9] (default 8); the weights use
        Wb = min(subtexel_bits, coord_frac - log2(max(map_width, map_height))) (5 at the
        defaults).

    Members
    -------
    i : ``In(stream.Signature(StructLayout({"u": signed(coord_width),
        "v": signed(coord_width), "material": unsigned(3)})))``
        Any code is legal (the map wraps).
    o : ``Out(stream.Signature(StructLayout({"tr", "tg", "tb": unsigned(8)})))``
        UQ0.8 (255 = 1.0); (255, 255, 255) for a material without a texture.
    state : ``In(ArrayLayout(StructLayout({"enable": 1, "bilinear": 1}), 8))``
        Per-frame table, row = material index: the material has a texture; bilinear (1)
        or nearest (0). Read as a fragment enters (stage 0): hold it while fragments of
        the frame are in flight.
    banks : ``Out(map_read_port(A, 24)).array(4)``, A = log2(map_width * map_height / 4)
        Read ports of the four parity banks, bank px + 2 py holding the texels (i, j)
        with i mod 2 = px, j mod 2 = py at address Cat(i >> 1, j >> 1); word
        r | g << 8 | b << 16 (``model.texture_sampler.texture_banks`` gives the
        contents). ``en`` is the pipeline enable: wire each straight to a
        ``Memory.read_port()`` (synchronous, not transparent; the maps are read-only
        while the frame renders).

    Latency 12 clocks (1 coordinate; 2 bank read; 3 x differences; 4-6 x products; 7 x
    sums; 8 y difference; 9-11 y products; 12 y sums, rounding and the no-texture value;
    ``FILTER_STAGES``: at most one carry chain between two registers); throughput one
    fragment per clock when ``o`` is not stalled.
    Resources: nine multipliers, per channel two 9 x Wb (signed x unsigned) and one
    (9 + Wb) x Wb (9x5 and 14x5 at the defaults: built in the fabric, as every product
    with an operand of at most FABRIC_MUL_BITS = 7 bits is, as adder trees of three
    levels, ``StallPipeline.product``; no MULT18X18D); no ROM; the map is 4 banks of
    map_width * map_height / 4 words x 24 bits outside the unit (1,572,864 bits at
    256 x 256).
    """

    latency = TEXTURE_SAMPLER_LATENCY

    def __init__(self, *, coord_width=18, coord_frac=13, map_width=256, map_height=256,
                 subtexel_bits=8):
        self.params = TextureSamplerParams(
            coord_width=coord_width, coord_frac=coord_frac, map_width=map_width,
            map_height=map_height, subtexel_bits=subtexel_bits)
        p = self.params
        self.input_layout = data.StructLayout({
            "u": signed(p.coord_width), "v": signed(p.coord_width), "material": unsigned(3)})
        self.output_layout = data.StructLayout({
            "tr": unsigned(8), "tg": unsigned(8), "tb": unsigned(8)})
        self.state_layout = state_layout()
        super().__init__({
            "i": In(stream.Signature(self.input_layout)),
            "o": Out(stream.Signature(self.output_layout)),
            "state": In(self.state_layout),
            "banks": Out(map_read_port(p.addr_bits, p.word_bits)).array(4),
        })

    def elaborate(self, platform):
        m = Module()
        p = self.params
        W = p.weight_bits
        pipe = StallPipeline(m, self.i, self.o, self.latency, platform=platform)
        pay = self.i.payload
        mat = self.state[pay.material]

        # 1: texel coordinates and weights, nearest or bilinear per material
        iu, fu = wrap_coordinate(m, pay.u, frac=p.coord_frac, size_bits=p.nx,
                                 weight_bits=W, bilinear=mat.bilinear, name="u")
        jv, fv = wrap_coordinate(m, pay.v, frac=p.coord_frac, size_bits=p.ny,
                                 weight_bits=W, bilinear=mat.bilinear, name="v")
        i1, j1 = pipe.reg(iu, name="i1"), pipe.reg(jv, name="j1")
        fx1, fy1 = pipe.reg(fu, name="fx1"), pipe.reg(fv, name="fy1")
        enable1 = pipe.reg(mat.enable, name="enable1")

        # 2-11: bank read and filter; 12: round (S >= 0: half up is ties away from zero;
        # the filter adds the half)
        sums = bilinear_fetch(m, pipe, self.banks, i1, j1, fx1, fy1, nx=p.nx, ny=p.ny,
                              weight_bits=W, channels=[(0, False), (8, False), (16, False)],
                              half_up=True, prefix="filt")
        enable11 = pipe.delay(enable1, FILTER_STAGES - 1, name="enable")
        for name, s in zip(("tr", "tg", "tb"), sums, strict=True):
            # a convex combination of 8-bit texels: the rounded value is in [0, 255]
            r = Signal(unsigned(8), name=f"{name}_round")
            m.d.comb += r.eq(s[2 * W:])
            out = pipe.reg(Mux(enable11, r, NO_TEXTURE), name=f"{name}12",
                           shape=unsigned(8))
            m.d.comb += getattr(self.o.payload, name).eq(out)
        return m
