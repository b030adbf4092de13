// One frame through the Verilated VisaPlusSim (hdl/visaplus.py), no Python per clock.
//
//     visaplus_frame PROGRAM OUTPUT [--max-cycles N] [--progress N] [--no-scanout]
//                    [+visaplus_load_<memory>=FILE ...] [+visaplus_save_<memory>=FILE ...]
//
// The plusargs go to the Verilated model: the exported Verilog reads a memory from
// FILE ($readmemh) at start-up and writes one to FILE ($writememh) at the end
// (tb/fast_frame.py compact_memory_inits). --no-scanout skips the scan-out (the frame
// is then read from the saved memories; OUTPUT holds no words).
//
// Reads the frame program (format: tb/fast_frame.py), drives the model with the
// protocol of tb/cocotb_frame.py (reset, map loads, setup records, drain until busy
// falls, scan-out), writes the frame-buffer words and the counters to OUTPUT, and
// prints progress to stderr every --progress clocks (default 2**20; 0: never).
// Exit status: 0 done; 2 bad arguments or program file; 3 --max-cycles reached
// (default 10**9); 4 output not written. Errors are one line on stderr.
//
// The Verilated top is visaplus_frame_top (tb/fast_frame.py wrapper_verilog):
// visaplus_sim with its reset and state ports behind registers, which the harness
// fills through a configuration port during reset.
//
// Each clock is two evaluations: inputs are set with clk low and the model is
// evaluated (the combinational outputs, e.g. ready, are sampled then, as the cocotb
// bench does with ReadOnly after a falling edge), then clk rises and the model is
// evaluated again (registers take the values of that handshake).
//
// visaplus_ports.h is written by tb/fast_frame.py for each build: the state ports of
// the design and their widths, the record width, the frame-buffer size and the
// number of configuration words.

#include <cerrno>
#include <chrono>
#include <cinttypes>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <memory>
#include <string>
#include <vector>

#include "Vvisaplus_frame_top.h"
#include "verilated.h"
#include "visaplus_ports.h"

namespace {

const char PROGRAM_MAGIC[8] = {'V', 'I', 'S', 'A', 'P', 'R', 'G', '1'};
const char OUTPUT_MAGIC[8] = {'V', 'I', 'S', 'A', 'O', 'U', 'T', '1'};
const char END_MAGIC[8] = {'V', 'I', 'S', 'A', 'E', 'N', 'D', '1'};

[[noreturn]] void fail(int status, const std::string& msg) {
    std::fprintf(stderr, "visaplus_frame: error: %s\n", msg.c_str());
    std::exit(status);
}

// Bounds-checked little-endian reader over the whole program file.
struct Reader {
    std::vector<uint8_t> buf;
    size_t pos = 0;
    std::string path;

    void need(size_t n, const std::string& what) {
        if (buf.size() - pos < n)
            fail(2, path + ": truncated in " + what + " (at byte " + std::to_string(pos) +
                        " of " + std::to_string(buf.size()) + ")");
    }
    // count items of size bytes each, checked without overflowing count * size
    void need_items(uint64_t count, size_t size, const std::string& what) {
        if (count > (buf.size() - pos) / size) need(buf.size() - pos + 1, what);
    }
    uint32_t u32(const std::string& what) {
        need(4, what);
        uint32_t v = 0;
        for (int k = 0; k < 4; ++k) v |= uint32_t(buf[pos + k]) << (8 * k);
        pos += 4;
        return v;
    }
    uint64_t u64(const std::string& what) {
        uint64_t lo = u32(what);
        return lo | uint64_t(u32(what)) << 32;
    }
    void magic(const char* want, const std::string& what) {
        need(8, what);
        if (std::memcmp(&buf[pos], want, 8) != 0)
            fail(2, path + ": bad " + what + " (want \"" + std::string(want, 8) + "\")");
        pos += 8;
    }
};

struct StateValue {
    std::string name;
    uint32_t bits;
    std::vector<uint32_t> words;
};

struct Program {
    uint32_t record_words = 0, pixels = 0, width = 0, height = 0, background = 0;
    std::vector<StateValue> state;
    std::vector<uint64_t> loads;
    std::vector<uint32_t> records;  // record_words per record, least significant first
    uint64_t n_records = 0;
};

struct PortInfo {
    const char* name;
    uint32_t bits;
};
const PortInfo STATE_PORTS[] = {
#define VISAPLUS_PORT_INFO(name, bits) {#name, bits},
    VISAPLUS_STATE_PORTS(VISAPLUS_PORT_INFO)
#undef VISAPLUS_PORT_INFO
};
constexpr size_t N_STATE = sizeof(STATE_PORTS) / sizeof(STATE_PORTS[0]);
constexpr uint32_t RECORD_WORDS = (VISAPLUS_RECORD_BITS + 31) / 32;

Program read_program(const std::string& path) {
    Reader r;
    r.path = path;
    std::FILE* f = std::fopen(path.c_str(), "rb");
    if (!f) fail(2, path + ": cannot open: " + std::strerror(errno));
    uint8_t chunk[1 << 16];
    size_t n;
    while ((n = std::fread(chunk, 1, sizeof chunk, f)) > 0) r.buf.insert(r.buf.end(), chunk, chunk + n);
    std::fclose(f);

    Program p;
    r.magic(PROGRAM_MAGIC, "magic (not a frame program)");
    uint32_t record_bits = r.u32("header");
    p.record_words = r.u32("header");
    p.pixels = r.u32("header");
    p.width = r.u32("header");
    p.height = r.u32("header");
    p.background = r.u32("header");
    uint32_t n_state = r.u32("header");
    uint64_t n_loads = r.u64("header");
    p.n_records = r.u64("header");
    if (record_bits != VISAPLUS_RECORD_BITS || p.record_words != RECORD_WORDS)
        fail(2, path + ": records of " + std::to_string(record_bits) +
                    " bits, the model takes " + std::to_string(VISAPLUS_RECORD_BITS));
    if (p.pixels != VISAPLUS_PIXELS)
        fail(2, path + ": frame of " + std::to_string(p.pixels) +
                    " words, the model's frame buffer has " + std::to_string(VISAPLUS_PIXELS));
    if (p.background >> 24) fail(2, path + ": background does not fit 24 bits");
    if (n_state != N_STATE)
        fail(2, path + ": " + std::to_string(n_state) + " state values, the model has " +
                    std::to_string(N_STATE) + " state ports");
    for (size_t k = 0; k < N_STATE; ++k) {
        StateValue s;
        uint32_t len = r.u32("state names");
        r.need(len, "state names");
        s.name.assign(reinterpret_cast<const char*>(&r.buf[r.pos]), len);
        r.pos += len;
        s.bits = r.u32("state widths");
        if (s.name != STATE_PORTS[k].name || s.bits != STATE_PORTS[k].bits)
            fail(2, path + ": state value " + std::to_string(k) + " is " + s.name + " of " +
                        std::to_string(s.bits) + " bits, the model's port is " +
                        STATE_PORTS[k].name + " of " + std::to_string(STATE_PORTS[k].bits));
        uint32_t words = (s.bits + 31) / 32;
        for (uint32_t w = 0; w < words; ++w) s.words.push_back(r.u32("state values"));
        if (s.bits % 32 && s.words.back() >> (s.bits % 32))
            fail(2, path + ": state value " + s.name + " does not fit " + std::to_string(s.bits) +
                        " bits");
        p.state.push_back(std::move(s));
    }
    r.need_items(n_loads, 8, "the loads");  // before reserving: a bad count fails here
    p.loads.reserve(n_loads);
    for (uint64_t k = 0; k < n_loads; ++k) {
        uint64_t w = r.u64("the loads");
        if (w >> VISAPLUS_LOAD_BITS)
            fail(2, path + ": load word " + std::to_string(k) + " does not fit " +
                        std::to_string(VISAPLUS_LOAD_BITS) + " bits");
        p.loads.push_back(w);
    }
    r.need_items(p.n_records, RECORD_WORDS * 4, "the records");
    p.records.reserve(p.n_records * RECORD_WORDS);
    for (uint64_t k = 0; k < p.n_records * RECORD_WORDS; ++k) p.records.push_back(r.u32("the records"));
    if (VISAPLUS_RECORD_BITS % 32)
        for (uint64_t k = 0; k < p.n_records; ++k)
            if (p.records[k * RECORD_WORDS + RECORD_WORDS - 1] >> (VISAPLUS_RECORD_BITS % 32))
                fail(2, path + ": record " + std::to_string(k) + " does not fit " +
                            std::to_string(VISAPLUS_RECORD_BITS) + " bits");
    r.magic(END_MAGIC, "end marker (wrong counts in the header?)");
    if (r.pos != r.buf.size())
        fail(2, path + ": " + std::to_string(r.buf.size() - r.pos) + " bytes after the end marker");
    return p;
}

// A port from little-endian 32-bit words, whatever Verilator's storage type for it.
template <typename T>
void set_port(T& port, const uint32_t* w) {
    static_assert(sizeof(T) <= 8, "scalar port");
    uint64_t v = w[0];
    if (sizeof(T) > 4) v |= uint64_t(w[1]) << 32;
    port = static_cast<T>(v);
}
template <std::size_t N>
void set_port(VlWide<N>& port, const uint32_t* w) {
    for (size_t k = 0; k < N; ++k) port[k] = w[k];
}

double now() {
    return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

struct Bench {
    std::unique_ptr<VerilatedContext> ctx;
    std::unique_ptr<Vvisaplus_frame_top> top;
    uint64_t clocks = 0, max_cycles, progress, next_report;
    const char* phase = "reset";
    uint64_t item = 0, items = 0;
    double t_start = now();

    Bench(uint64_t max_cycles_, uint64_t progress_, int argc, char** argv)
        : ctx(new VerilatedContext), max_cycles(max_cycles_), progress(progress_),
          next_report(progress_ ? progress_ : UINT64_MAX) {
        ctx->commandArgs(argc, argv);  // the plusargs, before the model exists
        top.reset(new Vvisaplus_frame_top{ctx.get(), "top"});
    }
    // Inputs as set; clk low; combinational outputs valid after this.
    void settle() {
        top->clk = 0;
        top->eval();
    }
    // The rising edge.
    void rise() {
        top->clk = 1;
        top->eval();
        if (++clocks >= next_report) {
            std::fprintf(stderr, "visaplus_frame: %s %" PRIu64 " of %" PRIu64 ", clock %" PRIu64
                         ", %.2f Mclocks/s\n", phase, item, items, clocks,
                         clocks / (now() - t_start) / 1e6);
            next_report += progress;
        }
        if (clocks >= max_cycles)
            fail(3, "timeout: " + std::to_string(clocks) + " clocks (--max-cycles) reached in " +
                        phase + " " + std::to_string(item) + " of " + std::to_string(items));
    }
};

uint64_t parse_count(const char* opt, const char* s) {
    char* end = nullptr;
    errno = 0;
    unsigned long long v = std::strtoull(s, &end, 0);
    if (!*s || *end || errno || s[0] == '-') fail(2, std::string(opt) + ": not a count: " + s);
    return v;
}

}  // namespace

int main(int argc, char** argv) {
    std::vector<std::string> pos;
    uint64_t max_cycles = 1000000000ull, progress = 1ull << 20;
    bool scanout = true;
    for (int k = 1; k < argc; ++k) {
        std::string a = argv[k];
        if (a.size() > 1 && a[0] == '+') continue;  // plusargs: the model's (commandArgs)
        if (a == "--no-scanout") {
            scanout = false;
        } else if ((a == "--max-cycles" || a == "--progress") && k + 1 < argc) {
            uint64_t v = parse_count(argv[k], argv[k + 1]);
            (a == "--max-cycles" ? max_cycles : progress) = v;
            ++k;
        } else if (a == "-h" || a == "--help") {
            std::printf("usage: %s PROGRAM OUTPUT [--max-cycles N] [--progress N] [--no-scanout] [+plusarg ...]\n", argv[0]);
            return 0;
        } else if (a.size() > 1 && a[0] == '-') {
            fail(2, "unknown option " + a + " (usage: PROGRAM OUTPUT [--max-cycles N] [--progress N])");
        } else {
            pos.push_back(a);
        }
    }
    if (pos.size() != 2) fail(2, "usage: visaplus_frame PROGRAM OUTPUT [--max-cycles N] [--progress N]");
    Program prog = read_program(pos[0]);

    Bench b(max_cycles, progress, argc, argv);
    Vvisaplus_frame_top& t = *b.top;
    // reset: the state goes into the wrapper's configuration register (tb/fast_frame.py
    // wrapper_verilog) one word a clock while rst is high, then three more clocks of
    // reset with the state in place (as the cocotb bench's three). The wrapper registers
    // rst, so it is lowered one clock early: the design sees it high at all those edges
    // and low from the first load on.
    t.rst = 1;
    t.i___05Fvalid = 0;
    t.load___05Fvalid = 0;
    t.dump = 0;
    t.pixels___05Fready = 0;
    std::vector<uint32_t> cfg;
    for (const StateValue& s : prog.state) cfg.insert(cfg.end(), s.words.begin(), s.words.end());
    cfg.push_back(prog.background);
    if (cfg.size() != VISAPLUS_CFG_WORDS) fail(2, "internal: configuration words do not match");
    t.cfg_we = 1;
    for (size_t k = 0; k < cfg.size(); ++k) {
        t.cfg_addr = k;
        t.cfg_data = cfg[k];
        b.settle();
        b.rise();
    }
    t.cfg_we = 0;
    for (int k = 0; k < 3; ++k) {
        if (k == 2) t.rst = 0;
        b.settle();
        b.rise();
    }
    uint64_t reset_clocks = b.clocks;

    // loads: the loader is always ready, one word per clock
    double t0 = now();
    b.phase = "load";
    b.items = prog.loads.size();
    t.load___05Fvalid = 1;
    for (b.item = 0; b.item < prog.loads.size(); ++b.item) {
        t.load___05Fpayload = prog.loads[b.item];
        b.settle();
        b.rise();
    }
    t.load___05Fvalid = 0;
    uint64_t load_clocks = b.clocks - reset_clocks;

    // records: valid held with the payload until a clock on which ready was high
    double t1 = now();
    b.phase = "record";
    b.items = prog.n_records;
    for (b.item = 0; b.item < prog.n_records; ++b.item) {
        set_port(t.i___05Fpayload, &prog.records[b.item * RECORD_WORDS]);
        t.i___05Fvalid = 1;
        bool ready;
        do {
            b.settle();
            ready = t.i___05Fready;
            b.rise();
        } while (!ready);
    }
    t.i___05Fvalid = 0;
    // drain: until busy is low (sampled with clk low, before the edge)
    b.phase = "drain";
    for (;;) {
        b.settle();
        if (!t.busy) break;
        b.rise();
    }
    uint64_t render_clocks = b.clocks - reset_clocks - load_clocks;
    uint64_t fragments = t.fragments, passed = t.passed;

    // scan-out: one clock idle, one with dump high, then take every valid word
    double t2 = now();
    b.phase = "scan-out";
    b.items = prog.pixels;
    std::vector<uint32_t> words;
    if (scanout) {
        b.rise();
        t.dump = 1;
        b.settle();
        b.rise();
        t.dump = 0;
        t.pixels___05Fready = 1;
        words.reserve(prog.pixels);
    }
    while (scanout && words.size() < prog.pixels) {
        b.settle();
        if (t.pixels___05Fvalid) words.push_back(t.pixels___05Fpayload);
        b.item = words.size();
        b.rise();
    }
    uint64_t dump_clocks = b.clocks - reset_clocks - load_clocks - render_clocks;
    double t3 = now();
    t.final();

    std::string tmp = pos[1] + ".tmp";
    std::FILE* f = std::fopen(tmp.c_str(), "wb");
    if (!f) fail(4, tmp + ": cannot write: " + std::strerror(errno));
    auto put64 = [f](uint64_t v) { std::fwrite(&v, 8, 1, f); };  // little-endian hosts only
    auto putd = [f](double v) { std::fwrite(&v, 8, 1, f); };
    std::fwrite(OUTPUT_MAGIC, 1, 8, f);
    put64(reset_clocks);
    put64(load_clocks);
    put64(render_clocks);
    put64(dump_clocks);
    put64(fragments);
    put64(passed);
    putd(t1 - t0);
    putd(t2 - t1);
    putd(t3 - t2);
    put64(words.size());
    std::fwrite(words.data(), 4, words.size(), f);
    std::fwrite(END_MAGIC, 1, 8, f);
    if (std::ferror(f) || std::fclose(f) != 0 || std::rename(tmp.c_str(), pos[1].c_str()) != 0)
        fail(4, pos[1] + ": write failed: " + std::strerror(errno));
    std::fprintf(stderr, "visaplus_frame: %" PRIu64 " records, %" PRIu64 " fragments, %" PRIu64
                 " clocks (load %" PRIu64 ", render %" PRIu64 ", scan-out %" PRIu64 ") in %.2f s\n",
                 prog.n_records, fragments, b.clocks, load_clocks, render_clocks, dump_clocks,
                 t3 - t0);
    return 0;
}
