// C ABI of the host build (for the ctypes cross-check). Scalars cross the ABI as double; the
// core runs in FPIC_SCALAR (double by default; -DFPIC_SCALAR=float for the DUE's type).
// No heap: controllers live in a static pool.
#include <cstddef>
#include <cstdint>

#include "app.hpp"
#include "capi_types.hpp"
#include "cobs.hpp"
#include "controller.hpp"
#include "crc.hpp"
#include "digest.hpp"
#include "frames.hpp"
#include "hal.hpp"
#include "limits.hpp"
#include "messages.hpp"
#include "params_table.hpp"
#include "rotation.hpp"
#include "storage.hpp"
#include "text.hpp"
#include "weights.hpp"

#ifndef FPIC_SCALAR
#define FPIC_SCALAR double
#endif

using Scalar = FPIC_SCALAR;

extern "C" {

// A decoded frame, its payload copied out (up to fpic::kMaxDecodedBody - 6 bytes).
struct fpic_frame {
    int version;
    int type;
    int seq;
    int payload_len;
    unsigned char payload[fpic::kMaxDecodedBody];
};

}  // extern "C"

namespace {
constexpr int kPool = 8;
fpic::Controller<Scalar> g_pool[kPool];
bool g_used[kPool];
fpic::Kernel g_kernel;  // fpic_create_kernel's (namespace scope: no static guard)
using fpic::capi::convert;
using fpic::capi::copy_out;
}  // namespace

extern "C" {

int fpic_scalar_size(void) { return int(sizeof(Scalar)); }

// Returns a handle ≥ 0, -1 on invalid parameters, -2 when the pool is full.
int fpic_create(const fpic_params* p) {
    for (int h = 0; h < kPool; ++h) {
        if (g_used[h]) continue;
        if (!g_pool[h].configure(convert<Scalar>(*p))) return -1;
        g_used[h] = true;
        return h;
    }
    return -2;
}

// The same with a kernel (capi::make_kernel: kind 0 paper, 1 soe with rates a and weights b,
// 2 taps a; n terms): -1 on invalid parameters or kernel.
int fpic_create_kernel(const fpic_params* p, int kind, int n, const double* a, const double* b) {
    fpic::Kernel& k = g_kernel;
    if (!fpic::capi::make_kernel(kind, n, a, b, k)) return -1;
    for (int h = 0; h < kPool; ++h) {
        if (g_used[h]) continue;
        if (!g_pool[h].configure(convert<Scalar>(*p), &k)) return -1;
        g_used[h] = true;
        return h;
    }
    return -2;
}

// The cost model (kernel.hpp): seconds of one board tick with this kernel.
double fpic_tick_seconds(int kind, int n, int H) {
    return fpic::tick_seconds(std::uint8_t(kind), std::size_t(n), std::size_t(H));
}

static bool valid(int h) { return h >= 0 && h < kPool && g_used[h]; }

int fpic_destroy(int h) {
    if (!valid(h)) return -1;
    g_used[h] = false;
    return 0;
}

int fpic_reset(int h) {
    if (!valid(h)) return -1;
    g_pool[h].reset();
    return 0;
}

int fpic_step(int h, double position, double q_nom, double qd_nom, double qdd_nom, int first,
              fpic_output* out) {
    if (!valid(h) || out == nullptr) return -1;
    copy_out(g_pool[h].step(Scalar(position), Scalar(q_nom), Scalar(qd_nom), Scalar(qdd_nom),
                            first != 0),
             out);
    return 0;
}

// The same step from an integer encoder count (q = count·resolution), as on the board.
int fpic_step_count(int h, std::int32_t count, double q_nom, double qd_nom, double qdd_nom,
                    int first, fpic_output* out) {
    if (!valid(h) || out == nullptr) return -1;
    copy_out(g_pool[h].step_count(count, Scalar(q_nom), Scalar(qd_nom), Scalar(qdd_nom),
                                  first != 0),
             out);
    return 0;
}

// Block-level step without sensing: q̈Des from (e, ė, q̈N) directly (block state of handle h).
int fpic_block_step(int h, double e, double ed, double qdd_nom, int first, double* qdd_des) {
    if (!valid(h) || qdd_des == nullptr) return -1;
    fpic::Controller<Scalar>& c = g_pool[h];
    if (first) c.reset();
    const fpic::Gains<Scalar> g = fpic::ramp_gains(c.prm.Lambda, c.prm.lam, c.prm.ramp_steps, c.i);
    *qdd_des = c.prm.block == fpic::kBlockPID
                   ? c.pid.step(g, Scalar(e), Scalar(ed), Scalar(qdd_nom), c.prm.dt)
                   : c.wspd.step(g, c.c, Scalar(e), Scalar(ed), Scalar(qdd_nom), c.prm.dt);
    ++c.i;
    return 0;
}

// Algorithm 1 for n = 1: first component of O·C, the angle, and the R guard flag.
int fpic_rotate(double A, double B, double C, double R, double lambda_a, double eps_rot,
                double* oc, double* angle) {
    const fpic::RotationResult<Scalar> r = fpic::rotate(
        Scalar(A), Scalar(B), Scalar(C), Scalar(R), Scalar(lambda_a), Scalar(eps_rot));
    if (oc) *oc = r.oc;
    if (angle) *angle = r.angle;
    return r.exceeded ? 1 : 0;
}

// The normalised forgetting weights (kMaxHistory of them) into out; 0 on success.
int fpic_weights(double p, double eps, int H, double* out) {
    Scalar c[fpic::kMaxHistory];
    if (H < 1 || !fpic::forgetting_weights(Scalar(p), Scalar(eps), std::size_t(H), c)) return -1;
    for (std::size_t l = 0; l < fpic::kMaxHistory; ++l) out[l] = c[l];
    return 0;
}

int fpic_max_history(void) { return int(fpic::kMaxHistory); }

// ---- protocol codec (crc.hpp, cobs.hpp, frames.hpp) ----

unsigned fpic_crc16(const unsigned char* data, size_t n) { return fpic::crc16(data, n); }

// Encoded length, -1 when cap is too small.
int fpic_cobs_encode(const unsigned char* in, size_t n, unsigned char* out, size_t cap) {
    const std::size_t r = fpic::cobs_encode(in, n, out, cap);
    return r == 0 ? -1 : int(r);
}

// Decoded length, -1 on a malformed encoding (or no room).
int fpic_cobs_decode(const unsigned char* in, size_t n, unsigned char* out, size_t cap) {
    std::size_t len = 0;
    return fpic::cobs_decode(in, n, out, cap, &len) ? int(len) : -1;
}

// Wire bytes (COBS + 0x00) of one frame; -1 when the payload is too large or cap too small.
int fpic_frame_encode(int version, int seq, int type, const unsigned char* payload,
                      size_t payload_len, unsigned char* out, size_t cap) {
    const std::size_t r =
        fpic::frame_encode(std::uint8_t(version), std::uint16_t(seq), std::uint8_t(type),
                           payload, payload_len, out, cap);
    return r == 0 ? -1 : int(r);
}

static void copy_frame(const fpic::Frame& f, fpic_frame* out) {
    out->version = f.version;
    out->type = f.type;
    out->seq = f.seq;
    out->payload_len = int(f.payload_len);
    for (std::size_t i = 0; i < f.payload_len; ++i) out->payload[i] = f.payload[i];
}

// 0 and the frame in *out, or the reason (fpic::FrameStatus: 1 oversized, 2 cobs, 3 short,
// 4 crc) the chunk is dropped.
int fpic_frame_decode(const unsigned char* chunk, size_t n, fpic_frame* out) {
    static std::uint8_t body[fpic::kMaxDecodedBody];
    fpic::Frame f{};
    const fpic::FrameStatus s = fpic::frame_decode(chunk, n, body, sizeof body, &f);
    if (s == fpic::kFrameOk && out != nullptr) copy_frame(f, out);
    return int(s);
}

int fpic_max_payload(void) { return int(fpic::kMaxPayload); }
int fpic_max_encoded(void) { return int(fpic::kMaxEncoded); }

// Stream readers: a static pool (no heap).
static constexpr int kReaders = 4;
static fpic::FrameReader g_readers[kReaders];
static bool g_reader_used[kReaders];

int fpic_reader_create(void) {
    for (int h = 0; h < kReaders; ++h) {
        if (g_reader_used[h]) continue;
        g_readers[h] = fpic::FrameReader();
        g_reader_used[h] = true;
        return h;
    }
    return -2;
}

int fpic_reader_destroy(int h) {
    if (h < 0 || h >= kReaders || !g_reader_used[h]) return -1;
    g_reader_used[h] = false;
    return 0;
}

// Feeds n bytes; every frame completed is appended to out as version u8, seq u16 LE, type u8,
// payload length u16 LE, payload (cap = n + fpic_max_encoded() always suffices: a frame
// takes fewer bytes here than on the wire, and at most kMaxEncoded were buffered before).
// Returns the bytes written, -1 on a bad handle or no room.
int fpic_reader_feed(int h, const unsigned char* data, size_t n, unsigned char* out,
                     size_t cap) {
    if (h < 0 || h >= kReaders || !g_reader_used[h]) return -1;
    fpic::FrameReader& r = g_readers[h];
    std::size_t o = 0;
    for (std::size_t i = 0; i < n; ++i) {
        if (!r.feed(data[i])) continue;
        const fpic::Frame& f = r.frame();
        if (o + 6 + f.payload_len > cap) return -1;
        out[o++] = f.version;
        out[o++] = std::uint8_t(f.seq & 0xFF);
        out[o++] = std::uint8_t(f.seq >> 8);
        out[o++] = f.type;
        out[o++] = std::uint8_t(f.payload_len & 0xFF);
        out[o++] = std::uint8_t(f.payload_len >> 8);
        for (std::size_t k = 0; k < f.payload_len; ++k) out[o++] = f.payload[k];
    }
    return int(o);
}

// Dropped-chunk counters (oversized, cobs, short, crc) into counts[4] and the bytes buffered.
int fpic_reader_errors(int h, unsigned counts[4]) {
    if (h < 0 || h >= kReaders || !g_reader_used[h]) return -1;
    for (int k = 0; k < 4; ++k)
        counts[k] = g_readers[h].errors(static_cast<fpic::FrameStatus>(k + 1));
    return int(g_readers[h].buffered());
}

// ---- application layer (params_table.hpp, storage.hpp, app.hpp) ----

static int copy_text(const fpic::Text& t, char* out, size_t cap) {
    if (out == nullptr || cap == 0) return int(t.n);
    size_t i = 0;
    for (; i < t.n && i + 1 < cap; ++i) out[i] = t.s[i];
    out[i] = 0;
    return int(t.n);
}

// f"{v:g}" into out (NUL-terminated); returns its length.
int fpic_format_g(double v, char* out, size_t cap) {
    fpic::Text t;
    t.add_g(v);
    return copy_text(t, out, cap);
}

int fpic_param_count(void) { return int(fpic::kParamCount); }

// The schema's wire bytes (HELLO) into out; returns their number (-1: cap too small).
int fpic_schema(unsigned char* out, size_t cap) {
    fpic::BufferSink s{out, cap};
    fpic::encode_schema(s);
    return s.n <= cap ? int(s.n) : -1;
}

void fpic_schema_hash(unsigned char out[8]) { fpic::schema_hash(out); }

void fpic_values_hash(const double* values, unsigned char out[8]) {
    unsigned char h[8];
    fpic::schema_hash(h);
    fpic::values_hash(h, values, fpic::kParamCount, fpic::kPaperKernel, out);
}

// ParamTable.stage on a fresh table: 0 when accepted, else the ERROR code, *index and the
// message (str(ParamError)) in msg.
int fpic_param_stage(int index, double value, int* err_index, char* msg, size_t cap) {
    fpic::ParamTable t;
    fpic::Error e;
    if (t.stage(index, value, e)) return 0;
    if (err_index) *err_index = e.index;
    copy_text(e.msg, msg, cap);
    return e.code;
}

// check_all on kParamCount values: 0, or the code, *index and message.
int fpic_param_check_all(const double* values, int* err_index, char* msg, size_t cap) {
    fpic::Error e;
    if (fpic::check_all(values, e)) return 0;
    if (err_index) *err_index = e.index;
    copy_text(e.msg, msg, cap);
    return e.code;
}

int fpic_slot_size(void) { return int(fpic::kSlotSize); }

// hal.hpp's BTS7960 split of a signed duty: *rpwm, *lpwm in counts of full_scale.
void fpic_bts7960_split(double duty, unsigned full_scale, unsigned* rpwm, unsigned* lpwm) {
    const fpic::BridgeDuty d = fpic::bts7960_split(float(duty), std::uint16_t(full_scale));
    *rpwm = d.rpwm;
    *lpwm = d.lpwm;
}

// The firmware on a host "board": serial and flash in RAM, the clock and encoder set by the
// caller. A static pool (no heap).
struct HostBoard {
    static constexpr size_t kRx = 4096, kTx = 16384, kFlash = 2 * fpic::kSlotSize + 1024;
    std::int32_t count = 0;
    float pwm = 0.0f;
    std::uint32_t now_us = 0;
    unsigned char rx[kRx];
    size_t rx_head = 0, rx_len = 0;
    unsigned char tx[kTx];
    size_t tx_len = 0;
    size_t tx_room = kTx;  // serial_write takes at most this many bytes per call (tests)
    unsigned char flash[kFlash];
    size_t flash_n = 2 * fpic::kSlotSize;
    long write_limit = -1;  // the next flash write stops after that many bytes and fails
    bool read_fails = false;
    size_t stride = fpic::kSlotSize;  // offset of slot 1 (hal.hpp's optional member)

    std::int32_t encoder_count() { return count; }
    void pwm_write(float duty) { pwm = duty; }
    std::uint32_t micros() { return now_us; }
    size_t serial_read(std::uint8_t* buf, size_t cap) {
        size_t n = rx_len < cap ? rx_len : cap;
        for (size_t i = 0; i < n; ++i) buf[i] = rx[rx_head + i];
        rx_head += n;
        rx_len -= n;
        if (rx_len == 0) rx_head = 0;
        return n;
    }
    size_t serial_write(const std::uint8_t* buf, size_t n) {
        size_t k = kTx - tx_len;
        if (k > tx_room) k = tx_room;
        if (n < k) k = n;
        for (size_t i = 0; i < k; ++i) tx[tx_len + i] = buf[i];
        tx_len += k;
        return k;
    }
    size_t flash_size() { return flash_n; }
    size_t flash_slot_stride() { return stride; }
    bool flash_read(size_t off, std::uint8_t* buf, size_t n) {
        if (read_fails || off + n > flash_n) return false;
        for (size_t i = 0; i < n; ++i) buf[i] = flash[off + i];
        return true;
    }
    bool flash_write(size_t off, const std::uint8_t* buf, size_t n) {
        if (off + n > flash_n) return false;
        size_t k = n;
        const long limit = write_limit;
        write_limit = -1;
        if (limit >= 0 && size_t(limit) < n) k = size_t(limit);
        for (size_t i = 0; i < k; ++i) flash[off + i] = buf[i];
        return k == n;
    }
};

static constexpr int kApps = 2;
static HostBoard g_boards[kApps];
static fpic::App<Scalar, HostBoard> g_apps[kApps] = {fpic::App<Scalar, HostBoard>(g_boards[0]),
                                                     fpic::App<Scalar, HostBoard>(g_boards[1])};
static bool g_app_used[kApps];

static bool app_valid(int h) { return h >= 0 && h < kApps && g_app_used[h]; }

// A firmware instance booted on `flash` (n bytes, the two slots; nullptr: 2 × kSlotSize blank 0xFF
// bytes) at time 0, slot 1 at `stride` (0: right after slot 0, the emulator's file layout):
// returns a handle ≥ 0 (-1 when n or the stride is too large, -2 when the pool is full). The
// boot HELLO is waiting in its output.
int fpic_app_create_strided(const unsigned char* flash, size_t n, size_t stride) {
    if (n > HostBoard::kFlash || stride + fpic::kSlotSize > HostBoard::kFlash) return -1;
    for (int h = 0; h < kApps; ++h) {
        if (g_app_used[h]) continue;
        HostBoard& b = g_boards[h];
        b.count = 0;
        b.pwm = 0.0f;
        b.now_us = 0;
        b.rx_head = b.rx_len = b.tx_len = 0;
        b.tx_room = HostBoard::kTx;
        b.write_limit = -1;
        b.read_fails = false;
        b.stride = stride ? stride : fpic::kSlotSize;
        b.flash_n = flash ? n : 2 * fpic::kSlotSize;
        for (size_t i = 0; i < HostBoard::kFlash; ++i) b.flash[i] = flash && i < n ? flash[i] : 0xFF;
        g_app_used[h] = true;
        g_apps[h].begin();
        g_apps[h].poll();
        return h;
    }
    return -2;
}

int fpic_app_create(const unsigned char* flash, size_t n) {
    return fpic_app_create_strided(flash, n, 0);
}

int fpic_app_destroy(int h) {
    if (!app_valid(h)) return -1;
    g_app_used[h] = false;
    return 0;
}

// Bytes from the host: received and handled (poll() until all are read). Returns 0, -1 on a
// bad handle, -2 when they do not fit the receive buffer.
int fpic_app_feed(int h, const unsigned char* data, size_t n) {
    if (!app_valid(h)) return -1;
    HostBoard& b = g_boards[h];
    size_t done = 0;
    while (done < n) {
        size_t k = n - done;
        if (k > HostBoard::kRx - b.rx_len) k = HostBoard::kRx - b.rx_len;
        if (k == 0) return -2;
        for (size_t i = 0; i < k; ++i) b.rx[b.rx_head + b.rx_len + i] = data[done + i];
        b.rx_len += k;
        done += k;
        while (b.rx_len) g_apps[h].poll();
    }
    g_apps[h].poll();
    return 0;
}

// One poll() with nothing received (the watchdog, the output).
int fpic_app_poll(int h) {
    if (!app_valid(h)) return -1;
    g_apps[h].poll();
    return 0;
}

// The bytes the firmware has sent (up to cap; the rest stays for the next call).
int fpic_app_take(int h, unsigned char* out, size_t cap) {
    if (!app_valid(h)) return -1;
    g_apps[h].poll();
    HostBoard& b = g_boards[h];
    const size_t k = b.tx_len < cap ? b.tx_len : cap;
    for (size_t i = 0; i < k; ++i) out[i] = b.tx[i];
    for (size_t i = k; i < b.tx_len; ++i) b.tx[i - k] = b.tx[i];
    b.tx_len -= k;
    return int(k);
}

int fpic_app_set_time(int h, unsigned long now_us) {
    if (!app_valid(h)) return -1;
    g_boards[h].now_us = std::uint32_t(now_us);
    return 0;
}

int fpic_app_set_encoder(int h, std::int32_t count) {
    if (!app_valid(h)) return -1;
    g_boards[h].count = count;
    return 0;
}

// serial_write takes at most `room` bytes per call from now on (a slow link).
int fpic_app_set_tx_room(int h, size_t room) {
    if (!app_valid(h)) return -1;
    g_boards[h].tx_room = room;
    return 0;
}

// One control period with the encoder at `count`: *pwm the duty written. Returns 1 while an
// experiment runs after the tick, 0 when none does, -1 on a bad handle.
int fpic_app_tick(int h, std::int32_t count, double* pwm) {
    if (!app_valid(h)) return -1;
    g_boards[h].count = count;
    g_apps[h].tick();
    if (pwm) *pwm = g_boards[h].pwm;
    return g_apps[h].running() ? 1 : 0;
}

int fpic_app_running(int h) { return app_valid(h) ? int(g_apps[h].running()) : -1; }

// The flash image (n bytes at most) into out; returns its size.
int fpic_app_flash(int h, unsigned char* out, size_t cap) {
    if (!app_valid(h)) return -1;
    const HostBoard& b = g_boards[h];
    for (size_t i = 0; i < b.flash_n && i < cap; ++i) out[i] = b.flash[i];
    return int(b.flash_n);
}

// The next flash write writes only `limit` bytes, then fails (a power cut mid-write).
int fpic_app_flash_cut(int h, long limit) {
    if (!app_valid(h)) return -1;
    g_boards[h].write_limit = limit;
    return 0;
}

// The applied values (kParamCount doubles) and the reader's drop counters.
int fpic_app_applied(int h, double* out) {
    if (!app_valid(h)) return -1;
    for (size_t i = 0; i < fpic::kParamCount; ++i) out[i] = g_apps[h].table()[i];
    return int(fpic::kParamCount);
}

unsigned fpic_app_tx_dropped(int h) { return app_valid(h) ? g_apps[h].tx_dropped() : 0; }

}  // extern "C"
