// Non-volatile storage of the parameter table, as hardware/storage.py, on the board's flash
// byte range (hal.hpp). Two slots, each
//     magic "FPRS" | format u16 = 1 | generation u32 | schema hash 8s | count u16 |
//     count × f64 | CRC-32 (zlib) over the preceding bytes          (little-endian)
// at offsets 0 and slot_size(kParamCount) (192 B each for firmware 1.0), the layout of the
// emulator's file, so an image saved by either side loads on the other. A board whose flash
// erases and programs whole pages declares flash_slot_stride() (hal.hpp; e.g. 256 on the DUE)
// so that writing one slot never rewrites the other's page; slot 1 then starts at the stride. save() overwrites the
// slot that does not hold the newest valid set, with generation + 1: a cut at any byte leaves
// the other slot, the last good set, readable. load() takes the valid slot with the highest
// generation (slot 0 on a tie).
#pragma once
#include <cstddef>
#include <cstdint>
#include <cstring>

#include "digest.hpp"
#include "params_table.hpp"

namespace fpic {

constexpr std::size_t kSlotHead = 4 + 2 + 4 + 8 + 2;  // magic, format, generation, hash, count
constexpr std::uint16_t kSlotFormat = 1;

constexpr std::size_t slot_size(std::size_t count) { return kSlotHead + 8 * count + 4; }
constexpr std::size_t kSlotSize = slot_size(kParamCount);

struct Stored {
    std::uint32_t generation;
    std::uint8_t schema_hash[kHashSize];
    std::uint16_t count;
    double values[kParamCount];
};

namespace detail {
inline std::uint32_t get_u32(const std::uint8_t* p) {
    return std::uint32_t(p[0]) | std::uint32_t(p[1]) << 8 | std::uint32_t(p[2]) << 16 |
           std::uint32_t(p[3]) << 24;
}
inline void put_u32(std::uint8_t* p, std::uint32_t v) {
    for (int i = 0; i < 4; ++i) p[i] = std::uint8_t(v >> (8 * i));
}
}  // namespace detail

// unpack_slot(): the slot's content, or false when it is blank, torn, corrupt or holds a count
// other than kParamCount (storage.load() ignores those). data: kSlotSize bytes.
inline bool unpack_slot(const std::uint8_t* data, Stored& out) {
    if (!detail::same_bytes(data, reinterpret_cast<const std::uint8_t*>("FPRS"), 4)) return false;
    if ((data[4] | data[5] << 8) != kSlotFormat) return false;
    const std::size_t count = std::size_t(data[18] | data[19] << 8);
    if (slot_size(count) > kSlotSize) return false;  // would not fit in the slot: torn
    const std::size_t body = slot_size(count) - 4;
    if (crc32(data, body) != detail::get_u32(data + body)) return false;
    out.generation = detail::get_u32(data + 6);
    std::memcpy(out.schema_hash, data + 10, kHashSize);
    out.count = std::uint16_t(count);
    if (count != kParamCount) return true;  // valid, but not loadable here
    std::memcpy(out.values, data + kSlotHead, 8 * kParamCount);
    return true;
}

// pack_slot(): the kSlotSize bytes of one slot.
inline void pack_slot(std::uint32_t generation, const std::uint8_t* shash, const double* values,
                      std::uint8_t* out) {
    std::memcpy(out, "FPRS", 4);
    out[4] = std::uint8_t(kSlotFormat);
    out[5] = 0;
    detail::put_u32(out + 6, generation);
    std::memcpy(out + 10, shash, kHashSize);
    out[18] = std::uint8_t(kParamCount);
    out[19] = 0;
    std::memcpy(out + kSlotHead, values, 8 * kParamCount);
    detail::put_u32(out + kSlotSize - 4, crc32(out, kSlotSize - 4));
}

namespace detail {
// Board::flash_slot_stride() when the board has it (optional), else kSlotSize.
template <typename B>
auto slot_stride(B& b, int) -> decltype(std::size_t(b.flash_slot_stride())) {
    const std::size_t s = std::size_t(b.flash_slot_stride());
    return s < kSlotSize ? kSlotSize : s;
}
template <typename B>
std::size_t slot_stride(B&, long) {
    return kSlotSize;
}
}  // namespace detail

enum StorageStatus : std::uint8_t { kStoreOk = 0, kStoreEmpty = 1, kStoreIoError = 2 };

template <typename Board>
class SlotStorage {
public:
    explicit SlotStorage(Board& board) : board_(board) {}

    // The newest valid set of kParamCount values.
    StorageStatus load(Stored& out) {
        Stored s[2];
        bool ok[2];
        if (!read(s, ok)) return kStoreIoError;
        ok[0] = ok[0] && s[0].count == kParamCount;
        ok[1] = ok[1] && s[1].count == kParamCount;
        if (!ok[0] && !ok[1]) return kStoreEmpty;
        out = (ok[0] && (!ok[1] || s[0].generation >= s[1].generation)) ? s[0] : s[1];
        return kStoreOk;
    }

    // Whether both slots read erased (every byte 0xFF): nothing was ever saved (else a load
    // that finds no valid set means a corrupt storage).
    bool blank() {
        if (board_.flash_size() < stride() + kSlotSize) return false;
        std::uint8_t buf[kSlotSize];
        for (std::size_t k = 0; k < 2; ++k) {
            if (!board_.flash_read(k * stride(), buf, kSlotSize)) return false;
            for (std::uint8_t b : buf)
                if (b != 0xFF) return false;
        }
        return true;
    }

    // Writes values into the older slot; the new generation in *generation.
    StorageStatus save(const std::uint8_t* shash, const double* values,
                       std::uint32_t* generation) {
        Stored s[2];
        bool ok[2];
        if (!read(s, ok)) return kStoreIoError;
        const long long g0 = ok[0] ? (long long)s[0].generation : -1;
        const long long g1 = ok[1] ? (long long)s[1].generation : -1;
        const std::size_t target = g0 < g1 ? 0 : 1;
        const std::size_t slot = (g0 < 0 && g1 < 0) ? 0 : target;
        const std::uint32_t gen = std::uint32_t((g0 > g1 ? g0 : g1) + 1);
        std::uint8_t image[kSlotSize];
        pack_slot(gen, shash, values, image);
        if (!board_.flash_write(slot * stride(), image, kSlotSize)) return kStoreIoError;
        *generation = gen;
        return kStoreOk;
    }

private:
    bool read(Stored* s, bool* ok) {
        if (board_.flash_size() < stride() + kSlotSize) return false;
        std::uint8_t buf[kSlotSize];
        for (std::size_t k = 0; k < 2; ++k) {
            if (!board_.flash_read(k * stride(), buf, kSlotSize)) return false;
            ok[k] = unpack_slot(buf, s[k]);
        }
        return true;
    }

    std::size_t stride() { return detail::slot_stride(board_, 0); }

    Board& board_;
};

}  // namespace fpic
