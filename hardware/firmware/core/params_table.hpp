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

// Param.interval(): "{pid, ws}", "{0.001, 0.0015} ", "[1, 350]", "(0, inf)".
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

// Param.check: appends why `value` is not acceptable to `reason` and returns false, or true.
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

// check_all(): every value, then the cross-checks.
inline bool check_all(const double* v, Error& err) {
    for (std::size_t i = 0; i < kParamCount; ++i) {
        Text reason;
        if (!check_param(kSchema[i], v[i], reason)) {
            err.code = kErrBadParam;
            err.index = std::uint8_t(i);
            err.msg.add(kSchema[i].name).add(' ').add(reason.s);
            return false;
        }
    }
    return cross_check(v, err);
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

// schema_hash(): the first 8 bytes of SHA-256 of the schema's wire bytes.
inline void schema_hash(std::uint8_t out[kHashSize]) {
    Sha256 h;
    encode_schema(h);
    h.finish(out, kHashSize);
}

// values_hash(): SHA-256(schema hash ‖ values as f64 LE)[:8].
inline void values_hash(const std::uint8_t shash[kHashSize], const double* v, std::size_t n,
                        std::uint8_t out[kHashSize]) {
    Sha256 h;
    h.update(shash, kHashSize);
    for (std::size_t i = 0; i < n; ++i) {
        std::uint8_t b[8];
        std::memcpy(b, &v[i], 8);
        h.update(b, 8);
    }
    h.finish(out, kHashSize);
}

// ParamTable: applied and staged values. stage() writes the staging copy; commit() makes it the
// applied set in one copy, after the cross-checks, or leaves everything as it was.
class ParamTable {
public:
    ParamTable() {
        for (std::size_t i = 0; i < kParamCount; ++i) applied_[i] = staged_[i] = kSchema[i].def;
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

    void discard() { std::memcpy(staged_, applied_, sizeof applied_); }

    bool commit(Error& err) {
        if (!cross_check(staged_, err)) return false;
        std::memcpy(applied_, staged_, sizeof applied_);
        return true;
    }

    // A complete set (LOAD, boot), validated like a commit; on failure nothing changes.
    bool replace(const double* values, Error& err) {
        if (!check_all(values, err)) return false;
        std::memcpy(applied_, values, sizeof applied_);
        std::memcpy(staged_, values, sizeof staged_);
        return true;
    }

    const double* applied() const { return applied_; }
    const double* staged() const { return staged_; }
    double operator[](std::size_t i) const { return applied_[i]; }
    const std::uint8_t* schema_hash_bytes() const { return shash_; }
    void hash(std::uint8_t out[kHashSize]) const {
        values_hash(shash_, applied_, kParamCount, out);
    }

private:
    double applied_[kParamCount];
    double staged_[kParamCount];
    std::uint8_t shash_[kHashSize];
};

}  // namespace fpic
