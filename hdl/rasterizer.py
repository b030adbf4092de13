"""Rasterizer and attribute interpolator: setup records in, one fragment per clock out."""

from amaranth.hdl import Module, Mux, Signal, signed, unsigned
from amaranth.lib import data, stream, wiring
from amaranth.lib.wiring import In, Out

from model.formats import PLANE_ACC_BITS, PLANE_FRAG_BITS
from model.rasterizer import PLANES, RasterizerParams

__all__ = ["RASTERIZER_LATENCY", "Rasterizer"]

#: Clocks from a record's acceptance to its first fragment on ``o`` (when the emitter
#: is idle and ``o`` ready): the row is loaded, then the span.
RASTERIZER_LATENCY = 2


def held_fields(p: RasterizerParams) -> tuple[str, ...]:
    """Record fields held after the load: steps and increments, the short edges' DDA
    constants, the lower edge's start, the row count of the lower half, constants."""
    first_row = {"y_start", "rows_upper", "l_x", "l_e", "u_x", "u_e"}
    first_row |= {f"{pl}_{f}" for pl in PLANES for f in ("edge", "col")}
    return tuple(k for k in p.record_formats if k not in first_row)


def _shape(fmt):
    return signed(fmt.width) if fmt.signed else unsigned(fmt.width)


class Rasterizer(wiring.Component):
    """Scan conversion and plane interpolation of triangle setup records.

    The record format, the fill rule, the DDA and the plane arithmetic are documented in
    ``model/rasterizer.py``; ``rasterizer_model`` (closed form) and
    ``RasterizerCycleModel`` (clock by clock, handshakes included) are bit-exact to this
    unit. Everything is adds, compares and muxes: no multiplier, no memory.

    Parameters
    ----------
    pixel_bits, x_bits, err_bits, acc_bits, frag_bits, matrix_bits, material_bits : int
        See :class:`model.rasterizer.RasterizerParams` (12, 15, 32, 40, 32, 16, 3).

    Members
    -------
    i : ``In(stream.Signature(StructLayout({...})))``
        One setup record (``RasterizerParams.record_formats``: 4,836 bits at the
        defaults): ``y_start`` unsigned(pixel_bits), ``rows_upper``, ``rows_lower``
        unsigned(pixel_bits + 1), ``dir`` 1 bit; for each edge ``l``, ``u``, ``b``:
        ``x``, ``k`` signed(x_bits), ``e``, ``m``, ``md`` signed(err_bits); for each
        plane of ``PLANES``: ``edge``, ``col``, ``step``, ``dy``, ``inc0``, ``inc1``
        signed(acc_bits) (wrapping); ``a00 .. a21`` signed(matrix_bits), ``material``.
        A record must be a valid DDA (``rasterizer_model`` checks: 0 <= m < D = m - md,
        -D <= e < 0, rows within 2**pixel_bits); otherwise the output is undefined.
    state : ``In(StructLayout({"x_max": unsigned(pixel_bits)}))``
        Screen width - 1; spans are clamped to [0, x_max]. Hold it constant while
        records are in flight.
    busy : ``Out(1)``
        A record is being walked or a span emitted (low: every accepted record's
        fragments have left).
    o : ``Out(stream.Signature(StructLayout({...})))``
        One fragment per covered pixel: ``x``, ``y`` unsigned(pixel_bits); per plane
        the top frag_bits of its accumulator, signed(frag_bits) (q = q_hat 2**(F-2),
        others V_norm 2**(F-2)); ``a00 .. a21``, ``material`` of its triangle.

    Structure. A record register and a *stepper* holding one row (y, rows left in the
    half, long-edge and short-edge x and Bresenham error, and per plane the values on
    the long edge and on the clip column), and an *emitter* holding one span (x, last
    x, y, direction, per plane the running value and its step, the triangle's
    constants). Combinationally the row's span is clamped to [0, x_max] and its start
    value chosen (clip column when the long edge is off screen). The emitter sends one
    fragment per clock; in the clock it sends a span's last fragment (or when idle) it
    takes the stepper's row, and the stepper advances in that same clock (an empty row
    is skipped on its own, one per clock). ``i.ready`` is high when the stepper is idle
    or is leaving the record's last row, so a record is accepted while the emitter
    still works on the previous triangle's last span.

    Throughput: one fragment per clock while spans are non-empty: no clock is lost per
    covered pixel, per row or per triangle. Overhead: one clock per row with no covered
    pixel (inside or clamped off screen), hidden when the emitter is busy with an
    earlier span; and the first fragment of a record comes ``latency`` = 2 clocks after
    it is accepted when the emitter was idle. Measured by ``accuracy()``
    ("throughput_test") with the cycle model. ``i.ready`` depends combinationally on
    ``o.ready`` (as in every unit of the project).
    Resources at the defaults (Yosys ``stat`` after ``proc; opt``): no multiplier, no
    ROM; 54 40-bit adders (per plane: span, long edge, clip column; inc0/inc1 come
    precomputed), four 32/33-bit and six 15-bit DDA adders; flip-flops: per plane
    8 x 40 bits (held step, dy, inc0, inc1; stepper's edge and column values; emitter's
    value and step), 5,440 bits, plus the edges, counters and the triangle's
    constants: 6,415 flip-flops in all.
    """

    latency = RASTERIZER_LATENCY

    def __init__(self, *, pixel_bits=12, x_bits=15, err_bits=32, acc_bits=PLANE_ACC_BITS,
                 frag_bits=PLANE_FRAG_BITS, matrix_bits=16, material_bits=3):
        self.params = RasterizerParams(pixel_bits=pixel_bits, x_bits=x_bits,
                                       err_bits=err_bits, acc_bits=acc_bits,
                                       frag_bits=frag_bits, matrix_bits=matrix_bits,
                                       material_bits=material_bits)
        p = self.params
        self.input_layout = data.StructLayout(
            {k: _shape(f) for k, f in p.record_formats.items()})
        self.output_layout = data.StructLayout(
            {k: _shape(f) for k, f in p.fragment_formats.items()})
        self.held_layout = data.StructLayout(
            {k: _shape(p.record_formats[k]) for k in held_fields(p)})
        self.state_layout = data.StructLayout(
            {k: _shape(f) for k, f in p.state_formats.items()})
        super().__init__({
            "i": In(stream.Signature(self.input_layout)),
            "o": Out(stream.Signature(self.output_layout)),
            "state": In(self.state_layout),
            "busy": Out(1),
        })

    def elaborate(self, platform):
        m = Module()
        p = self.params
        A, F, X, E, PB = p.acc_bits, p.frag_bits, p.x_bits, p.err_bits, p.pixel_bits
        consts = list(p.constant_formats)
        x_max = self.state.x_max
        ip = self.i.payload

        # the record fields read after the load (the first row's values go straight
        # into the stepper, so they are not held)
        rec = Signal(self.held_layout, name="rec")
        # stepper: one row
        busy = Signal(name="busy")
        y = Signal(unsigned(PB), name="row_y")
        left = Signal(unsigned(p.row_bits), name="rows_left")  # in this half, incl. this
        lower = Signal(name="lower")
        xl, xs = Signal(signed(X), name="x_long"), Signal(signed(X), name="x_short")
        el, es = Signal(signed(E), name="e_long"), Signal(signed(E), name="e_short")
        acc_e = {pl: Signal(signed(A), name=f"{pl}_on_edge") for pl in PLANES}
        acc_c = {pl: Signal(signed(A), name=f"{pl}_on_col") for pl in PLANES}
        # emitter: one span
        active = Signal(name="active")
        ex = Signal(unsigned(PB), name="span_x")
        ex_end = Signal(unsigned(PB), name="span_end")
        ey = Signal(unsigned(PB), name="span_y")
        edir = Signal(name="span_dir")
        eacc = {pl: Signal(signed(A), name=f"{pl}_span") for pl in PLANES}
        estep = {pl: Signal(signed(A), name=f"{pl}_step") for pl in PLANES}
        econst = {c: Signal(_shape(f), name=f"span_{c}") for c, f in p.constant_formats.items()}

        # the current row's span, clamped to the screen (comb); x is X bits signed
        d = rec.dir
        start, end = Signal(signed(X), name="row_start"), Signal(signed(X), name="row_end")
        m.d.comb += [
            start.eq(Mux(d, Mux(xl > x_max, x_max, xl), Mux(xl < 0, 0, xl))),
            end.eq(Mux(d, Mux(xs < 0, 0, xs), Mux(xs > x_max, x_max, xs))),
        ]
        empty = Mux(d, start < end, start > end)
        use_col = Mux(d, xl > x_max, xl < 0)  # long edge off screen: start on the clip column

        e_free = Signal(name="emitter_free")
        take, advance = Signal(name="take"), Signal(name="advance")
        last = Signal(name="last_row")
        m.d.comb += [
            e_free.eq(~active | (self.o.ready & (ex == ex_end))),
            take.eq(busy & ~empty & e_free),
            advance.eq(busy & (empty | take)),
            last.eq((left == 1) & (lower | (rec.rows_lower == 0))),
            self.i.ready.eq(~busy | (advance & last)),
        ]

        # output: the emitter's registers
        op = self.o.payload
        m.d.comb += [self.o.valid.eq(active), op.x.eq(ex), op.y.eq(ey)]
        for pl in PLANES:
            m.d.comb += op[pl].eq(eacc[pl][A - F:])
        for c in consts:
            m.d.comb += op[c].eq(econst[c])

        # emitter
        with m.If(e_free):
            with m.If(take):
                m.d.sync += [active.eq(1), ex.eq(start[:PB]), ex_end.eq(end[:PB]),
                             ey.eq(y), edir.eq(d)]
                for pl in PLANES:
                    m.d.sync += [eacc[pl].eq(Mux(use_col, acc_c[pl], acc_e[pl])),
                                 estep[pl].eq(rec[f"{pl}_step"])]
                for c in consts:
                    m.d.sync += econst[c].eq(rec[c])
            with m.Else():
                m.d.sync += active.eq(0)
        with m.Elif(self.o.ready):
            m.d.sync += ex.eq(Mux(edir, ex - 1, ex + 1))
            for pl in PLANES:
                m.d.sync += eacc[pl].eq(eacc[pl] + estep[pl])  # wraps at A bits

        # stepper
        def dda(x, e, edge_k, edge_m, edge_md):
            """Bresenham step: (x', e', carry); e + m >= 0 carries one more pixel."""
            t = Signal(signed(E + 1), name=f"{x.name}_t")
            m.d.comb += t.eq(e + edge_m)
            carry = t >= 0
            return (x + edge_k + carry, Mux(carry, e + edge_md, t), carry)

        with m.If(self.i.valid & self.i.ready):
            has_upper = ip.rows_upper != 0
            m.d.sync += [
                *(rec[k].eq(ip[k]) for k in held_fields(p)),
                busy.eq((ip.rows_upper != 0) | (ip.rows_lower != 0)),
                y.eq(ip.y_start),
                lower.eq(~has_upper),
                left.eq(Mux(has_upper, ip.rows_upper, ip.rows_lower)),
                xl.eq(ip.l_x), el.eq(ip.l_e),
                xs.eq(Mux(has_upper, ip.u_x, ip.b_x)), es.eq(Mux(has_upper, ip.u_e, ip.b_e)),
            ]
            for pl in PLANES:
                m.d.sync += [acc_e[pl].eq(ip[f"{pl}_edge"]), acc_c[pl].eq(ip[f"{pl}_col"])]
        with m.Elif(advance):
            with m.If(last):
                m.d.sync += busy.eq(0)
            with m.Else():
                xl_n, el_n, carry = dda(xl, el, rec.l_k, rec.l_m, rec.l_md)
                m.d.sync += [y.eq(y + 1), xl.eq(xl_n), el.eq(el_n)]
                for pl in PLANES:
                    inc = Mux(carry, rec[f"{pl}_inc1"], rec[f"{pl}_inc0"])
                    m.d.sync += [acc_e[pl].eq(acc_e[pl] + inc),
                                 acc_c[pl].eq(acc_c[pl] + rec[f"{pl}_dy"])]
                with m.If((left == 1) & ~lower):  # into the lower half: its edge starts
                    m.d.sync += [lower.eq(1), left.eq(rec.rows_lower),
                                 xs.eq(rec.b_x), es.eq(rec.b_e)]
                with m.Else():
                    xs_n, es_n, _ = dda(xs, es, Mux(lower, rec.b_k, rec.u_k),
                                        Mux(lower, rec.b_m, rec.u_m),
                                        Mux(lower, rec.b_md, rec.u_md))
                    m.d.sync += [left.eq(left - 1), xs.eq(xs_n), es.eq(es_n)]
        m.d.comb += self.busy.eq(busy | active)
        return m
