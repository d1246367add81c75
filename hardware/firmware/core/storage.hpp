// Non-volatile storage of the parameter table and its kernel, as hardware/storage.py, on the
// board's flash byte range (hal.hpp). Two slots, each
//     magic "FPRS" | format u16 = 2 | generation u32 | schema hash 8s | count u16 |
//     count × f64 | kernel kind u8 | kernel n u16 | kernel values | CRC-32 (zlib) over the
//     preceding bytes                                                  (little-endian)
// (format 1, firmware ≤ 1.1, had no kernel: read as the paper kernel) at offsets 0 and
// kSlotSize (room for the largest kernel: 2000 f32 taps; 8 195 B for 24 values), the layout of
// the emulator's file, so an image saved by either side loads on the other. A board whose flash
// erases and programs whole pages declares flash_slot_stride() (hal.hpp; a whole number of
// pages on the DUE) so that writing one slot never rewrites the other's pages; slot 1 then
// starts at the stride. save() overwrites the slot that does not hold the newest valid set,
// with generation + 1: a cut at any byte leaves the other slot, the last good set, readable.
// load() takes the valid slot with the highest generation (slot 0 on a tie). The slot image is
// a member (kSlotSize bytes), never on the stack.
#pragma once
#include <cstddef>
#include <cstdint>
#include <cstring>

#include "digest.hpp"
#include "kernel.hpp"
#include "params_table.hpp"

namespace fpic {

constexpr std::size_t kSlotHead = 4 + 2 + 4 + 8 + 2;  // magic, format, generation, hash, count
constexpr std::uint16_t kSlotFormat = 2;
constexpr std::size_t kMaxKernelBytes =
    3 + (4 * kMaxTaps > 16 * kMaxSoe ? 4 * kMaxTaps : 16 * kMaxSoe);

constexpr std::size_t slot_size(std::size_t count) {
    return kSlotHead + 8 * count + kMaxKernelBytes + 4;
}
constexpr std::size_t kSlotSize = slot_size(kParamCount);

// A stored kernel read in place from a slot image (the accessors of Kernel, kernel.hpp).
struct KernelView {
    std::uint8_t kind = kKernelPaper;
    std::uint16_t n = 0;
    const std::uint8_t* p = nullptr;  // the values
    double r(std::size_t i) const { return get_f64(p + 16 * i); }
    double w(std::size_t i) const { return get_f64(p + 16 * i + 8); }
    float tap(std::size_t i) const { return get_f32(p + 4 * i); }
};

struct Stored {
    std::uint32_t generation;
    std::uint8_t schema_hash[kHashSize];
    std::uint16_t count;
    double values[kParamCount];
    KernelView kernel;  // into the storage's slot image (valid until its next access)
};

namespace detail {
inline std::uint32_t get_u32(const std::uint8_t* p) {
    return std::uint32_t(p[0]) | std::uint32_t(p[1]) << 8 | std::uint32_t(p[2]) << 16 |
           std::uint32_t(p[3]) << 24;
}
inline void put_u32(std::uint8_t* p, std::uint32_t v) {
    for (int i = 0; i < 4; ++i) p[i] = std::uint8_t(v >> (8 * i));
}
struct ImageSink {
    std::uint8_t* out;
    std::size_t n;
    void put(std::uint8_t b) { out[n++] = b; }
};
}  // namespace detail

// unpack_slot(): the slot's content (its kernel a view into data), or false when it is blank,
// torn or corrupt (storage.load() ignores those). data: kSlotSize bytes.
inline bool unpack_slot(const std::uint8_t* data, Stored& out) {
    if (!detail::same_bytes(data, reinterpret_cast<const std::uint8_t*>("FPRS"), 4)) return false;
    const int format = data[4] | data[5] << 8;
    if (format != 1 && format != kSlotFormat) return false;
    const std::size_t count = std::size_t(data[18] | data[19] << 8);
    const std::size_t end = kSlotHead + 8 * count;
    if (end + 4 > kSlotSize) return false;  // would not fit in the slot: torn
    std::uint8_t kind = kKernelPaper;
    std::size_t n = 0, size = 0;
    if (format == kSlotFormat) {
        if (end + 3 + 4 > kSlotSize) return false;
        kind = data[end];
        n = std::size_t(data[end + 1] | data[end + 2] << 8);
        if (kind > kKernelTaps || (kind == kKernelPaper && n != 0)) return false;
        size = 3 + n * kernel_value_size(kind);
        if (end + size + 4 > kSlotSize) return false;
    }
    const std::size_t body = end + size;
    if (crc32(data, body) != detail::get_u32(data + body)) return false;
    out.generation = detail::get_u32(data + 6);
    std::memcpy(out.schema_hash, data + 10, kHashSize);
    out.count = std::uint16_t(count);
    if (count != kParamCount) return true;  // valid, but not loadable here
    std::memcpy(out.values, data + kSlotHead, 8 * kParamCount);
    out.kernel.kind = kind;
    out.kernel.n = std::uint16_t(n);
    out.kernel.p = data + end + 3;
    return true;
}

// pack_slot(): one slot's kSlotSize bytes into out (0xFF after the CRC, as erased flash, and as
// storage.pack_slot); returns how many are used.
inline std::size_t pack_slot(std::uint32_t generation, const std::uint8_t* shash,
                             const double* values, const Kernel& kernel, std::uint8_t* out) {
    std::memcpy(out, "FPRS", 4);
    out[4] = std::uint8_t(kSlotFormat);
    out[5] = 0;
    detail::put_u32(out + 6, generation);
    std::memcpy(out + 10, shash, kHashSize);
    out[18] = std::uint8_t(kParamCount);
    out[19] = 0;
    std::memcpy(out + kSlotHead, values, 8 * kParamCount);
    detail::ImageSink sink{out, kSlotHead + 8 * kParamCount};
    sink.put(kernel.kind);
    detail::put_u16(sink, kernel.n);
    encode_kernel(sink, kernel);
    detail::put_u32(out + sink.n, crc32(out, sink.n));
    for (std::size_t i = sink.n + 4; i < kSlotSize; ++i) out[i] = 0xFF;
    return sink.n + 4;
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

    // The newest valid set of kParamCount values (out.kernel: a view into the slot image).
    StorageStatus load(Stored& out) {
        Stored s;
        bool ok[2];
        std::uint32_t gen[2] = {0, 0};
        for (std::size_t k = 0; k < 2; ++k) {
            if (!read(k)) return kStoreIoError;
            ok[k] = unpack_slot(image_, s) && s.count == kParamCount;
            gen[k] = s.generation;
        }
        if (!ok[0] && !ok[1]) return kStoreEmpty;
        const std::size_t best = (ok[0] && (!ok[1] || gen[0] >= gen[1])) ? 0 : 1;
        if (!read(best) || !unpack_slot(image_, out)) return kStoreIoError;
        return kStoreOk;
    }

    // Whether both slots read erased (every byte 0xFF): nothing was ever saved (else a load
    // that finds no valid set means a corrupt storage).
    bool blank() {
        for (std::size_t k = 0; k < 2; ++k) {
            if (!read(k)) return false;
            for (std::uint8_t b : image_)
                if (b != 0xFF) return false;
        }
        return true;
    }

    // Writes values and kernel into the older slot; the new generation in *generation.
    StorageStatus save(const std::uint8_t* shash, const double* values, const Kernel& kernel,
                       std::uint32_t* generation) {
        // (the table's applied kernel: not a view into image_, which this overwrites)
        Stored s;
        long long g[2];
        for (std::size_t k = 0; k < 2; ++k) {
            if (!read(k)) return kStoreIoError;
            g[k] = unpack_slot(image_, s) ? (long long)s.generation : -1;
        }
        const std::size_t target = g[0] < g[1] ? 0 : 1;
        const std::size_t slot = (g[0] < 0 && g[1] < 0) ? 0 : target;
        const std::uint32_t gen = std::uint32_t((g[0] > g[1] ? g[0] : g[1]) + 1);
        pack_slot(gen, shash, values, kernel, image_);
        if (!board_.flash_write(slot * stride(), image_, kSlotSize)) return kStoreIoError;
        *generation = gen;
        return kStoreOk;
    }

private:
    bool read(std::size_t k) {
        if (board_.flash_size() < stride() + kSlotSize) return false;
        return board_.flash_read(k * stride(), image_, kSlotSize);
    }

    std::size_t stride() { return detail::slot_stride(board_, 0); }

    Board& board_;
    std::uint8_t image_[kSlotSize];
};

}  // namespace fpic
