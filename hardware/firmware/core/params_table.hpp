// The rig's parameter table, as hardware/params_table.py: the schema of firmware 1.0 (names,
// kinds, units, ranges, defaults; order = index on the wire: kSchema and the kP_<name> indices
// of params_generated.hpp, generated from fpic_jax.PARAMS), validation with the same messages
// and indices as ParamError, staging, discard, atomic commit with the cross-checks, the schema's
// wire encoding (carried in HELLO), its hash and the values hash (SHA-256 prefixes). Values are
// double whatever the controller's scalar type (they travel as f64). No heap.
#pragma once
#include <cstddef>
#include <cstdint>
#include <cstring>

#include "digest.hpp"
#include "kernel.hpp"
#include "messages.hpp"
#include "params_generated.hpp"
#include "text.hpp"

namespace fpic {

// ERROR codes (messages.ErrorCode).
enum ErrorCode : std::uint8_t {
    kErrBadVersion = 1,
    kErrUnknownType = 2,
    kErrBadPayload = 3,
    kErrBadParam = 4,
    kErrCrossCheck = 5,
    kErrBusy = 6,
    kErrStorage = 7,
    kErrSession = 8,  // COMMIT of a session that does not hold the whole staged set
    kErrEstopped = 9,  // protocol 4: START while the ESTOP latch is set (RESET clears it)
};
constexpr std::uint8_t kNoParam = 0xFF;

// A refused request: code, parameter index (kNoParam: none) and the message, str(ParamError)
// = "<name> <reason>".
struct Error {
    std::uint8_t code = 0;
    std::uint8_t index = kNoParam;
    Text msg;
};

namespace detail {
inline bool finite(double v) { return v == v && v - v == v - v; }
// int(v) == v for a finite v (no libm: the ARM object may use only a few libm functions).
inline bool integral(double v) {
    if (!(v < 4503599627370496.0 && v > -4503599627370496.0)) return true;  // |v| ≥ 2^52
    return double(static_cast<long long>(v)) == v;
}
}  // namespace detail

// TableEntry.interval(): "{pid, ws}", "{0.001, 0.0015} ", "[1, 350]", "(0, inf)".
inline void add_interval(Text& t, const ParamSpec& p) {
    if (p.kind == kKindEnum || p.kind == kKindChoice) {
        t.add('{');
        for (int i = 0; i < p.n_choices; ++i) {
            if (i) t.add(", ");
            if (p.kind == kKindEnum) t.add(p.names[i]);
            else t.add_g(p.values[i]);
        }
        t.add('}');
        return;
    }
    t.add(p.lo_inc ? '[' : '(').add_g(p.lo).add(", ").add_g(p.hi).add(p.hi_inc ? ']' : ')');
}

// Python's str.replace("  ", " ") (non-overlapping, left to right).
inline void collapse_double_spaces(Text& t) {
    std::size_t w = 0;
    for (std::size_t r = 0; r < t.n;) {
        if (t.s[r] == ' ' && r + 1 < t.n && t.s[r + 1] == ' ') {
            t.s[w++] = ' ';
            r += 2;
        } else {
            t.s[w++] = t.s[r++];
        }
    }
    t.n = w;
    t.s[w] = 0;
}

// TableEntry.check: appends why `value` is not acceptable to `reason` and returns false, or true.
inline bool check_param(const ParamSpec& p, double value, Text& reason) {
    if (!detail::finite(value)) {
        reason.add("must be finite, got ").add_repr(value);
        return false;
    }
    if (p.kind == kKindEnum) {
        if (!detail::integral(value) || !(value >= 0 && value < p.n_choices)) {
            reason.add("must be one of ");
            add_interval(reason, p);
            reason.add(" (index 0..").add_int(p.n_choices - 1).add(')');
            return false;
        }
        return true;
    }
    if (p.kind == kKindChoice) {
        for (int i = 0; i < p.n_choices; ++i)
            if (value == p.values[i]) return true;
        reason.add("must be one of ");
        add_interval(reason, p);
        reason.add(' ').add(p.unit).add(", got ").add_g(value);
        return false;
    }
    if (p.kind == kKindInt && !detail::integral(value)) {
        reason.add("must be an integer, got ").add_g(value);
        return false;
    }
    const bool ok_lo = p.lo_inc ? value >= p.lo : value > p.lo;
    const bool ok_hi = p.hi_inc ? value <= p.hi : value < p.hi;
    if (!(ok_lo && ok_hi)) {
        Text r;
        r.add("must be in ");
        add_interval(r, p);
        r.add(' ').add(p.unit).add(", got ").add_g(value);
        collapse_double_spaces(r);
        reason.add(r.s);
        return false;
    }
    return true;
}

// cross_check(): R > qdd_max, f_c < 1/(2 dt); fills err (CROSS_CHECK) and returns false.
inline bool cross_check(const double* v, Error& err) {
    if (v[kP_R] <= v[kP_qdd_max]) {
        err.code = kErrCrossCheck;
        err.index = kP_R;
        err.msg.add("R/qdd_max R (").add_g(v[kP_R]).add(") must exceed qdd_max (");
        err.msg.add_g(v[kP_qdd_max]).add(") so that no norm reaches R");
        return false;
    }
    if (v[kP_f_c] >= 0.5 / v[kP_dt]) {
        err.code = kErrCrossCheck;
        err.index = kP_f_c;
        err.msg.add("f_c/dt f_c (").add_g(v[kP_f_c]);
        err.msg.add(" Hz) must be below the Nyquist frequency 1/(2 dt) = ");
        err.msg.add_g(0.5 / v[kP_dt]).add(" Hz");
        return false;
    }
    return true;
}

// encode_schema(): the schema's wire bytes, one at a time into sink.put(byte).
template <typename Sink>
void encode_schema(Sink& sink) {
    auto put_f64 = [&sink](double x) {
        std::uint8_t b[8];
        std::memcpy(b, &x, 8);  // little-endian hosts and the Cortex-M3
        for (int i = 0; i < 8; ++i) sink.put(b[i]);
    };
    auto put_text = [&sink](const char* s) {
        const std::size_t n = detail::length(s);
        sink.put(std::uint8_t(n));
        for (std::size_t i = 0; i < n; ++i) sink.put(std::uint8_t(s[i]));
    };
    sink.put(std::uint8_t(kParamCount));
    for (const ParamSpec& p : kSchema) {
        sink.put(std::uint8_t(p.kind));
        sink.put(std::uint8_t((p.lo_inc ? 1 : 0) | (p.hi_inc ? 2 : 0)));
        put_f64(p.lo);
        put_f64(p.hi);
        put_f64(p.def);
        put_text(p.name);
        put_text(p.unit);
        sink.put(p.n_choices);
        for (int i = 0; i < p.n_choices; ++i) {
            if (p.kind == kKindEnum) put_text(p.names[i]);
            else put_f64(p.values[i]);
        }
    }
}

// A sink into a caller's buffer (counts what did not fit as well).
struct BufferSink {
    std::uint8_t* out;
    std::size_t cap;
    std::size_t n = 0;
    void put(std::uint8_t b) {
        if (n < cap) out[n] = b;
        ++n;
    }
};

struct CountSink {
    std::size_t n = 0;
    void put(std::uint8_t) { ++n; }
};

inline std::size_t schema_size() {
    CountSink c;
    encode_schema(c);
    return c.n;
}

constexpr std::size_t kHashSize = 8;

namespace detail {
template <typename Sink>
void put_f64(Sink& sink, double x) {
    std::uint8_t b[8];
    std::memcpy(b, &x, 8);
    for (int i = 0; i < 8; ++i) sink.put(b[i]);
}
template <typename Sink>
void put_u16(Sink& sink, std::uint16_t v) {
    sink.put(std::uint8_t(v & 0xFF));
    sink.put(std::uint8_t(v >> 8));
}
}  // namespace detail

// The kernel format and the board's cost model (params_table.KERNEL_SPEC): hashed with the
// schema, not sent.
template <typename Sink>
void encode_kernel_spec(Sink& sink) {
    detail::put_u16(sink, std::uint16_t(kMaxSoe));
    detail::put_u16(sink, std::uint16_t(kMaxTaps));
    const double c[6] = {kTickBase, kTickPerTap, kTickPerTerm, kCyclesPerInstruction, kCpuHz,
                         kTickBudget};
    for (double x : c) detail::put_f64(sink, x);
}

// A kernel's values (RigKernel.pack_values: soe rate/weight f64, taps f32), count from offset.
template <typename Sink, typename K>
void encode_kernel(Sink& sink, const K& k, std::size_t offset = 0,
                   std::size_t count = std::size_t(-1)) {
    for (std::size_t i = offset; i < k.n && i - offset < count; ++i) {
        if (k.kind == kKernelSoe) {
            detail::put_f64(sink, k.r(i));
            detail::put_f64(sink, k.w(i));
        } else if (k.kind == kKernelTaps) {
            const float t = k.tap(i);
            std::uint8_t b[4];
            std::memcpy(b, &t, 4);
            for (int j = 0; j < 4; ++j) sink.put(b[j]);
        }
    }
}

// Bytes of one wire value of a kind (0: paper, unknown).
inline std::size_t kernel_value_size(std::uint8_t kind) {
    return kind == kKernelSoe ? 16 : kind == kKernelTaps ? 4 : 0;
}

// schema_hash(): the first 8 bytes of SHA-256 of the schema's wire bytes and the kernel spec.
inline void schema_hash(std::uint8_t out[kHashSize]) {
    Sha256 h;
    encode_schema(h);
    encode_kernel_spec(h);
    h.finish(out, kHashSize);
}

// values_hash(): SHA-256(schema hash ‖ values as f64 LE ‖ kernel kind u8, n u16, values)[:8].
template <typename K>
void values_hash(const std::uint8_t shash[kHashSize], const double* v, std::size_t n,
                 const K& kernel, std::uint8_t out[kHashSize]) {
    Sha256 h;
    h.update(shash, kHashSize);
    for (std::size_t i = 0; i < n; ++i) {
        std::uint8_t b[8];
        std::memcpy(b, &v[i], 8);
        h.update(b, 8);
    }
    h.put(kernel.kind);
    detail::put_u16(h, kernel.n);
    encode_kernel(h, kernel);  // (values_hash takes the applied Kernel)
    h.finish(out, kHashSize);
}

// The paper kernel (no values), as a constant view (Kernel's accessors; no static guard).
struct PaperKernel {
    std::uint8_t kind = kKernelPaper;
    std::uint16_t n = 0;
    double r(std::size_t) const { return 0.0; }
    double w(std::size_t) const { return 0.0; }
    float tap(std::size_t) const { return 0.0f; }
};
constexpr PaperKernel kPaperKernel{};

// check_kernel(): the kernel against the set it is applied with (params_table.check_kernel):
// taps M ≤ H, a normalisable kernel, and the board's cycle (WSPD only). Fills err (CROSS_CHECK
// for the limits named "kernel/…", BAD_PARAM otherwise) and returns false.
// The largest finite float (params_table.F32_MAX): the float build normalises and sums in it.
constexpr double kF32Max = 3.4028234663852886e38;

// check_kernel_size(): K ∈ [1, kMaxSoe] (soe), M ∈ [1, kMaxTaps] (taps), as KERNEL checks n;
// fills err (BAD_PARAM) and returns false.
inline bool check_kernel_size(std::uint8_t kind, std::size_t n, Error& err) {
    static const char* const names[3] = {"paper", "soe", "taps"};
    if (kind != kKernelSoe && kind != kKernelTaps) return true;
    const std::size_t limit = kind == kKernelSoe ? kMaxSoe : kMaxTaps;
    if (n >= 1 && n <= limit) return true;
    err.code = kErrBadParam;
    err.index = kNoParam;
    err.msg.add("kernel ").add(names[kind]).add(kind == kKernelSoe ? " K" : " M");
    err.msg.add(" must be in [1, ").add_int(static_cast<long long>(limit));
    err.msg.add("], got ").add_int(static_cast<long long>(n));
    return false;
}

// check_kernel_value(): wire value i of a kind kernel (soe: rate r, weight w; taps: tap r), as
// KERNEL checks it; fills err (BAD_PARAM) and returns false.
inline bool check_kernel_value(std::uint8_t kind, std::size_t i, double r, double w, Error& err) {
    err.code = kErrBadParam;
    err.index = kNoParam;
    const long long at = static_cast<long long>(i);
    if (kind == kKernelSoe) {
        if (!(r > 0.0 && r <= 1.0)) {
            err.msg.add("kernel rate[").add_int(at).add("] must be in (0, 1], got ").add_g(r);
            return false;
        }
        if (!detail::finite(w)) {
            err.msg.add("kernel weight[").add_int(at).add("] must be finite, got ").add_g(w);
            return false;
        }
    } else if (kind == kKernelTaps && !(detail::finite(r) && r >= 0.0)) {
        err.msg.add("kernel tap[").add_int(at);
        err.msg.add("] must be finite and \xE2\x89\xA5 0, got ").add_g(r);  // ≥
        return false;
    }
    return true;
}

// check_kernel(): the kernel against the set it is applied with (params_table.check_kernel):
// its size and each value (as KERNEL checks them: a stored kernel passes the wire's checks),
// taps M ≤ H, a normalisable kernel whose derived sums are finite (taps: 0 < Σ < the float
// range; soe: Σ|w_k|G_k finite, so that Z and every partial sum are, and Z > 0), and the
// board's cycle (WSPD only). Fills err (CROSS_CHECK for the limits named "kernel/…", BAD_PARAM
// otherwise) and returns false.
template <typename K>
bool check_kernel(const double* v, const K& k, Error& err) {
    if (!check_kernel_size(k.kind, k.n, err)) return false;
    for (std::size_t i = 0; i < k.n; ++i) {
        const bool soe = k.kind == kKernelSoe;
        const double r = soe ? k.r(i) : double(k.tap(i)), w = soe ? k.w(i) : 0.0;
        if (!check_kernel_value(k.kind, i, r, w, err)) return false;
    }
    const std::size_t H = std::size_t(v[kP_H]);
    const double dt = v[kP_dt];
    err.code = kErrBadParam;
    err.index = kNoParam;
    if (k.kind == kKernelTaps) {
        if (k.n > H) {
            err.code = kErrCrossCheck;
            err.index = kP_H;
            err.msg.add("kernel/H taps M = ").add_int(k.n).add(" exceed H = ");
            err.msg.add_int(static_cast<long long>(H));
            return false;
        }
        double sum = 0.0;
        for (std::size_t i = 0; i < k.n; ++i) sum += double(k.tap(i));
        if (!(sum > 0.0)) {
            err.msg.add("kernel taps sum to 0 (no normalisable kernel)");
            return false;
        }
        if (!(sum < kF32Max)) {
            err.msg.add("kernel taps sum beyond the float range (\xCE\xA3 taps \xE2\x89\xA5 ");
            err.msg.add("3.4e38: no normalisable kernel)");  // Σ, ≥
            return false;
        }
    }
    if (k.kind == kKernelSoe) {
        double Z = 0.0, S = 0.0;
        for (std::size_t i = 0; i < k.n; ++i) {
            const double r = k.r(i), d = r - 1.0, w = k.w(i);
            const double G = r == 1.0 ? double(H) : std::expm1(std::log1p(d) * double(H)) / d;
            Z += w * G;
            S += (w < 0.0 ? -w : w) * G;
        }
        if (!(S < HUGE_VAL)) {
            err.msg.add("kernel soe weights overflow (\xCE\xA3 |w_k| G_k is not finite: no ");
            err.msg.add("normalisable kernel)");
            return false;
        }
        if (!(Z > 0.0)) {
            err.msg.add("kernel soe weights give Z = \xCE\xA3 w_k G_k \xE2\x89\xA4 0 ");  // Σ, ≤
            err.msg.add("(no normalisable kernel)");
            return false;
        }
    }
    const bool wspd = int(v[kP_controller]) == 2;
    const double tick = tick_seconds(k.kind, k.n, H);
    const double limit = kTickBudget * dt;
    if (wspd && tick > limit) {
        err.code = kErrCrossCheck;
        err.index = kP_dt;
        err.msg.add("kernel/dt the WSPD tick with ");
        if (k.kind == kKernelSoe) err.msg.add("soe K = ").add_int(k.n);
        else if (k.kind == kKernelTaps) err.msg.add("taps M = ").add_int(k.n);
        else err.msg.add("the paper kernel (H = ").add_int(static_cast<long long>(H)).add(')');
        err.msg.add(" takes ").add_int(static_cast<long long>(tick * 1e6 + 0.5));
        err.msg.add(" \xC2\xB5s (cost model, 84 MHz), over ");  // µ
        err.msg.add_int(static_cast<long long>(kTickBudget * 100 + 0.5)).add(" % of dt = ");
        err.msg.add_int(static_cast<long long>(limit * 1e6 + 0.5));
        err.msg.add(" \xC2\xB5s: the board would miss its cycle");
        return false;
    }
    return true;
}

// check_all(): every value, then the cross-checks (the kernel's with them).
template <typename K = PaperKernel>
bool check_all(const double* v, Error& err, const K& kernel = kPaperKernel) {
    for (std::size_t i = 0; i < kParamCount; ++i) {
        Text reason;
        if (!check_param(kSchema[i], v[i], reason)) {
            err.code = kErrBadParam;
            err.index = std::uint8_t(i);
            err.msg.add(kSchema[i].name).add(' ').add(reason.s);
            return false;
        }
    }
    return cross_check(v, err) && check_kernel(v, kernel, err);
}

// ParamTable: applied and staged values and kernel. stage() and stage_kernel() write the staging
// copy; commit() makes it the applied set in one copy, after the cross-checks, or leaves
// everything as it was. ≈ 17 KB (two kernels of 2000 f32 taps): never a temporary (reset()).
class ParamTable {
public:
    ParamTable() { reset(); }

    void reset() {
        for (std::size_t i = 0; i < kParamCount; ++i) applied_[i] = staged_[i] = kSchema[i].def;
        kernel_.kind = kKernelPaper;
        kernel_.n = 0;
        kernel_staged_ = false;
        received_ = 0;
        schema_hash(shash_);
    }

    bool stage(int index, double value, Error& err) {
        if (index < 0 || index >= int(kParamCount)) {
            err.code = kErrBadParam;
            err.index = kNoParam;
            err.msg.add('#').add_int(index).add(" is not a parameter (the table has ");
            err.msg.add_int(int(kParamCount)).add(')');
            return false;
        }
        Text reason;
        if (!check_param(kSchema[index], value, reason)) {
            err.code = kErrBadParam;
            err.index = std::uint8_t(index);
            err.msg.add(kSchema[index].name).add(' ').add(reason.s);
            return false;
        }
        staged_[index] = value;
        return true;
    }

    // One KERNEL chunk (params_table.ParamTable.stage_kernel): count values from `values`
    // (the payload after its header) at offset of a kind/n kernel; *received: the values
    // staged so far. BAD_PARAM (nothing staged) on a bad kind, n, offset or value.
    bool stage_kernel(std::uint8_t kind, std::uint16_t n, std::uint16_t offset,
                      std::uint8_t count, const std::uint8_t* values, std::uint16_t* received,
                      Error& err) {
        err.code = kErrBadParam;
        err.index = kNoParam;
        static const char* const names[3] = {"paper", "soe", "taps"};
        if (kind > kKernelTaps) {
            err.msg.add("kernel kind must be 0 (paper), 1 (soe) or 2 (taps), got ").add_int(kind);
            return false;
        }
        if (kind == kKernelPaper) {
            count = 0;
            if (n != 0 || offset != 0) {
                err.msg.add("kernel paper takes no values, got n = ").add_int(n);
                return false;
            }
        } else if (!check_kernel_size(kind, n, err)) {
            return false;
        }
        if (offset > 0) {
            const bool same = kernel_staged_ && staging_.kind == kind && staging_.n == n;
            const std::uint16_t expected = same ? received_ : 0;
            if (offset != expected) {
                err.msg.add("kernel chunk at offset ").add_int(offset);
                err.msg.add(" does not continue the staged ").add(names[kind]);
                err.msg.add(" kernel of n = ").add_int(n).add(" (next offset ");
                err.msg.add_int(expected).add(')');
                return false;
            }
        }
        if (std::size_t(offset) + count > n) {
            err.msg.add("kernel chunk of ").add_int(count).add(" values at offset ");
            err.msg.add_int(offset).add(" passes n = ").add_int(n);
            return false;
        }
        const std::size_t size = kernel_value_size(kind);
        for (std::size_t i = 0; i < count; ++i) {
            const std::uint8_t* p = values + i * size;
            const bool soe = kind == kKernelSoe;
            const double r = soe ? get_f64(p) : double(get_f32(p)), w = soe ? get_f64(p + 8) : 0.0;
            if (!check_kernel_value(kind, offset + i, r, w, err)) return false;
        }
        if (offset == 0) {
            staging_.kind = kind;
            staging_.n = n;
            received_ = 0;
            kernel_staged_ = true;
        }
        for (std::size_t i = 0; i < count; ++i) {
            const std::uint8_t* p = values + i * size;
            if (kind == kKernelSoe) {
                staging_.rate[received_] = get_f64(p);
                staging_.weight[received_] = get_f64(p + 8);
            } else {
                staging_.taps[received_] = get_f32(p);
            }
            ++received_;
        }
        *received = received_;
        return true;
    }

    void discard() {
        std::memcpy(staged_, applied_, sizeof applied_);
        kernel_staged_ = false;
    }

    bool commit(Error& err) {
        if (!cross_check(staged_, err)) return false;
        if (kernel_staged_ && received_ != staging_.n) {
            static const char* const names[3] = {"paper", "soe", "taps"};
            err.code = kErrCrossCheck;
            err.index = kNoParam;
            err.msg.add("kernel incomplete: ").add_int(received_).add(" of ");
            err.msg.add_int(staging_.n).add(' ').add(names[staging_.kind]);
            err.msg.add(" values staged");
            return false;
        }
        const Kernel& k = kernel_staged_ ? staging_ : kernel_;
        if (!check_kernel(staged_, k, err)) {
            err.code = kErrCrossCheck;  // every check at COMMIT is a cross-check
            return false;
        }
        std::memcpy(applied_, staged_, sizeof applied_);
        if (kernel_staged_) copy_kernel(staging_, kernel_);
        kernel_staged_ = false;
        return true;
    }

    // A complete set and kernel (LOAD, boot: a Kernel or storage.hpp's KernelView), validated
    // like a commit; on failure nothing changes.
    template <typename K>
    bool replace(const double* values, const K& kernel, Error& err) {
        if (!check_all(values, err, kernel)) return false;
        std::memcpy(applied_, values, sizeof applied_);
        std::memcpy(staged_, values, sizeof staged_);
        copy_kernel(kernel, kernel_);
        kernel_staged_ = false;
        return true;
    }
    bool replace(const double* values, Error& err) { return replace(values, kPaperKernel, err); }

    const double* applied() const { return applied_; }
    const double* staged() const { return staged_; }
    double operator[](std::size_t i) const { return applied_[i]; }
    const Kernel& kernel() const { return kernel_; }
    const std::uint8_t* schema_hash_bytes() const { return shash_; }
    void hash(std::uint8_t out[kHashSize]) const {
        values_hash(shash_, applied_, kParamCount, kernel_, out);
    }

private:
    template <typename K>
    static void copy_kernel(const K& from, Kernel& to) {
        to.kind = from.kind;
        to.n = from.n;
        for (std::size_t i = 0; i < from.n; ++i) {
            if (from.kind == kKernelSoe) {
                to.rate[i] = from.r(i);
                to.weight[i] = from.w(i);
            } else if (from.kind == kKernelTaps) {
                to.taps[i] = from.tap(i);
            }
        }
    }

    double applied_[kParamCount];
    double staged_[kParamCount];
    Kernel kernel_;   // applied
    Kernel staging_;  // staged (kernel_staged_), or LOAD's scratch
    bool kernel_staged_ = false;
    std::uint16_t received_ = 0;
    std::uint8_t shash_[kHashSize];
};

}  // namespace fpic
