// Non-volatile storage of the parameter table and its kernel, as hardware/storage.py, on the
// board's flash byte range (hal.hpp). Two slots, each
//     magic "FPRS" | format u16 = 2 | generation u32 | schema hash 8s | count u16 |
//     count × f64 | kernel kind u8 | kernel n u16 | kernel values | CRC-32 (zlib) over the
//     preceding bytes                                                  (little-endian)
// (format 1, firmware ≤ 1.1, had no kernel: read as the paper kernel) at offsets 0 and
// kSlotSize (room for the largest kernel: 2000 f32 taps; 8 219 B for 24 values), the layout of
// the emulator's file, so an image saved by either side loads on the other. A board whose flash
// erases and programs whole pages declares flash_slot_stride() (hal.hpp; a whole number of
// pages on the DUE) so that writing one slot never rewrites the other's pages; slot 1 then
// starts at the stride. Generations count mod 2^32 (newer(): 0 follows 0xFFFFFFFF). choose()
// (boot, LOAD) takes the usable slot (CRC valid, this schema, values and kernel passing
// check_all, the checks a wire request passes) with the newest generation (slot 0 on a tie);
// save() overwrites the other slot, with the generation after the newest valid one: a cut at
// any byte leaves the last good set of this schema readable. The slot image is a member
// (kSlotSize bytes), never on the stack.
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

// Generations count mod 2^32 (storage.newer): a is newer than b in serial-number order
// (RFC 1982), so that 0 follows 0xFFFFFFFF.
inline bool newer(std::uint32_t a, std::uint32_t b) {
    const std::uint32_t d = a - b;
    return d != 0 && d < 0x80000000u;
}

// What boot and LOAD take (storage.SlotStorage.choose): the usable slot (CRC valid, this
// schema and count, values and kernel passing check_all as a wire request's would) with the
// newest generation; the storage state HELLO reports; when none is usable, why (LOAD's
// refusal, in why.msg).
struct Choice {
    int slot = -1;
    std::uint8_t state = kStorageBlank;
    Stored stored;  // (its kernel a view into the storage's slot image, until its next access)
    Error why;
};

template <typename Board>
class SlotStorage {
public:
    explicit SlotStorage(Board& board) : board_(board) {}

    // choose(): see Choice; false on a flash that cannot be read (state kStorageCorrupt).
    bool choose(const std::uint8_t* shash, Choice& out) {
        bool valid[2] = {false, false}, usable[2] = {false, false};
        bool erased[2] = {true, true}, older_header[2] = {false, false}, other_schema = false;
        std::uint32_t gen[2] = {0, 0};
        int fail_slot = -1;
        out.slot = -1;
        out.state = kStorageCorrupt;
        for (std::size_t k = 0; k < 2; ++k) {
            if (!read(k)) return false;
            for (std::uint8_t b : image_)
                if (b != 0xFF) erased[k] = false;
            Stored s;
            valid[k] = unpack_slot(image_, s);
            gen[k] = s.generation;
            head_[k] = detail::get_u32(image_ + 6);
            const int format = image_[4] | image_[5] << 8;
            older_header[k] =
                detail::same_bytes(image_, reinterpret_cast<const std::uint8_t*>("FPRS"), 4) &&
                (format == 1 || format == kSlotFormat);
            if (!valid[k]) continue;
            if (s.count != kParamCount || !detail::same_bytes(s.schema_hash, shash, kHashSize)) {
                other_schema = true;
                continue;
            }
            Error e;
            usable[k] = check_all(s.values, e, s.kernel);
            if (!usable[k]) {
                if (fail_slot < 0 || newer(gen[k], gen[fail_slot])) {
                    fail_slot = int(k);
                    out.why = e;
                }
            }
        }
        if (!usable[0] && !usable[1]) {
            const char* why = "nothing valid is stored (SAVE first)";
            Error e;
            if (erased[0] && erased[1]) {
                out.state = kStorageBlank;
            } else if (other_schema) {
                out.state = kStorageOtherSchema;
                why = "the stored set was written for another parameter schema";
            } else if (fail_slot >= 0) {
                e.msg.add("the stored set fails the rig's checks: ").add(out.why.msg.s);
                why = nullptr;
            }
            if (why) e.msg.add(why);
            out.why = e;
            out.why.code = kErrStorage;
            out.why.index = kNoParam;
            return true;
        }
        const std::size_t best = usable[0] && (!usable[1] || !newer(gen[1], gen[0])) ? 0 : 1;
        const std::size_t other = 1 - best;
        bool lost;
        if (valid[other]) lost = newer(gen[other], gen[best]);
        else lost = !erased[other] && !(older_header[other] && newer(gen[best], head_[other]));
        if (!read(best) || !unpack_slot(image_, out.stored)) return false;
        out.slot = int(best);
        out.state = lost ? kStoragePrevious : kStorageOk;
        return true;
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

    // Writes values and kernel into the slot that does not hold the usable set (choose(): the
    // last good set of this schema is kept; none usable: the slot that does not hold the newest
    // valid one), with the generation after the newest valid one (mod 2^32; 0 first).
    StorageStatus save(const std::uint8_t* shash, const double* values, const Kernel& kernel,
                       std::uint32_t* generation) {
        // (the table's applied kernel: not a view into image_, which this overwrites)
        Choice& c = scratch_;  // a member: off the stack of the request that saves
        if (!choose(shash, c)) return kStoreIoError;
        Stored s;
        bool ok[2];
        std::uint32_t g[2] = {0, 0};
        for (std::size_t k = 0; k < 2; ++k) {
            if (!read(k)) return kStoreIoError;
            ok[k] = unpack_slot(image_, s);
            g[k] = s.generation;
        }
        std::size_t newest = ok[0] ? 0 : 1;  // (both blank or corrupt: slot 0 written)
        if (ok[0] && ok[1]) newest = newer(g[1], g[0]) ? 1 : 0;
        const std::size_t slot = 1 - (c.slot >= 0 ? std::size_t(c.slot) : newest);
        const std::uint32_t gen = ok[newest] ? std::uint32_t(g[newest] + 1u) : 0u;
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
    std::uint32_t head_[2] = {0, 0};  // choose(): each slot's header generation
    Choice scratch_;                  // save()'s choose()
};

}  // namespace fpic
