// Fixed-capacity text for the ERROR messages, with Python's number formatting: format_g is
// f"{x:g}" (6 significant digits, correctly rounded half-to-even from the exact binary value,
// as CPython's dtoa), so the firmware's messages are byte-identical to hardware/params_table.py.
// No heap, no printf (newlib's would pull in malloc), no libm: the exact decimal digits come
// from a small fixed-size bignum (Dragon4-style digit generation, 1280 bits).
#pragma once
#include <cstddef>
#include <cstdint>
#include <cstring>

namespace fpic {

constexpr std::size_t kMaxText = 240;

// A string of at most kMaxText bytes; appends past the end are cut off (never overflow).
struct Text {
    char s[kMaxText + 1] = {};
    std::size_t n = 0;

    Text& add(const char* t) {
        while (*t && n < kMaxText) s[n++] = *t++;
        s[n] = 0;
        return *this;
    }
    Text& add(char c) {
        if (n < kMaxText) s[n++] = c;
        s[n] = 0;
        return *this;
    }
    Text& add_int(long long v) {
        char buf[24];
        int k = 0;
        const bool neg = v < 0;
        unsigned long long u = neg ? 0ULL - static_cast<unsigned long long>(v)
                                   : static_cast<unsigned long long>(v);
        do {
            buf[k++] = char('0' + u % 10);
            u /= 10;
        } while (u);
        if (neg) add('-');
        while (k) add(buf[--k]);
        return *this;
    }
    Text& add_g(double v);     // f"{v:g}"
    Text& add_repr(double v);  // repr(v) for the non-finite values: nan, inf, -inf
};

namespace detail {

// memcmp/strlen as loops: the ARM object may call only memcpy/memset from the C library.
inline bool same_bytes(const std::uint8_t* a, const std::uint8_t* b, std::size_t n) {
    for (std::size_t i = 0; i < n; ++i)
        if (a[i] != b[i]) return false;
    return true;
}
// (bounded at 255, the schema's u8 lengths; the bound also keeps gcc from making it strlen)
inline std::size_t length(const char* s) {
    std::size_t n = 0;
    while (n < 255 && s[n]) ++n;
    return n;
}

inline std::uint64_t bits_of(double v) {
    std::uint64_t b;
    std::memcpy(&b, &v, sizeof b);
    return b;
}

// Unsigned integer of up to 40 32-bit words, little-endian.
struct Big {
    static constexpr int kWords = 40;
    std::uint32_t w[kWords] = {};
    int n = 0;

    void set(std::uint64_t v) {
        n = 0;
        while (v) {
            w[n++] = std::uint32_t(v);
            v >>= 32;
        }
    }
    void mul_small(std::uint32_t m) {
        std::uint64_t carry = 0;
        for (int i = 0; i < n; ++i) {
            const std::uint64_t x = std::uint64_t(w[i]) * m + carry;
            w[i] = std::uint32_t(x);
            carry = x >> 32;
        }
        if (carry && n < kWords) w[n++] = std::uint32_t(carry);
    }
    void mul_pow10(int k) {
        for (; k >= 9; k -= 9) mul_small(1000000000u);
        static constexpr std::uint32_t p[9] = {1, 10, 100, 1000, 10000, 100000, 1000000,
                                               10000000, 100000000};
        if (k > 0) mul_small(p[k]);
    }
    void shl(int bits) {
        if (n == 0) return;
        const int words = bits / 32, rem = bits % 32;
        if (rem) {
            std::uint32_t carry = 0;
            for (int i = 0; i < n; ++i) {
                const std::uint32_t x = w[i];
                w[i] = (x << rem) | carry;
                carry = x >> (32 - rem);
            }
            if (carry && n < kWords) w[n++] = carry;
        }
        if (words) {
            for (int i = n - 1; i >= 0; --i)
                if (i + words < kWords) w[i + words] = w[i];
            for (int i = 0; i < words; ++i) w[i] = 0;
            n = n + words < kWords ? n + words : kWords;
        }
    }
    int cmp(const Big& b) const {
        if (n != b.n) return n < b.n ? -1 : 1;
        for (int i = n - 1; i >= 0; --i)
            if (w[i] != b.w[i]) return w[i] < b.w[i] ? -1 : 1;
        return 0;
    }
    void sub(const Big& b) {  // *this -= b, *this >= b
        std::int64_t borrow = 0;
        for (int i = 0; i < n; ++i) {
            std::int64_t x = std::int64_t(w[i]) - (i < b.n ? std::int64_t(b.w[i]) : 0) - borrow;
            borrow = x < 0;
            if (x < 0) x += (std::int64_t(1) << 32);
            w[i] = std::uint32_t(x);
        }
        while (n && w[n - 1] == 0) --n;
    }
};

}  // namespace detail

inline Text& Text::add_repr(double v) {
    if (v != v) return add("nan");
    if (v > 0 && v - v != v - v) return add("inf");
    if (v < 0 && v - v != v - v) return add("-inf");
    return add_g(v);  // not used for finite values by the table
}

inline Text& Text::add_g(double v) {
    constexpr int P = 6;  // Python's default precision for 'g'
    const std::uint64_t b = detail::bits_of(v);
    const bool neg = (b >> 63) != 0;
    const int ebits = int((b >> 52) & 0x7FF);
    std::uint64_t m = b & ((std::uint64_t(1) << 52) - 1);
    if (ebits == 0x7FF) return add(m ? "nan" : (neg ? "-inf" : "inf"));
    if (neg) add('-');
    if (ebits == 0 && m == 0) return add('0');
    int e = -1074;
    if (ebits) {
        m |= std::uint64_t(1) << 52;
        e = ebits - 1075;
    }
    // v = m · 2^e. Estimate k = floor(log10 v), then fix it with exact comparisons.
    int bitlen = 0;
    for (std::uint64_t t = m; t; t >>= 1) ++bitlen;
    const double est = double(e + bitlen - 1) * 0.30102999566398120;
    int k = int(est);
    if (double(k) > est) --k;
    detail::Big num, den, t;
    num.set(m);
    den.set(1);
    if (e > 0) num.shl(e);
    if (e < 0) den.shl(-e);
    if (k >= 0) den.mul_pow10(k);
    else num.mul_pow10(-k);
    for (;;) {  // 1 ≤ num/den < 10
        t = den;
        t.mul_small(10);
        if (num.cmp(t) >= 0) {
            den = t;
            ++k;
        } else if (num.cmp(den) < 0) {
            num.mul_small(10);
            --k;
        } else {
            break;
        }
    }
    int dig[P];
    for (int i = 0; i < P; ++i) {
        int d = 0;
        while (num.cmp(den) >= 0) {
            num.sub(den);
            ++d;
        }
        dig[i] = d;
        if (i < P - 1) num.mul_small(10);
    }
    num.mul_small(2);
    const int c = num.cmp(den);
    if (c > 0 || (c == 0 && (dig[P - 1] & 1))) {
        int i = P - 1;
        while (i >= 0 && dig[i] == 9) dig[i--] = 0;
        if (i >= 0) {
            ++dig[i];
        } else {
            dig[0] = 1;
            ++k;
        }
    }
    int last = P - 1;  // strip trailing zeros
    if (k >= -4 && k < P) {
        const int min_last = k > 0 ? k : 0;  // digits before the point stay
        while (last > min_last && dig[last] == 0) --last;
        if (k < 0) {
            add("0.");
            for (int z = 0; z < -k - 1; ++z) add('0');
            for (int i = 0; i <= last; ++i) add(char('0' + dig[i]));
        } else {
            for (int i = 0; i <= last; ++i) {
                if (i == k + 1) add('.');
                add(char('0' + dig[i]));
            }
        }
        return *this;
    }
    while (last > 0 && dig[last] == 0) --last;
    add(char('0' + dig[0]));
    if (last > 0) add('.');
    for (int i = 1; i <= last; ++i) add(char('0' + dig[i]));
    add('e').add(k < 0 ? '-' : '+');
    const int x = k < 0 ? -k : k;
    if (x < 10) add('0');
    return add_int(x);
}

}  // namespace fpic
