"""Perspective correction: A = (A q) / q per fragment, with one shared normalising shift."""

import operator
from functools import reduce

from amaranth.hdl import Cat, Const, Module, Mux, Signal, signed, unsigned
from amaranth.lib import data, stream, wiring
from amaranth.lib.wiring import In, Out

from hdl.formats import round_shift_parts, saturate, shape_of
from hdl.pipeline import StallPipeline
from hdl.reciprocal import (
    COARSE_GROUP_BITS,
    RECIPROCAL_LATENCY,
    coarse_shift_groups,
    leading_zeros,
    reciprocal_stages,
)
from model.formats import PLANE_FRAG_BITS, Fixed
from model.perspective import AQ_BITS, ATTR_PLANES, OUTPUT_FIELDS, PerspectiveParams
from model.rasterizer import PLANE_ATTRIBUTE, PLANE_FORMAT
from model.scene import ATTRIBUTES

__all__ = ["PERSPECTIVE_LATENCY", "Perspective"]

#: Fields passed through unchanged.
PASS_FIELDS = ("x", "y", "a00", "a10", "a20", "a01", "a11", "a21", "material")

#: The 18-bit (A q) operand, saturated (only AQn ~ +2**M rounds up to +2**17).
AQ_FORMAT = Fixed(AQ_BITS, 0, True)

#: Clocks from a rasterizer fragment to its WC fragment.
PERSPECTIVE_LATENCY = 13

#: Registers of the clamp's bounds +-Qc, each for a share of the 17 planes.
FANOUT_COPIES = 4

#: The normalising shift's low lz bits, its count within an 8-bit group, applied a clock
#: after the multiples of 8 (stage 4).
SPLIT_SHIFT_BITS = COARSE_GROUP_BITS


def _delay_group(pipe, values: dict, cycles: int, name: str) -> dict:
    """``pipe.delay`` of several values as one concatenated word per stage."""
    word = pipe.delay(Cat(*values.values()), cycles, name=name)
    out, pos = {}, 0
    for k, v in values.items():
        w = len(v)
        out[k] = word[pos:pos + w].as_signed() if v.shape().signed else word[pos:pos + w]
        pos += w
    return out


class Perspective(wiring.Component):
    """Perspective ("homogeneous") correction of a rasterizer fragment into a WC fragment.

    The contract, the formats and the measured error are documented in
    ``model/perspective.py``, whose ``perspective_model`` is bit-exact to this unit.

    Parameters
    ----------
    frag_bits : int
        F, bits of q and of each plane on input (default ``PLANE_FRAG_BITS``, 32, the
        rasterizer's).
    pixel_bits, matrix_bits, material_bits : int
        Pass-through widths (12, 16, 3).
    recip_width, recip_frac, recip_index_bits, recip_guard_bits : int
        The embedded reciprocal divider (24, 17, 9, 5; ``model/reciprocal.py``).

    Members
    -------
    i : ``In(stream.Signature(StructLayout({...})))``
        ``x``, ``y``: unsigned(pixel_bits); ``q`` and the planes ``depth, u, v, s, t,
        nx, ny, nz, ex, ey, ez, px, py, pz, cr, cg, cb``: signed(F), q = q_hat 2**(F-2)
        (q_hat in (0, 1]), plane = V_norm 2**(F-2) (S1.(F-2), |V_norm| <= 1 in range);
        ``a00 .. a21``: signed(matrix_bits) (BUMP_MATRIX); ``material``.
        Every code is legal: q <= 0 gives 0 for every homogeneous plane and sets
        ``persp_clamped``; |plane| > q (|V_norm| > 1) is clamped to +-q (flag).
    state : ``In(StructLayout({texcoord, bumpcoord, normal, eye, light, color, depth:
        unsigned(1)}))``
        Per-frame interpolation mode of each attribute, 1 = homogeneous (divide by q),
        0 = linear (the plane is the value). It steers stages 1 to 10, so it must be
        held constant while fragments are in flight (change it between frames).
    o : ``Out(stream.Signature(StructLayout({...})))``
        ``x``, ``y``; ``depth`` unsigned 24 (DEPTH UQ0.24); ``u, v, s, t`` signed 18
        (TEXCOORD S4.13); ``nx .. ez`` signed 16 (VECTOR S1.14); ``px, py, pz`` signed
        18 (POSITION S9.8); ``cr, cg, cb`` unsigned 12 (COLOR UQ1.11); ``a00 .. a21``,
        ``material`` (passed through); ``persp_clamped``: some field saturated to its
        format, a plane was clamped to +-q, or q <= 0 in a homogeneous plane.

    Pipeline (widths at the defaults, M = F - 1 = 31; per plane, one register chain
    carries the homogeneous or the linear value, as the state says)::

        0  Qc = max(q, 0) (31 unsigned), g = its leading all-zero 8-bit groups, comb.
        1  Qc << 8 g; each homogeneous plane's compares with +-Qc
        2  lz = 8 g + the leading zeros of (Qc << 8 g)'s top 7 bits (0..31);
           Qn = Qc << lz; Qr = Qn[7:31] (24 unsigned); homogeneous planes clamped to
           [-Qc, Qc] (32 signed)
        3  plane << 8 g
        4  AQn = plane << lz (32 signed, no overflow: |AQn| <= Qn < 2**31); the
           rounding's kept bits and carry of the mode's value (below)
      5, 6 homogeneous: aqn = round_shift(AQn, 14) saturated to 18 signed; linear: the
           result, round_shift(plane, 30 - (w - s)) saturated     | 3-8: reciprocal of
           (both wait to stage 8, 25 signed at most)             | Qr: mant UQ1.17,
     9, 10 aqn * mant: 18 signed x 18 unsigned -> 36 signed, a    | shift
           MULT18X18D with its input and output registers (``pipe.mul``); the flags
           of stages 1-6 ORed
    11, 12 round_shift by 34 - (w - s) (one less if shift = 23): the kept bits and
           the rounding carry, then their sum (``round_shift_parts``) and whether it
           saturates
       13  saturate; or the linear result; OR of all flags

    Latency 13 clocks; throughput one fragment per clock when ``o`` is not stalled.
    Resources at the defaults: 17 18x18 multipliers plus the divider's 14x14, the
    divider's 512 x 36-bit ROM (19,456 bits), one leading-zero count (of 4 groups of 8
    bits, then within the top group), 18 barrel shifters (q and the 17 planes, 32 bits
    by 0..31), 8,037 flip-flops at f3a033a (Yosys ``stat`` after ``proc; opt``, the
    products' registers counted as in the behavioural twins). Timing: see README
    "Synthesis and timing" (``stage_perspective``).
    """

    latency = PERSPECTIVE_LATENCY

    def __init__(self, *, frag_bits=PLANE_FRAG_BITS, pixel_bits=12, matrix_bits=16,
                 material_bits=3, recip_width=24, recip_frac=17, recip_index_bits=9,
                 recip_guard_bits=5):
        self.params = PerspectiveParams(
            frag_bits=frag_bits, pixel_bits=pixel_bits, matrix_bits=matrix_bits,
            material_bits=material_bits, recip_width=recip_width, recip_frac=recip_frac,
            recip_index_bits=recip_index_bits, recip_guard_bits=recip_guard_bits)
        p = self.params
        self.input_layout = data.StructLayout(
            {k: shape_of(f) for k, f in p.input_formats.items()})
        self.output_layout = data.StructLayout(
            {k: shape_of(p.output_formats[k]) for k in OUTPUT_FIELDS})
        self.state_layout = data.StructLayout({a: unsigned(1) for a in ATTRIBUTES})
        super().__init__({
            "i": In(stream.Signature(self.input_layout)),
            "o": Out(stream.Signature(self.output_layout)),
            "state": In(self.state_layout),
        })

    def elaborate(self, platform):
        m = Module()
        p = self.params
        M, F, Wr = p.mag_bits, p.frag_bits, p.recip_width
        pipe = StallPipeline(m, self.i, self.o, self.latency, platform=platform)
        ip = self.i.payload

        # 0: q's magnitude (q <= 0 is "no reciprocal"), g = the count of its leading
        # all-zero groups of 8 bits (from the top; the last may be shorter), and the
        # magnitude shifted left by 8 g. The whole leading-zero count (a 31-bit priority
        # encoder) before the planes' copies of it was the stage's limit (ad59510, seed 3:
        # 7 LUT4, 6.58 ns); g is an OR per group and a 4-way priority.
        group = 1 << SPLIT_SHIFT_BITS
        qc0 = Signal(unsigned(M), name="qc0")
        qneg0, qpos0 = ip.q[-1], ip.q[:M]
        m.d.comb += qc0.eq(Mux(qneg0, 0, qpos0))
        qcc0, g0 = coarse_shift_groups(m, qc0, name="qcc0")
        qcc1 = pipe.reg(qcc0, name="qcc1")
        # 1: lz = 8 g + fine: the leading one of Qc << 8 g is in its top 8 bits (or Qc =
        # 0), so fine is the leading zeros of its top 7 (7 when only the 8th is set).
        # (For Qc = 0, lz = 8 (groups - 1) + 7, which is not M at every width; no result
        # depends on lz then: Qn = 0, and every homogeneous plane is clamped to 0.)
        fine1 = leading_zeros(m, qcc1[M - group + 1:], name="fine1")
        assert len(fine1) == SPLIT_SHIFT_BITS
        # 2: Qn = Qc << lz (< 2**M); the divider takes its top Wr bits
        qn2 = Signal(unsigned(M), name="qn2_comb")
        m.d.comb += qn2.eq((qcc1 << fine1)[:M])
        qr2 = pipe.reg(qn2[M - Wr:], name="qr2")
        # 3..8: 1/Qr ~= mant 2**-(Fr + shift)
        # (Qr has its top bit set, or is 0: the divider need not normalise it again)
        # (one register of the mantissa for the 17 products: in FANOUT_COPIES registers,
        # their loads from the divider's last carry chain were the limit, 6870b5f, seed
        # 1: 171.6 MHz against 208.7 at 5386915, 5.83 ns)
        mant8, shift8, _ = reciprocal_stages(m, pipe, qr2, p.recip, prefix="recip",
                                             normalized=True)
        low10 = pipe.delay(shift8 == Wr - 1, 2, name="low")  # shift is Wr or Wr - 1
        # Qc = 0 iff the top group of Qc << 8 g is 0: an OR of 8 register bits (Qc's
        # compare with 0 out of q's register, a carry chain, was the stage's limit at
        # 1a5fdbd, seed 1, 5.58 ns)
        zero2 = pipe.reg(~qcc1[M - group:].any(), name="zero2")
        zero12 = pipe.delay(zero2, 10, name="zero")

        # 4: of AQn = plane << lz, stage 5 rounds away the low `drop` bits: its result
        # depends on the bits below the half bit only through "are they all zero" (the
        # tie of a negative AQn). So only AQn's bits from the half bit up are shifted,
        # and those below it are one sticky bit: the OR of the plane's bits
        # [0, drop - 1 - lz), under a mask shared by every plane (the OR at stage 3).
        drop = M - (AQ_BITS - 1)
        low_maskc1 = pipe.reg(((1 << (drop - 1)) - 1) >> (g0 * group), name="low_maskc1",
                              shape=unsigned(drop - 1))
        low_mask2 = pipe.reg(low_maskc1 >> fine1, name="low_mask2", shape=unsigned(drop - 1))
        # the bounds +-Qc, each in FANOUT_COPIES registers for a share of the planes (one
        # register's fan-out to the 17 planes' clamps was the stage's limit, 5aef307,
        # router2, seed 3: nqc1 into a plane's v2, 6.90 ns, 6.15 of it routing); the
        # shift counts each in one register that the planes' copies take (a copy a
        # clock later, 0 for a linear plane)
        qc1s = [pipe.reg(qc0, name=f"qc1_{k}", keep=True) for k in range(FANOUT_COPIES)]
        # (-Qc as the negation of q's low bits, no multiplexer before its carry chain:
        # with it, the limit was q's sign through that multiplexer into the chain,
        # 6870b5f, seed 2: 5.53 ns. For q < 0 the value is not -Qc = 0, and no output
        # depends on it then: every homogeneous plane is 0 and flagged, zero12.)
        nqc1s = [pipe.reg(-qpos0, name=f"nqc1_{k}", shape=signed(M + 1), keep=True)
                 for k in range(FANOUT_COPIES)]
        g1 = pipe.reg(g0, name="g1")
        fine2 = pipe.reg(fine1, name="fine2")

        # stages 1-6, per plane
        hom = {pl: self.state[PLANE_ATTRIBUTE[pl]] for pl in ATTR_PLANES}
        v6, flag6 = {}, {}
        for n, pl in enumerate(ATTR_PLANES):
            fmt = PLANE_FORMAT[pl]
            aq = ip[pl]
            share = n * FANOUT_COPIES // len(ATTR_PLANES)
            qc1, nqc1 = qc1s[share], nqc1s[share]
            # 1, 2: homogeneous: clamp to [-Qc, Qc] (|V_norm| <= 1; -Qc is M+1 bits
            # signed); linear: the plane as it is. One register chain serves both modes.
            # Each bound is the sign of one sum, not a compare behind a negation (two
            # carry chains in series), and compares with q itself, not behind q's sign
            # mux: qc0 = 0 when q < 0. The compares into registers at 1, the choice at 2
            # (the compare, then the choice, in one clock was the stage's limit at
            # 3a8bde2, seeds 1 and 3: 6.39 and 6.34 ns from q)
            hi1 = pipe.reg(Mux(qneg0, aq > 0, (qpos0 - aq)[-1]), name=f"{pl}_hi1")
            lo1 = pipe.reg(Mux(qneg0, aq[-1], (aq + qpos0)[-1]), name=f"{pl}_lo1")
            aq1 = pipe.reg(aq, name=f"{pl}_aq1")
            v2 = pipe.reg(Mux(hom[pl] & hi1, qc1, Mux(hom[pl] & lo1, nqc1, aq1)),
                          name=f"{pl}_v2", shape=signed(F))
            pre2 = pipe.reg(hom[pl] & (hi1 | lo1), name=f"{pl}_pre2")
            # 3, 4: homogeneous: the same shift as q; |AQn| <= Qn < 2**M fits F bits
            # signed. Its bits [drop - 1, F) by a shifter of the largest step first (each
            # step then needs fewer of its input bits), over two clocks: by 8 g at 3, by
            # fine at 4 (one clock of five mux levels behind one lz register's fanout to
            # 17 shifters was the stage's limit). The bits below as the sticky bit.
            # Each plane has its own copies of g and fine, 0 for a linear plane (which
            # then passes unshifted to stage 4): no one register drives all 17 shifters.
            g_pl2 = pipe.reg(Mux(hom[pl], g1, 0), name=f"{pl}_g2")
            shifted = v2
            for b in reversed(range(len(g_pl2))):
                shifted = Mux(g_pl2[b], shifted << (group << b), shifted)[:F]
            v3 = pipe.reg(shifted, name=f"{pl}_v3", shape=signed(F))
            # the sticky bit at 3, from registers (at 4, behind a register of the low
            # bits, it was the stage's limit at 1a5fdbd, seed 3: 4 LUT4, 5.36 ns)
            sticky3 = pipe.reg((v2[:drop - 1] & low_mask2).any(), name=f"{pl}_sticky3")
            pre3 = pipe.reg(pre2, name=f"{pl}_pre3")
            fine_pl3 = pipe.reg(Mux(hom[pl], fine2, 0), name=f"{pl}_fine3")
            shifted = v3
            for b in reversed(range(SPLIT_SHIFT_BITS)):
                shifted = Mux(fine_pl3[b], shifted << (1 << b), shifted)[:F]
            aqn = Cat(sticky3, Const(0, drop - 2), shifted[drop - 1:F]).as_signed()
            # 4: the rounding's two halves (``round_shift_parts``), the mode's chosen
            # here: homogeneous: round_shift(aqn, drop), whose bits below the half bit
            # are the sticky bit and zeros; linear: round_shift(plane, linear_shift)
            ls = p.linear_shift(pl)
            lin_kept, lin_carry = (round_shift_parts(v3, ls) if ls
                                   else (v3 << 1, Const(0, 1)))
            kept4 = pipe.reg(Mux(hom[pl], aqn.shift_right(drop - 1), lin_kept),
                             name=f"{pl}_kept4", shape=signed(F + 1))
            carry4 = pipe.reg(Mux(hom[pl], ~aqn[-1] | aqn[0], lin_carry), name=f"{pl}_carry4")
            pre4 = pipe.reg(pre3, name=f"{pl}_pre4")
            # 5, 6: homogeneous: the 18-bit operand (only AQn ~ +2**M rounds up to
            # +2**17); linear: the result, rounded once and saturated to the format: the
            # rounding's sum (one carry chain from registers) at 5, the saturation
            # (LUTs) at 6
            r5 = pipe.reg((kept4 + carry4).shift_right(1), name=f"{pl}_r5", shape=signed(F))
            pre5 = pipe.reg(pre4, name=f"{pl}_pre5")
            aqn6, _ = saturate(m, r5, AQ_FORMAT, f"{pl}_aqn5")
            lin_v, lin_over = saturate(m, r5, fmt, f"{pl}_lin5")
            v6[pl] = pipe.reg(Mux(hom[pl], aqn6, lin_v), name=f"{pl}_v6",
                              shape=signed(max(AQ_BITS, fmt.width + 1)))
            flag6[pl] = pipe.reg(Mux(hom[pl], pre5, lin_over), name=f"{pl}_flag6")
        # 6 -> 8 (values) and 6 -> 9 (flags) while the divider works: each group waits
        # as one word per stage (the same registers as one chain per plane)
        wait = 2 + RECIPROCAL_LATENCY - 6  # the operand waits from stage 6 to stage 8
        assert wait >= 0
        v8 = _delay_group(pipe, v6, wait, "v")
        flag9 = _delay_group(pipe, flag6, wait + 1, "flag")

        # the earlier flags, ORed while the product is formed (stage 10), wait to 12
        early12 = pipe.delay(pipe.reg(reduce(operator.or_, flag9.values()), name="early10"),
                             2, name="early")

        # stages 9-12, per plane
        overs = []
        results = {}
        for pl in ATTR_PLANES:
            fmt = PLANE_FORMAT[pl]
            # 9, 10: (A q) * (1/q), 18 signed x 18 unsigned, in a DSP block with its
            # input and output registers; the linear result waits
            prod10 = pipe.mul(v8[pl][:AQ_BITS].as_signed(), mant8, name=f"{pl}_prod10")
            lin12 = pipe.delay(v8[pl][:fmt.width], 4, name=f"{pl}_lin")
            # 11, 12: round to the format (shift k, or k - 1 when the divider's shift is
            # Wr - 1; one rounding: 2 prod / 2**k is prod / 2**(k-1), ties included):
            # the kept bits and the carry (an OR of the low bits) by the DSP's output,
            # their sum in the next clock
            k = p.product_shift(pl)
            kept, carry = round_shift_parts(Mux(low10, prod10 << 1, prod10), k)
            kept11 = pipe.reg(kept, name=f"{pl}_kept11")
            carry11 = pipe.reg(carry, name=f"{pl}_carry11")
            total = (kept11 + carry11).shift_right(1)
            rounded = Signal(total.shape(), name=f"{pl}_rounded11")
            m.d.comb += rounded.eq(total)
            rounded12 = pipe.reg(rounded, name=f"{pl}_rounded12")
            # whether it saturates, registered with it: the 17 planes' tests and their OR
            # in one clock into the flag were the stage's limit (3a8bde2, seed 2: 5 LUT4,
            # 6.72 ns)
            _, over = saturate(m, rounded, fmt, f"{pl}_sat11")
            over12 = pipe.reg(over, name=f"{pl}_over12")
            # 13: saturate; q <= 0 gives 0 (not flagged as a saturation: zero12 is)
            hom_v, _ = saturate(m, Mux(zero12, 0, rounded12), fmt, f"{pl}_hom12")
            results[pl] = pipe.reg(Mux(hom[pl], hom_v, lin12), name=f"{pl}_out13",
                                   shape=shape_of(fmt))
            overs.append(hom[pl] & (over12 | zero12))
        clamped13 = pipe.reg(reduce(operator.or_, overs, early12), name="clamped13")

        op = self.o.payload
        for pl in ATTR_PLANES:
            m.d.comb += op[pl].eq(results[pl])
        passed = _delay_group(pipe, {k: ip[k] for k in PASS_FIELDS}, self.latency, "side")
        for k in PASS_FIELDS:
            m.d.comb += op[k].eq(passed[k])
        m.d.comb += op.persp_clamped.eq(clamped13)
        return m
