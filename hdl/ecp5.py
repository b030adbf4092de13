"""ECP5 primitives chosen at elaboration, each with the behavioural twin the simulators use.

Yosys maps ``a * b`` to a MULT18X18D with its registers off: the multiplier is used
combinationally, and the operand and result registers stay in the fabric, which caps an
ECP5 design near 160 MHz (``/work/shared/design/ANCHORS.md``). Nor does it move
registers into the DSP afterwards. So a registered product that is to run at 200 MHz
or more is written here as an explicit MULT18X18D whose input registers hold the
operands and whose output register holds the product.

The choice is made when a unit is elaborated, by the ``platform`` Amaranth passes to
every ``elaborate``:

- :class:`ECP5Primitives` (``hdl/synth.py`` converts every design with it), or an
  Amaranth ``LatticePlatform`` of the ECP5 family: the primitive instance;
- anything else, ``None`` in particular (Amaranth's simulator, the Verilog exports for
  cocotb and Verilator, the model checks in ``tb/formal.py``): the behavioural twin,
  plain Amaranth registers and ``*`` with exactly the same cycle behaviour.

So every simulation and every model check runs the twin, and ``tests/test_ecp5.py``
checks the primitive against it: it synthesises units with Yosys, writes the netlist
as Verilog and simulates it under Icarus (Yosys's ECP5 cell models for the fabric,
:data:`MULT18X18D_SIM` for the multiplier, which Yosys only has as a black box)
against the bit-exact model, clock by clock.

Likewise a ROM: Yosys maps an Amaranth ``Memory`` to DP16KD block RAMs with their
output register off, and a DP16KD read without it takes 4.3 ns from the clock (speed
grade 8), which leaves too little of a 5 ns clock for anything after it.
:func:`registered_rom` reads through the output register: its data comes two clocks
after the address, as a memory read port followed by a fabric register would.

A long delay line (the fragment fields a stage carries around its unit,
``hdl/sideband.py``) costs a flip-flop per bit and clock; :func:`registered_delay`
keeps it in block RAM instead, a ring of words behind a write and a read pointer that
advance with the enable, and reads it through the output register as the ROM does.

The units reach these through :meth:`hdl.pipeline.StallPipeline.mul` and
:meth:`~hdl.pipeline.StallPipeline.rom`.
"""

from __future__ import annotations

import re
from pathlib import Path

from amaranth.hdl import (
    Cat,
    ClockSignal,
    Const,
    Instance,
    ResetSignal,
    Shape,
    ShapeCastable,
    Signal,
    Value,
    signed,
    unsigned,
)
from amaranth.lib.memory import Memory

from model.formats import DSP_OPERAND_BITS

__all__ = [
    "DELAY_RAM_MIN_CYCLES",
    "DP16KD_SIM",
    "MULT18X18D_PARAMS",
    "MULT18X18D_SIM",
    "SIM_MODELS",
    "ECP5Primitives",
    "delay_ram_words",
    "registered_delay",
    "registered_mul",
    "registered_rom",
    "rom_layout",
    "use_primitives",
    "write_sim_models",
]

#: The MULT18X18D configuration :func:`registered_mul` instantiates: input registers A
#: and B and the output register, all on CLK0 with clock enable CE0 and synchronous
#: reset RST0 (nextpnr times a clocked MULT18X18D from CLK0 only); no pipeline register
#: (so the product takes two clocks, as two fabric registers would).
MULT18X18D_PARAMS = {
    "REG_INPUTA_CLK": "CLK0", "REG_INPUTA_CE": "CE0", "REG_INPUTA_RST": "RST0",
    "REG_INPUTB_CLK": "CLK0", "REG_INPUTB_CE": "CE0", "REG_INPUTB_RST": "RST0",
    "REG_INPUTC_CLK": "NONE", "REG_INPUTC_CE": "CE0", "REG_INPUTC_RST": "RST0",
    "REG_PIPELINE_CLK": "NONE", "REG_PIPELINE_CE": "CE0", "REG_PIPELINE_RST": "RST0",
    "REG_OUTPUT_CLK": "CLK0", "REG_OUTPUT_CE": "CE0", "REG_OUTPUT_RST": "RST0",
    "CLK0_DIV": "ENABLED", "CLK1_DIV": "ENABLED", "CLK2_DIV": "ENABLED",
    "CLK3_DIV": "ENABLED", "HIGHSPEED_CLK": "NONE", "GSR": "ENABLED",
    "CAS_MATCH_REG": "FALSE", "SOURCEB_MODE": "B_SHIFT", "MULT_BYPASS": "DISABLED",
    "RESETMODE": "SYNC",
}


class ECP5Primitives:
    """The platform object that selects ECP5 primitives at elaboration.

    Give it to Amaranth's converters, e.g. ``verilog.convert(dut, platform=
    ECP5Primitives())``; it is not a build platform (no resources, no toolchain).
    """

    ecp5_primitives = True

    def __repr__(self) -> str:
        return "ECP5Primitives()"


def use_primitives(platform) -> bool:
    """Whether elaborating for ``platform`` instantiates ECP5 primitives."""
    if getattr(platform, "ecp5_primitives", False) is True:
        return True
    if platform is None:
        return False
    from amaranth.vendor import LatticePlatform  # a build platform for an ECP5 part
    return isinstance(platform, LatticePlatform) and platform.family == "ecp5"


def _operand(value, what: str) -> Value:
    value = Value.cast(value)
    if len(value) > DSP_OPERAND_BITS:
        raise ValueError(f"multiplier operand {what} of {len(value)} bits exceeds the "
                         f"{DSP_OPERAND_BITS}-bit DSP limit; split it or narrow the format")
    return value


def registered_mul(m, a, b, *, en, name: str, platform=None, shape=None,
                   domain: str = "sync") -> Signal:
    """The product ``a * b``, two enabled clocks after ``a`` and ``b``.

    Behaviour, whatever the platform: ``a`` and ``b`` are registered when ``en`` is
    high, their product is registered when ``en`` is high, and the returned signal
    (of ``shape``, default the exact product shape ``(a * b).shape()``; a narrower
    shape truncates as an Amaranth assignment does) is that second register. Both
    registers reset to 0 with the domain (the stall pipeline's valid bits say when
    their contents matter).

    Operands: at most 18 bits each, signed or unsigned (one of no bits gives the
    constant 0, and no multiplier, as ``dsp_mul`` would). On ECP5 an operand is sign- or
    zero-extended to one 18-bit DSP port; when the two differ in signedness, an unsigned
    operand of up to 17 bits goes into a signed port as a non-negative number (the
    configuration Yosys itself uses), and only an unsigned 18-bit one times a signed
    operand sets SIGNEDA and SIGNEDB apart.

    ECP5 (``use_primitives(platform)``): one MULT18X18D, :data:`MULT18X18D_PARAMS`
    (input registers A and B, output register; CLK0 = the domain's clock, CE0 =
    ``en``, RST0 = its reset), named ``<name>_mult``. Otherwise the behavioural twin:
    ``<name>_a``, ``<name>_b`` and ``<name>`` are fabric registers and ``*``.
    """
    a, b = _operand(a, "a"), _operand(b, "b")
    exact = (a * b).shape()
    result = Signal(exact if shape is None else shape, name=name)
    if len(a) == 0 or len(b) == 0:  # a product with a 0-bit operand is 0, at any clock
        return result
    if not use_primitives(platform):
        ra = Signal(a.shape(), name=f"{name}_a")
        rb = Signal(b.shape(), name=f"{name}_b")
        with m.If(en):
            m.d[domain] += [ra.eq(a), rb.eq(b), result.eq(ra * rb)]
        return result

    sa, sb = a.shape().signed, b.shape().signed
    if sa != sb:  # an unsigned operand below 18 bits fits a signed port unchanged
        if not sa and len(a) < DSP_OPERAND_BITS:
            sa = True
        if not sb and len(b) < DSP_OPERAND_BITS:
            sb = True
    port_a = Signal(signed(18) if sa else unsigned(18), name=f"{name}_pa")
    port_b = Signal(signed(18) if sb else unsigned(18), name=f"{name}_pb")
    p = Signal(36, name=f"{name}_p")
    m.d.comb += [port_a.eq(a), port_b.eq(b)]  # sign or zero extension, per the operand
    ports = {
        "i_SIGNEDA": Const(int(sa), 1), "i_SIGNEDB": Const(int(sb), 1),
        "i_SOURCEA": Const(0, 1), "i_SOURCEB": Const(0, 1),
        "i_CLK0": ClockSignal(domain), "i_CE0": en,
        "i_RST0": ResetSignal(domain, allow_reset_less=True),
    }
    for k in range(18):
        ports[f"i_A{k}"] = port_a[k]
        ports[f"i_B{k}"] = port_b[k]
        ports[f"i_C{k}"] = Const(0, 1)
    for k in range(36):
        ports[f"o_P{k}"] = p[k]
    params = {f"p_{k}": v for k, v in MULT18X18D_PARAMS.items()}
    m.submodules[f"{name}_mult"] = Instance("MULT18X18D", **params, **ports)
    width = exact.width
    m.d.comb += result.eq(p[:width].as_signed() if exact.signed else p[:width])
    return result


def _verilog(text: str, **blocks: str) -> str:
    """Expand ``@NAME@`` (a block) and ``@P35:0@`` (the bit ports P35, P34, ... P0,
    wrapped) in a Verilog text."""

    def bits(match):
        name, hi, lo = match.group(1), int(match.group(2)), int(match.group(3))
        names = [f"{name}{k}" for k in range(hi, lo - 1, -1)]
        lines, line = [], ""
        for n in names:
            if len(line) + len(n) > 72:
                lines.append(line.rstrip())
                line = ""
            line += n + ", "
        lines.append(line.rstrip(", "))
        return ("\n" + " " * 8).join(lines)

    for key, block in blocks.items():
        text = text.replace(f"@{key}@", block)
    return re.sub(r"@([A-Z]+)(\d+):(\d+)@", bits, text)


# --------------------------------------------------------------------------- ROM

#: DP16KD words and lanes: one port reads 1024 words of 18 bits.
BRAM_WORDS = 1024
BRAM_LANE = 18


def _shape_width(shape) -> int:
    if isinstance(shape, ShapeCastable):
        return Shape.cast(shape.as_shape()).width
    return Shape.cast(shape).width


def _dp16kd_params(*, regmode_a: str) -> dict:
    """The DP16KD configuration both wrappers use: 18-bit ports, port B read through
    its output register, synchronous reset, chip selects decoded to 0b000."""
    return {
        "p_DATA_WIDTH_A": BRAM_LANE, "p_DATA_WIDTH_B": BRAM_LANE,
        "p_REGMODE_A": regmode_a, "p_REGMODE_B": "OUTREG",
        "p_RESETMODE": "SYNC", "p_ASYNC_RESET_RELEASE": "SYNC",
        "p_CSDECODE_A": "0b000", "p_CSDECODE_B": "0b000",
        "p_WRITEMODE_A": "NORMAL", "p_WRITEMODE_B": "NORMAL", "p_GSR": "AUTO",
    }


def rom_layout(contents, width: int) -> tuple[dict[int, int], list[int]]:
    """Which bits of a ROM word vary, and the value of those that do not.

    Returns ``(constants, varying)``: ``{bit: 0 or 1}`` for every bit that is the same in
    every word, and the list of the other bit positions (these go into block RAM, 18 to
    a lane)."""
    constants, varying = {}, []
    for k in range(width):
        bits = {(int(w) >> k) & 1 for w in contents}
        if len(bits) <= 1:
            constants[k] = bits.pop() if bits else 0
        else:
            varying.append(k)
    return constants, varying


def registered_rom(m, contents, addr, *, en, name: str, shape, platform=None,
                   domain: str = "sync") -> Signal:
    """Word ``contents[addr]`` of a ROM, two enabled clocks after ``addr``.

    Behaviour, whatever the platform: the address is registered when ``en`` is high
    (a memory read port: ``amaranth.lib.memory``, the read port's ``en`` = ``en``), and
    the word read is registered when ``en`` is high; the returned signal (of ``shape``,
    a plain shape or a struct layout of ``width`` bits; ``contents`` are its integer
    codes) is that second register, reset to 0 with the domain.

    ECP5 (``use_primitives(platform)``): DP16KD block RAMs with the output register on
    (REGMODE "OUTREG"; CE and OCE = ``en``, RST = the domain's reset), named
    ``<name>_bram<k>``. Bits that are the same in every word are constants, not stored;
    the others go 18 to a lane, and with at most 512 words two lanes share one DP16KD
    (port A reads the lower half, port B the upper). At most 1024 words. Otherwise the
    behavioural twin: a ``Memory`` ``<name>_mem`` and a fabric register ``<name>``.
    """
    addr = Value.cast(addr)
    contents = [int(w) for w in contents]
    width = _shape_width(shape)
    depth = len(contents)
    if depth < 1:
        raise ValueError(f"ROM {name} has no words")
    if any(w < 0 or w >> width for w in contents):
        raise ValueError(f"ROM {name}: a word does not fit {width} bits unsigned")
    if (1 << len(addr)) < depth:
        raise ValueError(f"ROM {name}: a {len(addr)}-bit address cannot reach {depth} words")
    result = Signal(shape, name=name)
    if not use_primitives(platform):
        mem = Memory(shape=unsigned(width), depth=depth, init=contents)
        m.submodules[f"{name}_mem"] = mem
        rd = mem.read_port(domain=domain)
        m.d.comb += [rd.addr.eq(addr), rd.en.eq(en)]
        with m.If(en):
            m.d[domain] += result.eq(rd.data)
        return result

    if depth > BRAM_WORDS:
        raise ValueError(f"ROM {name}: {depth} words; registered_rom places at most "
                         f"{BRAM_WORDS} (one DP16KD deep)")
    constants, varying = rom_layout(contents, width)
    lanes = [varying[k:k + BRAM_LANE] for k in range(0, len(varying), BRAM_LANE)]
    paired = depth <= BRAM_WORDS // 2
    per_bram = 2 if paired else 1
    word_bits = (BRAM_WORDS - 1).bit_length()  # 10: ADx[13:4] in 18-bit mode
    out_bits: dict[int, Value] = {k: Const(v, 1) for k, v in constants.items()}
    for j in range(0, len(lanes), per_bram):
        group = lanes[j:j + per_bram]
        words = [0] * BRAM_WORDS
        for half, lane in enumerate(group):
            base = half * (BRAM_WORDS // 2) if paired else 0
            for a, w in enumerate(contents):
                words[base + a] = sum(((w >> bit) & 1) << i for i, bit in enumerate(lane))
        params = _dp16kd_params(regmode_a="OUTREG")
        for k in range(BRAM_WORDS // 16):  # 16 words of 18 bits in 20-bit slots each
            params[f"p_INITVAL_{k:02X}"] = Const(
                sum(words[16 * k + i] << (20 * i) for i in range(16)), 320)
        ports = {}
        for port in "AB":
            use = port == "A" or len(group) == 2
            top = Const(1 if port == "B" else 0, 1) if paired else Const(0, 1)
            waddr = Cat(addr, Const(0, word_bits - len(addr)))[:word_bits]
            if paired:
                waddr = Cat(addr, Const(0, word_bits - 1 - len(addr)), top)[:word_bits]
            full = Cat(Const(0, 4), waddr)
            data = Signal(BRAM_LANE, name=f"{name}_bram{j // per_bram}_do{port.lower()}")
            ports.update({
                f"i_CLK{port}": ClockSignal(domain),
                f"i_CE{port}": en if use else Const(0, 1),
                f"i_OCE{port}": en if use else Const(0, 1),
                f"i_RST{port}": ResetSignal(domain, allow_reset_less=True),
                f"i_WE{port}": Const(0, 1),
            })
            for k in range(3):
                ports[f"i_CS{port}{k}"] = Const(0, 1)
            for k in range(14):
                ports[f"i_AD{port}{k}"] = full[k]
            for k in range(BRAM_LANE):
                ports[f"i_DI{port}{k}"] = Const(0, 1)
                ports[f"o_DO{port}{k}"] = data[k]
            if use:
                lane = group[0 if port == "A" else 1]
                for i, bit in enumerate(lane):
                    out_bits[bit] = data[i]
        m.submodules[f"{name}_bram{j // per_bram}"] = Instance("DP16KD", **params, **ports)
    m.d.comb += result.eq(Cat(*(out_bits[k] for k in range(width))))
    return result


# --------------------------------------------------------------------------- delay line

#: The fewest enabled clocks :func:`registered_delay` delays by: a word is read
#: ``cycles - 2`` enabled clocks after it was written (the read takes two, the RAM's
#: read register's and the output register's), so at two the port would read the word
#: being written at that clock, which a DP16KD leaves undefined.
DELAY_RAM_MIN_CYCLES = 3


def delay_ram_words(cycles: int) -> int:
    """Words of :func:`registered_delay`'s ring for a delay of ``cycles``: the power of
    two at or above ``cycles - 1`` (the ``cycles - 2`` writes after a word, the last at
    the clock it is read, must not come round to it)."""
    return 1 << (cycles - 2).bit_length()


def registered_delay(m, value, cycles: int, *, en, name: str, platform=None,
                     domain: str = "sync") -> Signal:
    """``value`` delayed by ``cycles`` enabled clocks, in block RAM.

    Behaviour, whatever the platform: as ``cycles`` registers in a chain, each loading
    the one before when ``en`` is high and all reset to 0 at power-up. The difference
    is only after a reset in mid-run, where the chain would be cleared and the ring
    keeps its words: for the first ``cycles`` enabled clocks after such a reset the
    result is a stale word (the stall pipeline's valid bits are clear over exactly
    those clocks, so nothing reads it). Built as a ring of
    :func:`delay_ram_words` words: at an enabled clock ``value`` is written at the write
    pointer and the word at the read pointer (``cycles - 2`` words behind it) is read
    into the RAM's read register, and the word read the enabled clock before goes
    into the output register, the returned signal (reset to 0 with the domain); both
    pointers advance. ``cycles``: ``DELAY_RAM_MIN_CYCLES`` to 1025 (1024 words).

    ECP5 (``use_primitives(platform)``): DP16KD block RAMs of 1024 x 18 (one per 18
    bits of ``value``, named ``<name>_bram<k>``), port A writing (CEA = WEA = ``en``,
    WRITEMODE "NORMAL"), port B reading through its output register (REGMODE "OUTREG",
    CEB = OCEB = ``en``, RSTB = the domain's reset); the pointers are fabric registers.
    Otherwise the behavioural twin: a ``Memory`` ``<name>_mem`` (its write port, and
    a synchronous read port with ``en``) and a fabric register ``<name>``.
    """
    value = Value.cast(value)
    width = len(value)
    if not DELAY_RAM_MIN_CYCLES <= cycles <= BRAM_WORDS + 1:
        raise ValueError(f"delay line {name}: {cycles} clocks; registered_delay takes "
                         f"{DELAY_RAM_MIN_CYCLES} to {BRAM_WORDS + 1}")
    if width == 0:
        raise ValueError(f"delay line {name}: nothing to delay (0 bits)")
    words = delay_ram_words(cycles)
    bits = max(1, (words - 1).bit_length())
    write_ptr = Signal(bits, name=f"{name}_wp")
    read_ptr = Signal(bits, name=f"{name}_rp", init=(2 - cycles) % words)
    with m.If(en):
        m.d[domain] += [write_ptr.eq(write_ptr + 1), read_ptr.eq(read_ptr + 1)]
    result = Signal(width, name=name)
    if not use_primitives(platform):
        mem = Memory(shape=unsigned(width), depth=words, init=[])
        m.submodules[f"{name}_mem"] = mem
        wr = mem.write_port(domain=domain)
        rd = mem.read_port(domain=domain)
        m.d.comb += [wr.addr.eq(write_ptr), wr.data.eq(value), wr.en.eq(en),
                     rd.addr.eq(read_ptr), rd.en.eq(en)]
        with m.If(en):
            m.d[domain] += result.eq(rd.data)
        return result

    word_bits = (BRAM_WORDS - 1).bit_length()  # 10: ADx[13:4] in 18-bit mode
    # ADA[1:0] are the write's byte enables in 18-bit mode (both bytes), ADx[3:2] unused
    write_addr = Cat(Const(0b11, 2), Const(0, 2), write_ptr, Const(0, word_bits - bits))
    read_addr = Cat(Const(0, 4), read_ptr, Const(0, word_bits - bits))
    params = _dp16kd_params(regmode_a="NOREG")
    for k in range(BRAM_WORDS // 16):
        params[f"p_INITVAL_{k:02X}"] = Const(0, 320)
    out_bits = []
    for j in range(0, width, BRAM_LANE):
        lane = value[j:j + BRAM_LANE]
        data = Signal(BRAM_LANE, name=f"{name}_bram{j // BRAM_LANE}_dob")
        ports = {
            "i_CLKA": ClockSignal(domain), "i_CEA": en, "i_OCEA": Const(0, 1),
            "i_WEA": en, "i_RSTA": Const(0, 1),
            "i_CLKB": ClockSignal(domain), "i_CEB": en, "i_OCEB": en,
            "i_WEB": Const(0, 1), "i_RSTB": ResetSignal(domain, allow_reset_less=True),
        }
        for port in "AB":
            for k in range(3):
                ports[f"i_CS{port}{k}"] = Const(0, 1)
        for k in range(14):
            ports[f"i_ADA{k}"] = write_addr[k]
            ports[f"i_ADB{k}"] = read_addr[k]
        for k in range(BRAM_LANE):
            ports[f"i_DIA{k}"] = lane[k] if k < len(lane) else Const(0, 1)
            ports[f"i_DIB{k}"] = Const(0, 1)
            ports[f"o_DOB{k}"] = data[k]
        out_bits.append(data[:len(lane)])
        m.submodules[f"{name}_bram{j // BRAM_LANE}"] = Instance("DP16KD", **params, **ports)
    m.d.comb += result.eq(Cat(*out_bits))
    return result


#: A Verilog simulation model of the MULT18X18D configurations :func:`registered_mul`
#: uses (Yosys ships the cell only as a black box). Written from Lattice's
#: description of the sysDSP multiplier (TN1267): A and B are 18-bit operands,
#: two's complement when SIGNEDA / SIGNEDB is high; P = A * B, 36 bits; each of the
#: input registers (REG_INPUTA/B), the pipeline register and the output register is
#: either bypassed ("NONE") or clocked by CLK0 with clock enable CE0 and reset RST0
#: (synchronous: RESETMODE "SYNC"; the reset wins over the clock enable, as an
#: Amaranth register's does). Any other configuration stops the simulation.
MULT18X18D_SIM = _verilog("""
// MULT18X18D simulation model for hdl/ecp5.py's configurations (see MULT18X18D_SIM).
module MULT18X18D(
    input @A17:0@,
    input @B17:0@,
    input @C17:0@,
    input SIGNEDA, SIGNEDB, SOURCEA, SOURCEB,
    input CLK3, CLK2, CLK1, CLK0, CE3, CE2, CE1, CE0, RST3, RST2, RST1, RST0,
    input @SRIA17:0@,
    input @SRIB17:0@,
    output @SROA17:0@,
    output @SROB17:0@,
    output @ROA17:0@,
    output @ROB17:0@,
    output @ROC17:0@,
    output @P35:0@,
    output SIGNEDP
);
    parameter REG_INPUTA_CLK = "NONE";
    parameter REG_INPUTA_CE = "CE0";
    parameter REG_INPUTA_RST = "RST0";
    parameter REG_INPUTB_CLK = "NONE";
    parameter REG_INPUTB_CE = "CE0";
    parameter REG_INPUTB_RST = "RST0";
    parameter REG_INPUTC_CLK = "NONE";
    parameter REG_INPUTC_CE = "CE0";
    parameter REG_INPUTC_RST = "RST0";
    parameter REG_PIPELINE_CLK = "NONE";
    parameter REG_PIPELINE_CE = "CE0";
    parameter REG_PIPELINE_RST = "RST0";
    parameter REG_OUTPUT_CLK = "NONE";
    parameter REG_OUTPUT_CE = "CE0";
    parameter REG_OUTPUT_RST = "RST0";
    parameter CLK0_DIV = "ENABLED";
    parameter CLK1_DIV = "ENABLED";
    parameter CLK2_DIV = "ENABLED";
    parameter CLK3_DIV = "ENABLED";
    parameter HIGHSPEED_CLK = "NONE";
    parameter GSR = "ENABLED";
    parameter CAS_MATCH_REG = "FALSE";
    parameter SOURCEB_MODE = "B_SHIFT";
    parameter MULT_BYPASS = "DISABLED";
    parameter RESETMODE = "SYNC";

    wire [17:0] a = {@A17:0@};
    wire [17:0] b = {@B17:0@};

    initial begin
        if ((REG_INPUTA_CLK != "NONE" && REG_INPUTA_CLK != "CLK0") ||
            (REG_INPUTB_CLK != "NONE" && REG_INPUTB_CLK != "CLK0") ||
            (REG_PIPELINE_CLK != "NONE" && REG_PIPELINE_CLK != "CLK0") ||
            (REG_OUTPUT_CLK != "NONE" && REG_OUTPUT_CLK != "CLK0") ||
            REG_INPUTA_CE != "CE0" || REG_INPUTB_CE != "CE0" || REG_PIPELINE_CE != "CE0" ||
            REG_OUTPUT_CE != "CE0" || REG_INPUTA_RST != "RST0" || REG_INPUTB_RST != "RST0" ||
            REG_PIPELINE_RST != "RST0" || REG_OUTPUT_RST != "RST0" || RESETMODE != "SYNC" ||
            MULT_BYPASS != "DISABLED" || SOURCEB_MODE != "B_SHIFT") begin
            $display("MULT18X18D model: configuration not modelled");
            $finish(1);
        end
    end

    reg [17:0] a_q = 18'd0, b_q = 18'd0;
    reg sa_q = 1'b0, sb_q = 1'b0;
    reg [35:0] pipe_q = 36'd0, out_q = 36'd0;
    wire [17:0] a_o = (REG_INPUTA_CLK == "NONE") ? a : a_q;
    wire [17:0] b_o = (REG_INPUTB_CLK == "NONE") ? b : b_q;
    wire sa_o = (REG_INPUTA_CLK == "NONE") ? SIGNEDA : sa_q;
    wire sb_o = (REG_INPUTB_CLK == "NONE") ? SIGNEDB : sb_q;
    // 19-bit two's complement operands: the top bit is the sign only when signed
    wire signed [18:0] a_x = {sa_o & a_o[17], a_o};
    wire signed [18:0] b_x = {sb_o & b_o[17], b_o};
    wire signed [37:0] full = a_x * b_x;
    wire [35:0] prod = full[35:0];
    wire [35:0] pipe_o = (REG_PIPELINE_CLK == "NONE") ? prod : pipe_q;
    wire [35:0] p = (REG_OUTPUT_CLK == "NONE") ? pipe_o : out_q;
    always @(posedge CLK0) begin
        if (RST0) begin
            a_q <= 18'd0; b_q <= 18'd0; sa_q <= 1'b0; sb_q <= 1'b0;
            pipe_q <= 36'd0; out_q <= 36'd0;
        end else if (CE0) begin
            a_q <= a; b_q <= b; sa_q <= SIGNEDA; sb_q <= SIGNEDB;
            pipe_q <= prod; out_q <= pipe_o;
        end
    end
    assign {@P35:0@} = p;
    assign SIGNEDP = sa_o | sb_o;
endmodule
""")


#: A Verilog simulation model of the DP16KD configurations :func:`registered_rom`,
#: :func:`registered_delay` and Yosys's own read-only mapping use (Yosys ships the cell
#: as a black box): 1024 x 18 per port (DATA_WIDTH 18; the word address on AD[13:4]),
#: contents from INITVAL_00 .. INITVAL_3F (16 words of 18 bits in 20-bit slots each, as
#: Yosys's brams_map_16kd.v writes them), chip selects decoded to 0b000. At a rising
#: clock with CE the addressed word goes to the port's output latch; with REGMODE
#: "OUTREG" the output register takes the latch at a rising clock with OCE; RST
#: (RESETMODE "SYNC") clears the output register (with "NOREG": the latch), over the
#: clock enables; with RESETMODE "ASYNC" (Yosys's choice for a memory without a reset,
#: RST tied low) a high RST stops the simulation. Port A writes (CE and WE high, both
#: byte enables AD[1:0] set; WRITEMODE "NORMAL": its own output latch keeps its word,
#: "READBEFOREWRITE": it takes the old word); anything else written, or a read on port B
#: of the word port A writes at that clock (undefined on the device), stops the
#: simulation.
DP16KD_SIM = _verilog("""
// DP16KD simulation model, read-only 18-bit ports (see hdl/ecp5.py DP16KD_SIM).
module DP16KD(
  input @DIA17:0@,
  input @ADA13:0@,
  input CEA, OCEA, CLKA, WEA, RSTA, CSA2, CSA1, CSA0,
  output @DOA17:0@,
  input @DIB17:0@,
  input @ADB13:0@,
  input CEB, OCEB, CLKB, WEB, RSTB, CSB2, CSB1, CSB0,
  output @DOB17:0@
);
  parameter DATA_WIDTH_A = 18;
  parameter DATA_WIDTH_B = 18;
  parameter REGMODE_A = "NOREG";
  parameter REGMODE_B = "NOREG";
  parameter RESETMODE = "SYNC";
  parameter ASYNC_RESET_RELEASE = "SYNC";
  parameter CSDECODE_A = "0b000";
  parameter CSDECODE_B = "0b000";
  parameter WRITEMODE_A = "NORMAL";
  parameter WRITEMODE_B = "NORMAL";
  parameter CLKAMUX = "CLKA";
  parameter CLKBMUX = "CLKB";
  parameter GSR = "ENABLED";
  parameter INIT_DATA = "STATIC";
  parameter WID = 0;
@INITVAL_PARAMETERS@
  reg [17:0] mem [0:1023];
  integer i;
  initial begin
    if (DATA_WIDTH_A != 18 || DATA_WIDTH_B != 18 ||
        (RESETMODE != "SYNC" && RESETMODE != "ASYNC") ||
        CLKAMUX != "CLKA" || CLKBMUX != "CLKB" ||
        CSDECODE_A != "0b000" || CSDECODE_B != "0b000") begin
      $display("DP16KD model: configuration not modelled");
      $finish(1);
    end
    for (i = 0; i < 16; i = i + 1) begin
@INITVAL_LOADS@
    end
  end
  wire [9:0] wa = {@ADA13:4@};
  wire [9:0] wb = {@ADB13:4@};
  reg [17:0] la = 18'd0, lb = 18'd0, qa = 18'd0, qb = 18'd0;
  wire [17:0] dia = {@DIA17:0@};
  always @(posedge CLKA) begin
    if (CEA && WEA) begin
      if ({ADA1, ADA0} != 2'b11 ||
          (WRITEMODE_A != "NORMAL" && WRITEMODE_A != "READBEFOREWRITE")) begin
        $display("DP16KD model: a write with byte enables or WRITEMODE_A %s is not modelled",
                 WRITEMODE_A);
        $finish(1);
      end
      if (CEB && !WEB && wa == wb) begin
        $display("DP16KD model: reading the word written is not modelled (undefined)");
        $finish(1);
      end
      mem[wa] <= dia;  // NORMAL: port A's output keeps the word it had
      if (WRITEMODE_A == "READBEFOREWRITE") la <= mem[wa];
    end else if (RSTA && REGMODE_A == "NOREG") la <= 18'd0;
    else if (CEA) la <= mem[wa];
    if (RSTA) qa <= 18'd0;
    else if (OCEA) qa <= la;
  end
  always @(posedge CLKA or posedge CLKB) begin
    if (RESETMODE == "ASYNC" && (RSTA || RSTB)) begin
      $display("DP16KD model: an asynchronous reset is not modelled");
      $finish(1);
    end
  end
  always @(posedge CLKB) begin
    if (CEB && WEB) begin
      $display("DP16KD model: writes are not modelled");
      $finish(1);
    end
    if (RSTB && REGMODE_B == "NOREG") lb <= 18'd0;
    else if (CEB) lb <= mem[wb];
    if (RSTB) qb <= 18'd0;
    else if (OCEB) qb <= lb;
  end
  assign {@DOA17:0@} = (REGMODE_A == "OUTREG") ? qa : la;
  assign {@DOB17:0@} = (REGMODE_B == "OUTREG") ? qb : lb;
endmodule
""", INITVAL_PARAMETERS="\n".join(
    f"  parameter [319:0] INITVAL_{k:02X} = 320'h0;" for k in range(64)),
    INITVAL_LOADS="\n".join(
        f"      mem[{16 * k} + i] = INITVAL_{k:02X}[i * 20 +: 18];" for k in range(64)))

#: Every simulation model above, for an Icarus run of a synthesised netlist (with
#: Yosys's own ECP5 fabric models: LUT4, TRELLIS_FF, CCU2C, PFUMX, L6MUX21).
SIM_MODELS = MULT18X18D_SIM + DP16KD_SIM


def write_sim_models(directory: Path) -> Path:
    """Write :data:`SIM_MODELS` as ``directory/ecp5_sim_models.v``; returns the path."""
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / "ecp5_sim_models.v"
    path.write_text(SIM_MODELS.lstrip())
    return path
