"""Bump engine: N' = N + A (du, dv), the perturbation read from a four-bank bump map."""

from amaranth.hdl import Cat, Module, Mux, Signal, signed, unsigned
from amaranth.lib import data, stream, wiring
from amaranth.lib.wiring import In, Out

from hdl.formats import round_shift_parts, saturate
from hdl.pipeline import StallPipeline
from hdl.texture_sampler import (
    FILTER_STAGES,
    bilinear_fetch,
    map_read_port,
    state_layout,
    wrap_coordinate,
)
from model.bump import MATRIX_FIELDS, NORMAL_FIELDS, BumpParams

__all__ = ["BUMP_LATENCY", "BumpEngine"]

#: Clocks from the fragment to N': 1 coordinate, FILTER_STAGES read and filter (D
#: registered), 2 matrix products (a MULT18X18D's registers), 1 sum of the products,
#: 1 N added, 1 rounding, 1 saturation.
BUMP_LATENCY = 1 + FILTER_STAGES + 6


class BumpEngine(wiring.Component):
    """Bump mapping, N' = N + A (du, dv)^T with (du, dv) from a bump map.

    The contract (addressing, filtering, the one rounding, saturation, memory
    organisation) and the measured error are documented in ``model/bump.py``; the unit
    is bit-exact with ``bump_model``.

    Parameters
    ----------
    coord_width, coord_frac : int
        Format of s and t (default 18, 13: TEXCOORD S4.13).
    map_width, map_height : int
        Bump-map texels, powers of two in [2, 2**(coord_frac - 1)] (default 256 x 256).
    subtexel_bits : int
        Most bilinear weight bits, in [1, 5] (default 5); Wb = min(subtexel_bits,
        coord_frac - log2(max(map_width, map_height))).
    vector_frac, matrix_frac : int
        F of N and N' (S1.F) and M of A (S1.M), each in [8, 16] (default 14, 14).

    Members
    -------
    i : ``In(stream.Signature(StructLayout({"s", "t": signed(coord_width),
        "nx", "ny", "nz": signed(F+2), "a00", "a10", "a20", "a01", "a11", "a21":
        signed(M+2), "material": unsigned(3)})))``
        Every code is legal (the map wraps; N' saturates).
    o : ``Out(stream.Signature(StructLayout({"nx", "ny", "nz": signed(F+2),
        "bump_clamped": unsigned(1)})))``
        N' in S1.F, each component saturated to [-2, 2 - 2**-F]; ``bump_clamped`` = 1
        when any of them saturated. A material without a bump map passes N unchanged
        with ``bump_clamped`` = 0.
    state : ``In(ArrayLayout(StructLayout({"enable": 1, "bilinear": 1}), 8))``
        Per-frame table, row = material index: the material has a bump map; bilinear (1)
        or nearest (0). Read as a fragment enters (stage 0).
    banks : ``Out(map_read_port(A, 16)).array(4)``, A = log2(map_width * map_height / 4)
        The four parity banks' read ports: bank px + 2 py holds the texels (i, j) with
        i mod 2 = px, j mod 2 = py at address Cat(i >> 1, j >> 1); word du | dv << 8
        (int8 each; ``model.bump.bump_banks``). ``en`` is the pipeline enable, so the
        read data holds while the unit is stalled.

    Latency 18 clocks (1 coordinate; 2 bank read; 3 x differences; 4-6 x products; 7 x
    sums; 8 y difference; 9-11 y products; 12 y sums D; 13-14 a x D; 15 the two
    products' sum; 16 N added; 17 rounding; 18 saturation, N for no bump map: at most
    one carry chain between two registers); throughput one fragment per clock when ``o`` is
    not stalled.
    Resources: twelve multipliers: filter 4 of 9 x Wb and 2 of (9 + Wb) x Wb (signed x
    unsigned: 9x5 and 14x5 at the defaults, in the fabric as adder trees,
    ``StallPipeline.product``), matrix 6 of (M + 2) x (8 + 2 Wb) signed (16x18, six
    MULT18X18D with their own registers); three (M + 11 + 2 Wb)-bit sums of three terms
    (35 bits: the two products, then N above the G - F low bits) and their rounding;
    no ROM; the map is 4 banks of W H / 4 words x 16 bits outside the unit
    (1,048,576 bits at 256 x 256).
    """

    latency = BUMP_LATENCY

    def __init__(self, *, coord_width=18, coord_frac=13, map_width=256, map_height=256,
                 subtexel_bits=5, vector_frac=14, matrix_frac=14):
        self.params = BumpParams(coord_width=coord_width, coord_frac=coord_frac,
                                 map_width=map_width, map_height=map_height,
                                 subtexel_bits=subtexel_bits, vector_frac=vector_frac,
                                 matrix_frac=matrix_frac)
        p = self.params
        vec = signed(p.vector_format.width)
        self.input_layout = data.StructLayout(
            {"s": signed(p.coord_width), "t": signed(p.coord_width)}
            | dict.fromkeys(NORMAL_FIELDS, vec)
            | dict.fromkeys(MATRIX_FIELDS, signed(p.matrix_format.width))
            | {"material": unsigned(3)})
        self.output_layout = data.StructLayout(
            dict.fromkeys(NORMAL_FIELDS, vec) | {"bump_clamped": unsigned(1)})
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
        iu, fu = wrap_coordinate(m, pay.s, frac=p.coord_frac, size_bits=p.nx,
                                 weight_bits=W, bilinear=mat.bilinear, name="s")
        jv, fv = wrap_coordinate(m, pay.t, frac=p.coord_frac, size_bits=p.ny,
                                 weight_bits=W, bilinear=mat.bilinear, name="t")
        i1, j1 = pipe.reg(iu, name="i1"), pipe.reg(jv, name="j1")
        fx1, fy1 = pipe.reg(fu, name="fx1"), pipe.reg(fv, name="fy1")

        # 2-12: read and filter du (bits 0-7) and dv (8-15), signed: D_c exact at
        # 7 + 2 Wb fraction bits, |D_c| <= 2**(7 + 2 Wb): 8 + 2 Wb bits signed
        sums = bilinear_fetch(m, pipe, self.banks, i1, j1, fx1, fy1, nx=p.nx, ny=p.ny,
                              weight_bits=W, channels=[(0, True), (8, True)], prefix="filt")
        stage_d = 1 + FILTER_STAGES
        d = [pipe.reg(s, name=f"d{c}_{stage_d}", shape=signed(p.perturbation_bits))
             for c, s in enumerate(sums)]
        a = {k: pipe.delay(getattr(pay, k), stage_d, name=k) for k in MATRIX_FIELDS}

        # 13-14: a_rc x D_c, (M + 2) x (8 + 2 Wb) signed (16x18), exact in M + 10 + 2 Wb
        # bits, in the MULT18X18D's registers
        prod = {k: pipe.mul(a[k], d[int(k[2])], name=f"p{k[1:]}", shape=signed(p.product_bits))
                for k in MATRIX_FIELDS}
        stage_p = stage_d + 2
        n_p = [pipe.delay(getattr(pay, k), stage_p, name=k) for k in NORMAL_FIELDS]
        enable_p = pipe.delay(mat.enable, stage_p, name="enable")

        # 15-16: S_r = N_r 2**(G - F) + a_r0 D_0 + a_r1 D_1, exact, |S_r| <= 6: G + 4 bits.
        # The products' sum, then N added above the G - F bits it does not reach: two
        # carry chains (a three-operand sum is an adder tree in LUTs), one a clock
        sums16, below16 = [], []
        rb = p.round_bits
        for r in range(3):
            pp = pipe.reg(prod[f"a{r}0"] + prod[f"a{r}1"], name=f"pp{r}_15",
                          shape=signed(p.product_bits + 1))
            n15 = pipe.reg(n_p[r], name=f"{NORMAL_FIELDS[r]}_15")
            sums16.append(pipe.reg(Cat(pp[:rb], (pp >> rb) + n15), name=f"sum{r}_16",
                                   shape=signed(p.sum_bits)))
            # the rounding's low bits are pp's: their OR a clock ahead (round_shift_parts)
            below16.append(pipe.reg(pp[:rb - 1].any(), name=f"below{r}_16"))
        n17 = [pipe.delay(n, 3, name=f"{k}_17") for n, k in zip(n_p, NORMAL_FIELDS,
                                                                   strict=True)]
        enable17 = pipe.delay(enable_p, 3, name="enable17")

        # 17: the one rounding (G - F bits, ties away from zero) to F + 4 bits signed: a
        # carry chain over the kept bits (hdl.formats.round_shift_parts)
        fmt = p.vector_format
        rnd17 = []
        for r, name in enumerate(NORMAL_FIELDS):
            kept, _ = round_shift_parts(sums16[r], rb)
            carry = ~sums16[r][-1] | below16[r]
            rnd17.append(pipe.reg((kept + carry).shift_right(1), name=f"{name}_round17",
                                  shape=signed(fmt.width + 2)))

        # 18: saturation to S1.F (hdl.formats: LUTs), and N itself without a bump map
        clamped = []
        for r, name in enumerate(NORMAL_FIELDS):
            sat, over = saturate(m, rnd17[r], fmt, name=f"{name}_sat")
            out = pipe.reg(Mux(enable17, sat, n17[r]), name=f"{name}_18",
                           shape=signed(fmt.width))
            m.d.comb += getattr(self.o.payload, name).eq(out)
            clamped.append(over)
        flag = Signal(name="clamped")
        m.d.comb += flag.eq(enable17 & (clamped[0] | clamped[1] | clamped[2]))
        m.d.comb += self.o.payload.bump_clamped.eq(pipe.reg(flag, name="bump_clamped18"))
        return m
