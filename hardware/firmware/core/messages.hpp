// Frame types and payloads of hardware/PROTOCOL.md, as hardware/frames.py and messages.py:
// the type bytes, every request's payload length, the telemetry flags, the HELLO header and its
// storage states, the 46-byte TELEMETRY sample, and a little-endian payload writer. No heap.
#pragma once
#include <cstddef>
#include <cstdint>
#include <cstring>

namespace fpic {

enum FrameTypeCode : std::uint8_t {
    kHello = 0x01,
    kSet = 0x02,
    kCommit = 0x03,
    kGet = 0x04,
    kSave = 0x05,
    kLoad = 0x06,
    kHash = 0x07,
    kStart = 0x08,
    kStop = 0x09,
    kEstop = 0x0A,
    kKernel = 0x0C,     // protocol 3: a chunk of the weighted sum's kernel, staged
    kKernelGet = 0x0D,  // protocol 3: a chunk of the applied kernel
    kReset = 0x0E,      // protocol 4: clear the ESTOP latch
    kTelemetry = 0x10,
    kHeartbeat = 0x11,
    kAck = 0x20,
    kErrorFrame = 0x21,
};

// frames.type_name for the known types (nullptr otherwise: the caller writes 0x%02x).
inline const char* frame_type_name(std::uint8_t t) {
    switch (t) {
        case kHello: return "HELLO";
        case kSet: return "SET";
        case kCommit: return "COMMIT";
        case kGet: return "GET";
        case kSave: return "SAVE";
        case kLoad: return "LOAD";
        case kHash: return "HASH";
        case kStart: return "START";
        case kStop: return "STOP";
        case kEstop: return "ESTOP";
        case kKernel: return "KERNEL";
        case kKernelGet: return "KERNEL_GET";
        case kReset: return "RESET";
        case kTelemetry: return "TELEMETRY";
        case kHeartbeat: return "HEARTBEAT";
        case kAck: return "ACK";
        case kErrorFrame: return "ERROR";
        default: return nullptr;
    }
}

constexpr std::uint8_t kFirmwareVersion[3] = {1, 3, 0};
// fw major, minor, patch, protocol, hash 8s, max payload u16, buffer u16, session u16, storage u8,
// estop latch u8 (protocol 4)
constexpr std::size_t kHelloHeader = 20;
constexpr std::size_t kSetPayload = 9;      // index u8, value f64
constexpr std::size_t kCommitPayload = 4;   // session u16, values staged u16
constexpr std::size_t kStartPayload = 7;    // experiment u8, duration f32 [s], decimation u16
constexpr std::size_t kTokenPayload = 2;    // START's ACK and HEARTBEAT: the run token u16
constexpr std::size_t kKernelHeader = 6;    // KERNEL: kind u8, n u16, offset u16, count u8
constexpr std::size_t kKernelGetPayload = 2;  // KERNEL_GET: offset u16

// The exact payload length of a request (messages.PAYLOAD_SIZES); -1: not a request.
inline int request_payload(std::uint8_t t) {
    switch (t) {
        case kHello: case kGet: case kSave: case kLoad: case kHash: case kStop: case kEstop:
        case kReset:
            return 0;
        case kSet: return int(kSetPayload);
        case kCommit: return int(kCommitPayload);
        case kStart: return int(kStartPayload);
        case kHeartbeat: return int(kTokenPayload);
        case kKernel: return int(kKernelHeader);  // the header; its count values follow
        case kKernelGet: return int(kKernelGetPayload);
        default: return -1;
    }
}

// HELLO's storage byte (messages.StorageState): where the applied set came from at boot.
enum StorageState : std::uint8_t {
    kStorageOk = 0,           // the stored set (or a SAVE/LOAD since boot)
    kStorageBlank = 1,        // nothing stored yet: the defaults
    kStorageCorrupt = 2,      // written but no valid set, or unreadable: the defaults
    kStorageOtherSchema = 3,  // another schema's set: the defaults
    kStoragePrevious = 4,     // the previous stored set: the newest slot unusable (save lost)
};
constexpr std::size_t kTelemetrySize = 46;  // step u32, 10 × f32, flags u16
constexpr std::size_t kMaxMessage = 200;    // ERROR message bytes
constexpr double kMaxDuration = 3600.0;     // [s]

// Telemetry flags (messages.Flag): the core's (1-8) and the rig's own.
enum RigFlag : std::uint16_t {
    kFlagNonfinite = 1,
    kFlagDiverged = 2,
    kFlagRExceeded = 4,
    kFlagSaturated = 8,
    kFlagPwmLimited = 16,
    kFlagVelLimited = 32,
    kFlagPosLimit = 64,
    kFlagWatchdog = 128,
    kFlagEstop = 256,
    kFlagStopped = 512,
    kFlagEnd = 1024,
};
// Flags that end an experiment with the motor off (messages.FAULTS).
constexpr std::uint16_t kFaults =
    kFlagNonfinite | kFlagDiverged | kFlagRExceeded | kFlagPosLimit | kFlagWatchdog;

// One telemetry sample (messages.Sample), in the wire's f32.
struct Sample {
    std::uint32_t step;
    float t, q_nom, q, e, pwm, qdd_des, qdd_def, qd, qdd, angle;
    std::uint16_t flags;
};

// Little-endian writer into a fixed buffer; ok() is false once anything did not fit.
struct Writer {
    std::uint8_t* out;
    std::size_t cap;
    std::size_t n = 0;
    bool overflow = false;

    void put(std::uint8_t b) {
        if (n < cap) out[n++] = b;
        else overflow = true;
    }
    void u16(std::uint16_t v) {
        put(std::uint8_t(v));
        put(std::uint8_t(v >> 8));
    }
    void u32(std::uint32_t v) {
        for (int i = 0; i < 4; ++i) put(std::uint8_t(v >> (8 * i)));
    }
    void f32(float v) {
        std::uint32_t b;
        std::memcpy(&b, &v, 4);
        u32(b);
    }
    void f64(double v) {
        std::uint8_t b[8];
        std::memcpy(b, &v, 8);
        bytes(b, 8);
    }
    void bytes(const std::uint8_t* p, std::size_t k) {
        for (std::size_t i = 0; i < k; ++i) put(p[i]);
    }
    bool ok() const { return !overflow; }
};

inline void pack_sample(const Sample& s, Writer& w) {
    w.u32(s.step);
    const float f[10] = {s.t, s.q_nom, s.q, s.e, s.pwm, s.qdd_des, s.qdd_def, s.qd, s.qdd,
                         s.angle};
    for (float x : f) w.f32(x);
    w.u16(s.flags);
}

inline double get_f64(const std::uint8_t* p) {
    double v;
    std::memcpy(&v, p, 8);
    return v;
}
inline std::uint16_t get_u16(const std::uint8_t* p) {
    return std::uint16_t(p[0] | p[1] << 8);
}
inline float get_f32(const std::uint8_t* p) {
    float v;
    std::memcpy(&v, p, 4);
    return v;
}

}  // namespace fpic
