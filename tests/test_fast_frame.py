"""The Verilator C++ frame harness (tb/fast_frame.py): small frames equal the model's,
bit for bit, and a bad program file or a timeout fails with a clear one-line message."""

import struct
from pathlib import Path

import numpy as np
import pytest

from hdl.visaplus import VisaPlusSim
from model.render import frame_inputs
from tb.fast_frame import (
    HarnessError,
    build_harness,
    compact_memory_inits,
    read_output,
    run_binary,
    run_verilator_cpp,
    write_program,
)
from tb.frame import frame_program, run_amaranth
from tests.test_visaplus import CASES, SMALL, check_frame, small_scene


@pytest.fixture(scope="module")
def build_root():
    """The project's build cache: content-addressed (tb/fast_frame.py), so a build from an
    earlier run is one of exactly this Verilog, harness and flags; a first run exports
    and builds (minutes), later runs take seconds."""
    return Path(__file__).resolve().parent.parent / "build" / "sim"


@pytest.fixture(scope="module")
def harness(build_root, tmp_path_factory):
    """(binary, a valid program file of the default case): one build for every test."""
    fi = frame_inputs(small_scene("default"), SMALL)
    top = VisaPlusSim(fi.params)
    binary, _ = build_harness(top, build_root=build_root, log=lambda s: None)
    program = tmp_path_factory.mktemp("program") / "default.prog"
    write_program(frame_program(fi, top), top, program)
    return binary, program


def test_frames(harness, build_root):
    """Every mode (DirectPhong with bump, env and spot; reflectance cubes; linear
    interpolation) through the harness, on the build the fixture made."""
    for name, modes in CASES.values():
        fi = frame_inputs(small_scene(name, **modes), SMALL)
        res = run_verilator_cpp(fi, build_root=build_root, log=lambda s: None)
        assert res["binary"] == str(harness[0])  # the cached build, not a new one
        check_frame(fi, res)
        assert res["load_clocks"] > 0 and res["render_clocks"] > len(fi.setup.records["material"])
        assert res["dump_clocks"] >= 1 << (SMALL.x_bits + SMALL.y_bits)


@pytest.mark.parametrize("preload, readback", [(True, False), (False, True), (True, True)])
def test_preload_and_readback(harness, build_root, preload, readback):
    """Maps filled from files and the frame read from the buffers' memories give the
    frame and the render clocks of the ports (loader, scan-out), which they skip."""
    name, modes = CASES["default"]
    fi = frame_inputs(small_scene(name, **modes), SMALL)
    ports = run_verilator_cpp(fi, build_root=build_root, log=lambda s: None)
    fast = run_verilator_cpp(fi, build_root=build_root, preload=preload, readback=readback,
                             log=lambda s: None)
    assert fast["binary"] == ports["binary"] == str(harness[0])
    check_frame(fi, fast)
    assert fast["words"] == ports["words"]
    assert fast["render_clocks"] == ports["render_clocks"]
    assert (fast["load_clocks"] == 0) == preload and ports["load_clocks"] > 0
    assert (fast["dump_clocks"] == 0) == readback


def test_clocks_equal_amaranth_simulator(harness, build_root):
    """The same handshakes as the other benches: the record-to-idle clock count equals
    the Amaranth simulator's (which counts as the cocotb bench does)."""
    name, modes = CASES["linear"]
    fi = frame_inputs(small_scene(name, **modes), SMALL)
    res = run_verilator_cpp(fi, build_root=build_root, log=lambda s: None)
    ref = run_amaranth(fi)
    assert res["render_clocks"] == ref["render_clocks"]
    assert res["words"] == ref["words"]


def _run(binary, program, tmp_path, **kw):
    out = tmp_path / "out.bin"
    run_binary(binary, program, out, log=lambda s: None, **kw)
    return read_output(out)


def test_same_program_same_result(harness, tmp_path):
    binary, program = harness
    a, b = _run(binary, program, tmp_path), _run(binary, program, tmp_path)
    assert a["words"] == b["words"] and a["render_clocks"] == b["render_clocks"]
    assert len(np.unique(a["words"])) > 10


def _corrupt(data: bytes, kind: str) -> bytes:
    if kind == "magic":
        return b"XISAPRG1" + data[8:]
    if kind == "truncated":
        return data[:2000]
    if kind == "trailing":
        return data + b"\0"
    if kind == "record_bits":
        return data[:8] + struct.pack("<I", 17) + data[12:]
    if kind == "pixels":
        return data[:16] + struct.pack("<I", 12345) + data[20:]
    if kind == "n_records":
        n = struct.unpack_from("<Q", data, 44)[0]
        return data[:44] + struct.pack("<Q", n + 1) + data[52:]
    if kind == "huge_count":  # n_loads * 8 would overflow 64 bits
        return data[:36] + struct.pack("<Q", 1 << 62) + data[44:]
    if kind == "state_name":
        k = data.index(b"rasterizer_state")
        return data[:k] + b"rasterizer_statX" + data[k + 16:]
    raise AssertionError(kind)


@pytest.mark.parametrize("kind, message", [
    ("magic", "bad magic"),
    ("truncated", "truncated in the loads"),
    ("trailing", "1 bytes after the end marker"),
    ("record_bits", "records of 17 bits, the model takes"),
    ("pixels", "frame of 12345 words"),
    ("n_records", "truncated in the records"),
    ("huge_count", "truncated in the loads"),
    ("state_name", "is rasterizer_statX of"),
])
def test_bad_program(harness, tmp_path, kind, message):
    binary, program = harness
    bad = tmp_path / "bad.prog"
    bad.write_bytes(_corrupt(program.read_bytes(), kind))
    with pytest.raises(HarnessError) as e:
        _run(binary, bad, tmp_path)
    assert e.value.returncode == 2
    assert message in e.value.message and "\n" not in e.value.message
    assert e.value.message.startswith("error: ")
    assert not (tmp_path / "out.bin").exists()


def test_missing_program(harness, tmp_path):
    with pytest.raises(HarnessError) as e:
        _run(harness[0], tmp_path / "nothing.prog", tmp_path)
    assert e.value.returncode == 2 and "cannot open" in e.value.message


def test_timeout(harness, tmp_path):
    binary, program = harness
    with pytest.raises(HarnessError) as e:
        _run(binary, program, tmp_path, max_cycles=500)
    assert e.value.returncode == 3
    assert "timeout: 500 clocks (--max-cycles) reached in load" in e.value.message


def test_bad_arguments(harness, tmp_path):
    binary, program = harness
    with pytest.raises(HarnessError) as e:
        run_binary(binary, program, tmp_path / "o", log=lambda s: None, max_cycles=-1)
    assert e.value.returncode == 2 and "not a count" in e.value.message


def test_compact_memory_inits():
    words = "".join(f"    mem[{k}] = 8'hff;\n" for k in range(100))
    mixed = "".join(f"    rom[{k}] = 8'h{k:02x};\n" for k in range(100))
    text = (f"  reg [7:0] mem [99:0];\n  initial begin\n{words}  end\n"
            f"  reg [7:0] rom [99:0];\n  initial begin\n{mixed}  end\n")
    out, saved = compact_memory_inits(text)
    assert saved == 100
    assert "for (visaplus_init_0 = 0; visaplus_init_0 < 100;" in out
    assert "mem[visaplus_init_0] = 8'hff;" in out and "mem[5]" not in out
    assert mixed in out  # a table of different words stays as it is
