"""Block FIFO: Amaranth's ``SyncFIFOBuffered``, clock for clock, but built so that Yosys
maps its memory to block RAM without read-write collision logic.

Amaranth's FIFO reads its memory through a synchronous, non-transparent port: on a read
of the word being written in the same clock it promises the old word. A DP16KD does not
promise that between its two ports, so Yosys emulates it: the write delayed by a clock
in a register of every written bit and a multiplexer per read bit after the block RAM
(554 LUT4 and 554 FF for the pipeline's three FIFOs at 6f89a52 + the credit span,
counted in the netlist of ``python -m hdl.synth --unit visaplus_c1 --by-stage``; the
multiplexer also sits on the path from the block RAM to the next register). Yosys's
``no_rw_check`` memory attribute (a collision is undefined) only acts where Yosys merges
a register into a read port itself, so this FIFO reads its memory through a
combinational port and a register with an enable, which Yosys turns into the DP16KD's
read port, and marks the memory ``no_rw_check``.

That is safe because this FIFO never reads the word it writes: it writes at ``produce``
only while not full and reads at ``consume`` only while not empty, and the two pointers
are equal only when it is empty or full. ``block_fifo.no_collision`` (``python -m
tb.formal``) proves it by induction for any traffic, on the attributes ``produce``,
``consume``, ``write``, ``read`` and ``inner_level`` (the memory's words; the output
register holds one more while ``r_rdy``). ``tests/test_block_fifo.py`` checks the FIFO against
``SyncFIFOBuffered`` in Amaranth's simulator (every output, every clock, random traffic)
and the synthesized netlist under Icarus against this class, the DP16KD model's
collision check armed.

Formats, latency and throughput: those of ``amaranth.lib.fifo.SyncFIFOBuffered`` (any
``width``, ``depth`` words; a word written is on ``r_data`` two clocks later; one word
per clock in and out), whose ports and ``level`` it has.
"""

from amaranth.hdl import Module, Mux, Signal
from amaranth.lib import fifo
from amaranth.lib.memory import Memory

__all__ = ["BlockFIFO"]


class BlockFIFO(fifo.SyncFIFOBuffered):
    """``SyncFIFOBuffered(width=, depth=)``, ``depth`` at least 2, whose memory Yosys
    maps without collision logic (see the module text)."""

    def __init__(self, *, width: int, depth: int):
        if not isinstance(depth, int) or isinstance(depth, bool) or depth < 2:
            self._MustUse__silence = True  # never built: no "created but never used"
            raise ValueError(f"a BlockFIFO has a memory: depth must be an int of at least "
                             f"2, not {depth!r}")
        super().__init__(width=width, depth=depth)
        words = depth - 1  # the output register holds the last one
        self.inner_level = Signal(range(words + 1), name="inner_level")
        self.produce = Signal(range(words), name="produce")
        self.consume = Signal(range(words), name="consume")
        self.write = Signal(name="write")  # a word into the memory at produce
        self.read = Signal(name="read")  # a word out of it at consume

    def elaborate(self, platform):
        m = Module()
        words = self.depth - 1
        inner_level, produce, consume = self.inner_level, self.produce, self.consume
        write, read = self.write, self.read
        # a word moves from the memory into the output register when that is free
        m.d.comb += [write.eq(self.w_rdy & self.w_en),
                     read.eq((inner_level != 0) & (~self.r_rdy | self.r_en))]
        m.d.comb += [self.w_rdy.eq(inner_level != words), self.level.eq(inner_level + self.r_rdy),
                     self.w_level.eq(self.level), self.r_level.eq(self.level)]

        m.submodules.storage = storage = Memory(shape=self.width, depth=words, init=[],
                                                attrs={"no_rw_check": 1})
        w_port = storage.write_port()
        r_port = storage.read_port(domain="comb")
        m.d.comb += [w_port.addr.eq(produce), w_port.data.eq(self.w_data), w_port.en.eq(write),
                     r_port.addr.eq(consume)]
        with m.If(read):
            m.d.sync += self.r_data.eq(r_port.data)

        def advance(pointer):  # (a power of two wraps by itself)
            if words & (words - 1) == 0:
                return pointer.eq(pointer + 1)
            return pointer.eq(Mux(pointer == words - 1, 0, pointer + 1))

        with m.If(write):
            m.d.sync += advance(produce)
        with m.If(read):
            m.d.sync += advance(consume)
        with m.If(write & ~read):
            m.d.sync += inner_level.eq(inner_level + 1)
        with m.If(read & ~write):
            m.d.sync += inner_level.eq(inner_level - 1)
        with m.If(read):
            m.d.sync += self.r_rdy.eq(1)
        with m.Elif(self.r_en):
            m.d.sync += self.r_rdy.eq(0)
        return m
