// Frames of hardware/PROTOCOL.md, as hardware/frames.py: on the wire
//     COBS( version u8 | seq u16 LE | type u8 | payload | crc u16 LE ) 0x00
// with the CRC-16/CCITT-FALSE over version … payload. FrameReader splits a byte stream at 0x00,
// drops (and counts) chunks that are oversized, malformed COBS, short or fail the CRC, and so
// resynchronises after garbage or a cut. Fixed buffers only (≈ 2.1 KB per reader).
#pragma once
#include <cstddef>
#include <cstdint>

#include "cobs.hpp"
#include "crc.hpp"

namespace fpic {

constexpr std::uint8_t kProtocolVersion = 4;  // 2: sessions, run tokens, storage state; 3: kernels;
                                              // 4: the ESTOP latch (RESET), storage PREVIOUS
constexpr std::uint8_t kDelimiter = 0x00;
constexpr std::size_t kHeaderSize = 4;  // version, seq (2), type
constexpr std::size_t kCrcSize = 2;
constexpr std::size_t kMaxPayload = 1024;
constexpr std::size_t kMaxBody = kHeaderSize + kMaxPayload + kCrcSize;          // 1030
constexpr std::size_t kMaxEncoded = kMaxBody + kMaxBody / 254 + 1;              // 1035
constexpr std::size_t kMaxWireFrame = kMaxEncoded + 1;                          // + 0x00
// A chunk of kMaxEncoded bytes decodes to at most kMaxEncoded - 1 body bytes. As in
// frames.decode, such a body is accepted even when its payload exceeds kMaxPayload (up to 1028
// bytes, from an encoding dense in zeros): the limit binds the encoder and the chunk length.
constexpr std::size_t kMaxDecodedBody = kMaxEncoded - 1;

// Why a chunk is not a frame: the reasons (and their order) of frames.FrameError.
enum FrameStatus : std::uint8_t {
    kFrameOk = 0,
    kFrameOversized = 1,
    kFrameCobs = 2,
    kFrameShort = 3,
    kFrameCrc = 4,
    kFrameReasons = 5,
};

struct Frame {
    std::uint8_t version;
    std::uint8_t type;
    std::uint16_t seq;
    const std::uint8_t* payload;  // points into the decoder's buffer
    std::size_t payload_len;
};

// Bytes on the wire for one frame (COBS + delimiter) into out; returns their number, 0 when the
// payload exceeds kMaxPayload or out (cap bytes) is too small. kMaxWireFrame always suffices.
inline std::size_t frame_encode(std::uint8_t version, std::uint16_t seq, std::uint8_t type,
                                const std::uint8_t* payload, std::size_t payload_len,
                                std::uint8_t* out, std::size_t cap) {
    if (payload_len > kMaxPayload) return 0;
    const std::size_t body = kHeaderSize + payload_len + kCrcSize;
    if (cap < cobs_max_encoded(body) + 1) return 0;
    CobsEncoder enc(out, cap - 1);
    const std::uint8_t header[kHeaderSize] = {version, std::uint8_t(seq & 0xFF),
                                              std::uint8_t(seq >> 8), type};
    std::uint16_t crc = kCrcInit;
    for (std::size_t i = 0; i < kHeaderSize; ++i) {
        crc = crc16_update(crc, header[i]);
        enc.put(header[i]);
    }
    for (std::size_t i = 0; i < payload_len; ++i) {
        crc = crc16_update(crc, payload[i]);
        enc.put(payload[i]);
    }
    enc.put(std::uint8_t(crc & 0xFF));
    enc.put(std::uint8_t(crc >> 8));
    const std::size_t n = enc.finish();
    if (n == 0) return 0;
    out[n] = kDelimiter;
    return n + 1;
}

// The frame in one delimiter-free chunk. body (cap ≥ kMaxDecodedBody bytes, or n - 1) receives
// the decoded body; frame->payload points into it.
inline FrameStatus frame_decode(const std::uint8_t* chunk, std::size_t n, std::uint8_t* body,
                                std::size_t cap, Frame* frame) {
    if (n > kMaxEncoded) return kFrameOversized;
    std::size_t len = 0;
    if (!cobs_decode(chunk, n, body, cap, &len)) return kFrameCobs;
    if (len < kHeaderSize + kCrcSize) return kFrameShort;
    const std::size_t data = len - kCrcSize;
    const std::uint16_t got = std::uint16_t(body[data] | (body[data + 1] << 8));
    if (crc16(body, data) != got) return kFrameCrc;
    frame->version = body[0];
    frame->seq = std::uint16_t(body[1] | (body[2] << 8));
    frame->type = body[3];
    frame->payload = body + kHeaderSize;
    frame->payload_len = data - kHeaderSize;
    return kFrameOk;
}

// Incremental splitter, byte by byte (frames.FrameReader): feed() returns true when the byte
// completed a valid frame, then frame() holds it until the next feed(). A run of more than
// kMaxEncoded bytes without a delimiter is counted once as oversized and discarded up to the
// next 0x00; empty chunks are ignored.
class FrameReader {
public:
    bool feed(std::uint8_t byte) {
        if (byte != kDelimiter) {
            if (discarding_) return false;
            if (len_ == kMaxEncoded) {
                ++errors_[kFrameOversized];
                len_ = 0;
                discarding_ = true;
                return false;
            }
            buf_[len_++] = byte;
            return false;
        }
        if (discarding_) {
            discarding_ = false;
            return false;
        }
        if (len_ == 0) return false;
        const FrameStatus s = frame_decode(buf_, len_, body_, sizeof body_, &frame_);
        len_ = 0;
        if (s == kFrameOk) return true;
        ++errors_[s];
        return false;
    }

    const Frame& frame() const { return frame_; }
    // Chunks dropped for reason r (kFrameOversized … kFrameCrc).
    std::uint32_t errors(FrameStatus r) const { return r < kFrameReasons ? errors_[r] : 0; }
    std::size_t buffered() const { return len_; }
    // Forget any partial frame (after flushing the port); the counters are kept.
    void reset() {
        len_ = 0;
        discarding_ = false;
    }

private:
    std::uint8_t buf_[kMaxEncoded] = {};
    std::uint8_t body_[kMaxDecodedBody] = {};
    std::size_t len_ = 0;
    bool discarding_ = false;
    Frame frame_ = {};
    std::uint32_t errors_[kFrameReasons] = {};
};

}  // namespace fpic
