"""Cube sampler: direction -> face, arctan-corrected coordinates, bilinear texel colour."""

from amaranth.hdl import Module, Mux, Signal, signed, unsigned
from amaranth.lib import data, stream, wiring
from amaranth.lib.wiring import In, Out

from hdl.arctan import arctan_latency, arctan_stages
from hdl.cube_face import CUBE_FACE_LATENCY, CubeFaceSelector
from hdl.pipeline import StallPipeline
from hdl.texture_sampler import (
    FILTER_STAGES,
    bilinear_fetch,
    map_read_port,
    state_layout,
)
from model.cube_sampler import BLACK, CubeSamplerParams

__all__ = ["CUBE_SAMPLER_LATENCY", "CubeSampler", "cube_coordinate"]

#: Clocks of the arctan ROMs here, their tables' address from registers
#: (``arctan_stages(address_register=True)``).
CUBE_ARCTAN_LATENCY = arctan_latency(address_register=True)

#: Clocks from the direction to the colour: face selector 14, arctan 6, 1 coordinate,
#: then the filter.
CUBE_SAMPLER_LATENCY = CUBE_FACE_LATENCY + CUBE_ARCTAN_LATENCY + 1 + FILTER_STAGES


def cube_coordinate(m, a, *, frac: int, size_bits: int, weight_bits: int, bilinear,
                    name: str):
    """Texel index and weight on a face from a corrected coordinate a' (S1.C code).

    Returns ``(i0, f)`` (combinational): for ``bilinear`` the clamped footprint's first
    texel and weight, else the nearest texel and 0 (see ``model/cube_sampler.py``).
    """
    C, mb, W = frac, size_bits, weight_bits
    F = C + 1 - mb          # fraction bits of x = (a' + 1)/2 S - 0.5
    r = F - W
    size = 1 << mb
    top = (size - 1) << F   # x = S - 1, the last texel centre
    offset = (1 << C) - (1 << (F - 1))          # X = a' + offset
    half = (1 << (r - 1)) if r else 0
    # One carry chain from a' to the index: the clamp's compares are on a' against
    # constants (X < 0, X > top), beside the offset-and-round sum, not on that sum.
    # Rounding half up commutes with the clamp: 0 rounds to 0, and top's low F >= r bits
    # are zero, so top + half rounds to top >> r.
    # a' in [-2**C, 2**C] (C + 2 bits signed) plus a constant: C + 3 bits signed
    xh = Signal(signed(C + 3), name=f"{name}_xh")
    m.d.comb += xh.eq(a + (offset + half))
    below = Signal(name=f"{name}_below")
    above = Signal(name=f"{name}_above")
    m.d.comb += [below.eq(a < -offset), above.eq(a > top - offset)]
    xr = Signal(unsigned(mb + W), name=f"{name}_xr")  # clamped to [0, (S-1) 2**W]
    m.d.comb += xr.eq(Mux(below, 0, Mux(above, top >> r, xh[r:r + mb + W])))
    # nearest: floor((a' + 1)/2 S) = (a' + 2**C) >> F in [0, S]; S (a' = +1.0) -> S - 1
    near = Signal(unsigned(C + 2), name=f"{name}_near")
    m.d.comb += near.eq(a + (1 << C))
    i0 = Signal(unsigned(mb), name=f"{name}_i0")
    f = Signal(unsigned(W), name=f"{name}_f")
    m.d.comb += [
        i0.eq(Mux(bilinear, xr[W:], Mux(near[C + 1], size - 1, near[F:C + 1]))),
        f.eq(Mux(bilinear, xr[:W], 0)),
    ]
    return i0, f


class CubeSampler(wiring.Component):
    """Cube-map lookup: direction -> (r, g, b), for the environment, diffuse or specular
    cube (three instances of this unit).

    The contract (face selection, arctan correction, clamped texel coordinate, filter,
    zero vector, memory organisation) and the measured error are documented in
    ``model/cube_sampler.py``; the unit is bit-exact with ``cube_sampler_model``.

    Parameters
    ----------
    role : str
        "environment" (default): inputs ``rx, ry, rz``, outputs ``er, eg, eb``;
        "specular": ``rx, ry, rz`` -> ``sr, sg, sb``; "diffuse": ``nx, ny, nz`` ->
        ``dr, dg, db`` (N' sign-extended to ``in_width``, or ``in_width=16``).
    in_width : int
        Bits of each signed direction component, in [4, 18] (default 18, RAY_MANT).
    coord_frac : int
        C of the face coordinates and the arctan ROM (S1.C), in [6, 16] (default 14).
    face_size : int
        Texels along a face side, a power of two in [2, 2**min(C, 12)] (default 128).
    subtexel_bits : int
        Most bilinear weight bits, in [1, 9] (default 8); Wb = min(subtexel_bits,
        C + 1 - log2(face_size)) (8 at the defaults).

    Members
    -------
    i : ``In(stream.Signature(StructLayout({<3 input fields>: signed(in_width),
        "material": unsigned(3)})))``
        Any direction (only ratios matter; the block exponent of R is not needed).
    o : ``Out(stream.Signature(StructLayout({<3 output fields>: unsigned(8)})))``
        UQ0.8 colour; black (0, 0, 0) for a disabled material and for the zero vector.
    state : ``In(ArrayLayout(StructLayout({"enable": 1, "bilinear": 1}), 8))``
        Per-frame table, row = material index. Read as a fragment enters (stage 0).
    banks : ``Out(map_read_port(2 (m - 1) + 3, 24)).array(4)``, m = log2(face_size)
        The four parity banks' read ports, the six faces stacked: bank px + 2 py holds
        texel (i, j) of face f with i mod 2 = px, j mod 2 = py at address
        Cat(i >> 1, j >> 1, f), depth 6 (S/2)**2; word r | g << 8 | b << 16
        (``model.cube_sampler.cube_banks``). ``en`` is the pipeline enable.

    Latency 32 clocks: 1-14 the cube-face selector, 15-20 the arctan ROMs (s and t; their
    tables' address from a register, ``arctan_stages(address_register=True)``), 21 texel
    coordinate (one carry chain), 22 bank read, 23 x differences, 24-26 x products,
    27 x sums, 28 y difference, 29-31 y products, 32 y sums, rounding, black for zero or
    disabled (the filter: ``hdl.texture_sampler.bilinear_fetch``). Throughput one direction per
    clock when ``o`` is not stalled. (The stage numbers in the code's signal names are
    those from before the face selector, the arctan ROM and the filter were pipelined
    for ECP5: 9, 4 and 5 stages.)

    The cube-face selector is instantiated whole (``hdl/cube_face.py`` has no
    ``*_stages`` function) and kept in lock step with this unit's pipeline: its
    ``i.valid`` is tied high and its ``o.ready`` is this unit's enable ``en``. Its own
    enable is ``~o.valid | o.ready``: for its first 14 clocks after reset it is 1 (its
    ``o.valid`` is still 0), and so is ``en`` (this unit's output cannot be valid before
    25 clocks); from then on its ``o.valid`` stays 1 and its enable is ``en``. So every
    stage of it advances exactly with this unit's stages, and its ``i.ready`` is unused.

    Resources at the defaults: 14 multipliers: the face selector's three (14x8, two
    18x18), the two arctan ROMs' 12x7, the filter's six 9x8 and three 17x8 (signed x
    unsigned); ROMs 27,454 bits (the reciprocal's 19,456 and two arctan tables of 3,999);
    the map is 4 banks of 6 (S/2)**2 words x 24 bits outside the unit (2,359,296 bits at
    S = 128).
    """

    latency = CUBE_SAMPLER_LATENCY

    def __init__(self, *, role="environment", in_width=18, coord_frac=14, face_size=128,
                 subtexel_bits=8):
        self.params = CubeSamplerParams(role=role, in_width=in_width, coord_frac=coord_frac,
                                        face_size=face_size, subtexel_bits=subtexel_bits)
        p = self.params
        self.input_layout = data.StructLayout(
            dict.fromkeys(p.input_fields, signed(p.in_width)) | {"material": unsigned(3)})
        self.output_layout = data.StructLayout(dict.fromkeys(p.output_fields, unsigned(8)))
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

        # 1-14: face and (s, t) = (sc, tc)/|ma|, in lock step (see the class docstring)
        m.submodules.face = cf = CubeFaceSelector(in_width=p.in_width,
                                                  coord_frac=p.coord_frac)
        m.d.comb += [cf.i.valid.eq(1), cf.o.ready.eq(pipe.en)]
        for axis, name in zip(("vx", "vy", "vz"), p.input_fields, strict=True):
            m.d.comb += getattr(cf.i.payload, axis).eq(getattr(pay, name))
        stage9 = CUBE_FACE_LATENCY

        # 15-20: a' = (4/pi) atan(a) of both coordinates
        sa13, _ = arctan_stages(m, pipe, cf.o.payload.s, p.atan, prefix="atan_s",
                                address_register=True)
        ta13, _ = arctan_stages(m, pipe, cf.o.payload.t, p.atan, prefix="atan_t",
                                address_register=True)
        face13 = pipe.delay(cf.o.payload.face, CUBE_ARCTAN_LATENCY, name="face")
        zero13 = pipe.delay(cf.o.payload.zero, CUBE_ARCTAN_LATENCY, name="zero")
        stage13 = stage9 + CUBE_ARCTAN_LATENCY
        bilinear13 = pipe.delay(mat.bilinear, stage13, name="bilinear")

        # 21: texel coordinates on the face, clamped to its edges
        iu, fu = cube_coordinate(m, sa13, frac=p.coord_frac, size_bits=p.size_bits,
                                 weight_bits=W, bilinear=bilinear13, name="s")
        jv, fv = cube_coordinate(m, ta13, frac=p.coord_frac, size_bits=p.size_bits,
                                 weight_bits=W, bilinear=bilinear13, name="t")
        i14, j14 = pipe.reg(iu, name="i14"), pipe.reg(jv, name="j14")
        fx14, fy14 = pipe.reg(fu, name="fx14"), pipe.reg(fv, name="fy14")
        face14 = pipe.reg(face13, name="face14")

        # 22-31: read (faces stacked: the face is the top address bits) and filter;
        # 32: round (S >= 0: half up is ties away from zero; the filter adds the half),
        # black for zero/disabled
        sums = bilinear_fetch(m, pipe, self.banks, i14, j14, fx14, fy14, nx=p.size_bits,
                              ny=p.size_bits, weight_bits=W, high=face14,
                              channels=[(0, False), (8, False), (16, False)], half_up=True,
                              prefix="filt")
        stage18 = stage13 + FILTER_STAGES
        zero18 = pipe.delay(zero13, FILTER_STAGES, name="zero_f")
        enable18 = pipe.delay(mat.enable, stage18, name="enable")
        show = Signal(name="show")
        m.d.comb += show.eq(enable18 & ~zero18)
        for name, s in zip(p.output_fields, sums, strict=True):
            r = Signal(unsigned(8), name=f"{name}_round")
            m.d.comb += r.eq(s[2 * W:])
            out = pipe.reg(Mux(show, r, BLACK), name=f"{name}19", shape=unsigned(8))
            m.d.comb += getattr(self.o.payload, name).eq(out)
        return m
