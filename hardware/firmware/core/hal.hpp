// The hardware-abstraction interface: what the application layer (app.hpp) needs from a board.
//
// A compile-time policy, not a virtual base: App<T, Board> calls the members below on a Board
// object the board sketch owns (no vtable, so no __cxa_pure_virtual on the Cortex-M3, and the
// calls inline). A Board is any type with these members (all non-blocking, none may allocate):
//
//   std::int32_t encoder_count();
//       Quadrature count since power-up (signed; 4 counts per line, as the board decodes it).
//       q = count · resolution [rad] (resolution 2π/2096 on the rig). Read once per tick().
//   void pwm_write(float duty);
//       Signed duty in PWM units, |duty| ≤ 255 (already limited by the app: ±pwm_limit, 0 when
//       the motor is off). The board drives the bridge, e.g. bts7960_split() below for the
//       BTS7960's RPWM/LPWM pair. Called at every tick() and at every stop (duty 0).
//   std::uint32_t micros();
//       Monotonic clock [µs], wrapping at 2^32 (≈ 71.6 min); the app only takes differences.
//   std::size_t serial_read(std::uint8_t* buf, std::size_t cap);
//       Up to cap bytes already received (0 when none); never waits.
//   std::size_t serial_write(const std::uint8_t* buf, std::size_t n);
//       Queues up to n bytes for sending, returns how many were taken (0 when the link is
//       busy); never waits. The app keeps the rest and offers it again at the next poll().
//   std::size_t flash_size();
//       Bytes of non-volatile storage reserved for the parameter table (≥ 2 slots,
//       storage.hpp: kSlotSize(21) = 192 B each, so 384 B for firmware 1.0's schema).
//   bool flash_read(std::size_t offset, std::uint8_t* buf, std::size_t n);
//   bool flash_write(std::size_t offset, const std::uint8_t* buf, std::size_t n);
//       A byte range of that storage; false on failure (the app answers ERROR STORAGE). Erased
//       or never-written bytes may read as anything (0xFF on flash): each slot carries a CRC.
//       A write cut by a power loss may leave any prefix of the range written.
//   std::size_t flash_slot_stride();   (optional)
//       Offset of the second slot (≥ 192 B). A flash that erases and programs whole pages
//       should return a multiple of its page (the SAM3X8E: 256), so that saving one slot never
//       rewrites the page holding the other; flash_size() must then be ≥ stride + 192.
//       Without it the slots are contiguous, as in the emulator's file (image compatible).
//
// The board calls App::poll() as often as it can (serial in, replies and telemetry out, the
// watchdog) and App::tick() once per control period, App::dt_us() µs apart. poll() and tick()
// share the app's state: call them from the same context (both from loop(), as below), or
// mask the timer interrupt that calls tick() while poll() runs. A sketch:
//
//   struct DueBoard { /* the members above */ };
//   DueBoard board;
//   fpic::App<float, DueBoard> app(board);   // ≈ 13 KB of RAM (static, not on the stack)
//   void setup() { /* pins, encoder interrupts, SerialUSB.begin */ app.begin(); }
//   void loop() {
//       static std::uint32_t next = micros();
//       app.poll();
//       if (std::int32_t(micros() - next) >= 0) { next += app.dt_us(); app.tick(); }
//   }
//
// See app.hpp.
#pragma once
#include <cstddef>
#include <cstdint>

namespace fpic {

// The BTS7960 (IBT-2) half-bridge pair wants two non-negative duties: RPWM drives one way,
// LPWM the other, never both. full_scale: the board's PWM counter top (255 with 8-bit
// analogWrite, 4095 with analogWriteResolution(12)). duty: signed, in PWM units (±255).
struct BridgeDuty {
    std::uint16_t rpwm;
    std::uint16_t lpwm;
};

inline BridgeDuty bts7960_split(float duty, std::uint16_t full_scale = 255) {
    BridgeDuty out{0, 0};
    if (!(duty == duty)) return out;  // NaN: off
    float mag = duty < 0.0f ? -duty : duty;
    if (mag > 255.0f) mag = 255.0f;
    const std::uint16_t counts = std::uint16_t(mag * float(full_scale) / 255.0f + 0.5f);
    if (duty > 0.0f) out.rpwm = counts;
    if (duty < 0.0f) out.lpwm = counts;
    return out;
}

}  // namespace fpic
