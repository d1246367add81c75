// C ABI of the host build (for the ctypes cross-check). Scalars cross the ABI as double; the
// core runs in FPIC_SCALAR (double by default; -DFPIC_SCALAR=float for the DUE's type).
// No heap: controllers live in a static pool.
#include <cstddef>
#include <cstdint>

#include "cobs.hpp"
#include "controller.hpp"
#include "crc.hpp"
#include "frames.hpp"
#include "hal.hpp"
#include "rotation.hpp"
#include "weights.hpp"

#ifndef FPIC_SCALAR
#define FPIC_SCALAR double
#endif

using Scalar = FPIC_SCALAR;

extern "C" {

struct fpic_params {
    int block;
    int deformation;
    int H;
    int reserved;
    double dt, Lambda, lam, p, eps;
    double lambda_a, R, qdd_max, eps_rot, ramp_steps;
    double f_c, resolution, pwm_limit;
};

// A decoded frame, its payload copied out (up to fpic::kMaxDecodedBody - 6 bytes).
struct fpic_frame {
    int version;
    int type;
    int seq;
    int payload_len;
    unsigned char payload[fpic::kMaxDecodedBody];
};

struct fpic_output {
    double pwm, qdd_des, qdd_def, angle;
    double q_meas, qd_meas, qdd_meas, e_meas;
    int status;
    int reserved;
};

}  // extern "C"

namespace {
constexpr int kPool = 8;
fpic::Controller<Scalar> g_pool[kPool];
bool g_used[kPool];

fpic::ControllerParams<Scalar> convert(const fpic_params& p) {
    fpic::ControllerParams<Scalar> q{};
    q.block = p.block;
    q.deformation = p.deformation;
    q.dt = Scalar(p.dt);
    q.Lambda = Scalar(p.Lambda);
    q.lam = Scalar(p.lam);
    q.p = Scalar(p.p);
    q.eps = Scalar(p.eps);
    q.H = p.H;
    q.lambda_a = Scalar(p.lambda_a);
    q.R = Scalar(p.R);
    q.qdd_max = Scalar(p.qdd_max);
    q.eps_rot = Scalar(p.eps_rot);
    q.ramp_steps = Scalar(p.ramp_steps);
    q.f_c = Scalar(p.f_c);
    q.resolution = Scalar(p.resolution);
    q.pwm_limit = Scalar(p.pwm_limit);
    return q;
}
}  // namespace

extern "C" {

int fpic_scalar_size(void) { return int(sizeof(Scalar)); }

// Returns a handle ≥ 0, -1 on invalid parameters, -2 when the pool is full.
int fpic_create(const fpic_params* p) {
    for (int h = 0; h < kPool; ++h) {
        if (g_used[h]) continue;
        if (!g_pool[h].configure(convert(*p))) return -1;
        g_used[h] = true;
        return h;
    }
    return -2;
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

static void copy_out(const fpic::ControllerOutput<Scalar>& o, fpic_output* out) {
    out->pwm = o.pwm;
    out->qdd_des = o.qdd_des;
    out->qdd_def = o.qdd_def;
    out->angle = o.angle;
    out->q_meas = o.q_meas;
    out->qd_meas = o.qd_meas;
    out->qdd_meas = o.qdd_meas;
    out->e_meas = o.e_meas;
    out->status = o.status;
    out->reserved = 0;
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

}  // extern "C"
