// The two digests of the Python side: SHA-256 (FIPS 180-4; the schema and table hashes are its
// first 8 bytes, hardware/params_table.py) and CRC-32 as zlib.crc32 (reflected poly
// 0xEDB88320, init and final XOR 0xFFFFFFFF; the storage slots, hardware/storage.py). Streaming
// (put a byte at a time), no heap; the CRC uses a 16-entry nibble table (64 B of flash).
#pragma once
#include <cstddef>
#include <cstdint>

namespace fpic {

class Sha256 {
public:
    Sha256() {
        static constexpr std::uint32_t h0[8] = {0x6a09e667, 0xbb67ae85, 0x3c6ef372, 0xa54ff53a,
                                                0x510e527f, 0x9b05688c, 0x1f83d9ab, 0x5be0cd19};
        for (int i = 0; i < 8; ++i) h_[i] = h0[i];
    }
    void put(std::uint8_t byte) {
        block_[used_++] = byte;
        ++length_;
        if (used_ == 64) {
            compress();
            used_ = 0;
        }
    }
    void update(const std::uint8_t* data, std::size_t n) {
        for (std::size_t i = 0; i < n; ++i) put(data[i]);
    }
    // The digest's first `n` bytes (n ≤ 32); the object is spent afterwards.
    void finish(std::uint8_t* out, std::size_t n) {
        const std::uint64_t bits = length_ * 8;
        put(0x80);
        while (used_ != 56) put(0x00);
        for (int i = 7; i >= 0; --i) put(std::uint8_t(bits >> (8 * i)));
        for (std::size_t i = 0; i < n && i < 32; ++i)
            out[i] = std::uint8_t(h_[i / 4] >> (24 - 8 * (i % 4)));
    }

private:
    static std::uint32_t rotr(std::uint32_t x, int r) { return (x >> r) | (x << (32 - r)); }
    void compress() {
        static constexpr std::uint32_t k[64] = {
            0x428a2f98, 0x71374491, 0xb5c0fbcf, 0xe9b5dba5, 0x3956c25b, 0x59f111f1, 0x923f82a4,
            0xab1c5ed5, 0xd807aa98, 0x12835b01, 0x243185be, 0x550c7dc3, 0x72be5d74, 0x80deb1fe,
            0x9bdc06a7, 0xc19bf174, 0xe49b69c1, 0xefbe4786, 0x0fc19dc6, 0x240ca1cc, 0x2de92c6f,
            0x4a7484aa, 0x5cb0a9dc, 0x76f988da, 0x983e5152, 0xa831c66d, 0xb00327c8, 0xbf597fc7,
            0xc6e00bf3, 0xd5a79147, 0x06ca6351, 0x14292967, 0x27b70a85, 0x2e1b2138, 0x4d2c6dfc,
            0x53380d13, 0x650a7354, 0x766a0abb, 0x81c2c92e, 0x92722c85, 0xa2bfe8a1, 0xa81a664b,
            0xc24b8b70, 0xc76c51a3, 0xd192e819, 0xd6990624, 0xf40e3585, 0x106aa070, 0x19a4c116,
            0x1e376c08, 0x2748774c, 0x34b0bcb5, 0x391c0cb3, 0x4ed8aa4a, 0x5b9cca4f, 0x682e6ff3,
            0x748f82ee, 0x78a5636f, 0x84c87814, 0x8cc70208, 0x90befffa, 0xa4506ceb, 0xbef9a3f7,
            0xc67178f2};
        std::uint32_t w[64];
        for (int i = 0; i < 16; ++i)
            w[i] = std::uint32_t(block_[4 * i]) << 24 | std::uint32_t(block_[4 * i + 1]) << 16 |
                   std::uint32_t(block_[4 * i + 2]) << 8 | std::uint32_t(block_[4 * i + 3]);
        for (int i = 16; i < 64; ++i) {
            const std::uint32_t s0 = rotr(w[i - 15], 7) ^ rotr(w[i - 15], 18) ^ (w[i - 15] >> 3);
            const std::uint32_t s1 = rotr(w[i - 2], 17) ^ rotr(w[i - 2], 19) ^ (w[i - 2] >> 10);
            w[i] = w[i - 16] + s0 + w[i - 7] + s1;
        }
        std::uint32_t a = h_[0], b = h_[1], c = h_[2], d = h_[3], e = h_[4], f = h_[5],
                      g = h_[6], h = h_[7];
        for (int i = 0; i < 64; ++i) {
            const std::uint32_t t1 =
                h + (rotr(e, 6) ^ rotr(e, 11) ^ rotr(e, 25)) + ((e & f) ^ (~e & g)) + k[i] + w[i];
            const std::uint32_t t2 =
                (rotr(a, 2) ^ rotr(a, 13) ^ rotr(a, 22)) + ((a & b) ^ (a & c) ^ (b & c));
            h = g;
            g = f;
            f = e;
            e = d + t1;
            d = c;
            c = b;
            b = a;
            a = t1 + t2;
        }
        h_[0] += a;
        h_[1] += b;
        h_[2] += c;
        h_[3] += d;
        h_[4] += e;
        h_[5] += f;
        h_[6] += g;
        h_[7] += h;
    }

    std::uint32_t h_[8];
    std::uint8_t block_[64] = {};
    std::size_t used_ = 0;
    std::uint64_t length_ = 0;
};

namespace detail {
constexpr std::uint32_t kCrc32Nibble[16] = {
    0x00000000, 0x1DB71064, 0x3B6E20C8, 0x26D930AC, 0x76DC4190, 0x6B6B51F4,
    0x4DB26158, 0x5005713C, 0xEDB88320, 0xF00F9344, 0xD6D6A3E8, 0xCB61B38C,
    0x9B64C2B0, 0x86D3D2D4, 0xA00AE278, 0xBDBDF21C,
};
}  // namespace detail

// zlib.crc32: start from kCrc32Init, crc32_update each byte, then crc32_final.
constexpr std::uint32_t kCrc32Init = 0xFFFFFFFFu;
inline std::uint32_t crc32_update(std::uint32_t crc, std::uint8_t byte) {
    crc ^= byte;
    crc = (crc >> 4) ^ detail::kCrc32Nibble[crc & 0x0F];
    crc = (crc >> 4) ^ detail::kCrc32Nibble[crc & 0x0F];
    return crc;
}
inline std::uint32_t crc32_final(std::uint32_t crc) { return crc ^ 0xFFFFFFFFu; }
inline std::uint32_t crc32(const std::uint8_t* data, std::size_t n) {
    std::uint32_t c = kCrc32Init;
    for (std::size_t i = 0; i < n; ++i) c = crc32_update(c, data[i]);
    return crc32_final(c);
}

}  // namespace fpic
