// The Board (core/hal.hpp) of the qemu rig: qemu's mps2-an385 (Cortex-M3) with the motor
// emulated inside the image.
//
// - serial: CMSDK APB UART0 (0x40004000), polled, no interrupts. qemu's model holds one byte
//   each way: STATE bit 0 TX full, bit 1 RX full; a write to DATA goes straight to the chardev
//   (-serial pty) and TX full stays set while the pty is full, so the host's reading paces the
//   output (nothing is lost, telemetry included: see main.cpp).
// - micros(): CMSDK APB timer 0 (0x40000000, 25 MHz, counting down), accumulated across its
//   wraps. Without -icount qemu's virtual clock follows the host's clock, so this is wall time:
//   the watchdog judges the host's heartbeats in wall time, as the Python emulator does in its
//   virtual-time (fast) mode, while the experiment itself runs in virtual time (a tick per loop
//   turn, not per dt of the clock).
// - flash: the two storage slots in RAM (2 × fpic::kSlotSize; erased to 0xFF at boot; lost when
//   qemu exits).
// - encoder and bridge: the plant (plant.hpp). pwm_write() latches the duty the app computed
//   (already through the rig's output stage, core/limits.hpp limit_pwm: the C++ twin of
//   rig_model.rig_output_stage); advance() integrates one control period with it;
//   encoder_count() is round(q / resolution), half to even as Python's round.
// - homing: the App takes the shaft to be on q(0) of the experiment at START (4π for the
//   trajectory, 0 for the set-points). The board reads the same bytes as the app with its own
//   frame reader and, on a START frame while no experiment runs, puts the shaft there at rest
//   before the app handles the frame — what an operator homing the bench does.
#pragma once
#include <cstddef>
#include <cstdint>
#include <cstring>

#include "../core/app.hpp"
#include "../core/frames.hpp"
#include "../core/messages.hpp"
#include "plant.hpp"

#ifndef FPIC_RIG_LOAD
#define FPIC_RIG_LOAD 1  // 0: none, 1: Load 1, 2: Load 2
#endif

namespace qemu_rig {

struct CmsdkUart {
    volatile std::uint32_t data, state, ctrl, intstatus, bauddiv;
};
struct CmsdkTimer {
    volatile std::uint32_t ctrl, value, reload, intstatus;
};
inline CmsdkUart& uart0() { return *reinterpret_cast<CmsdkUart*>(0x40004000u); }
inline CmsdkTimer& timer0() { return *reinterpret_cast<CmsdkTimer*>(0x40000000u); }

constexpr std::uint32_t kPclkHz = 25000000u;  // mps2-an385's APB clock
constexpr std::uint32_t kBaud = 115200u;      // nominal: qemu's pty ignores it
constexpr std::uint32_t kUartTxFull = 1u, kUartRxFull = 2u;
constexpr std::uint32_t kUartTxEn = 1u, kUartRxEn = 2u;

class QemuBoard {
public:
    QemuBoard() : plant_(motor_params(FPIC_RIG_LOAD)) {}

    void init() {
        CmsdkUart& u = uart0();
        u.ctrl = 0;
        u.bauddiv = kPclkHz / kBaud;
        u.ctrl = kUartTxEn | kUartRxEn;
        CmsdkTimer& t = timer0();
        t.ctrl = 0;
        t.reload = 0xFFFFFFFFu;
        t.value = 0xFFFFFFFFu;
        t.ctrl = 1;  // enable, no interrupt
        last_timer_ = t.value;
        std::memset(flash_, 0xFF, sizeof flash_);
        sniff_.reset();
    }

    // -- hal.hpp --------------------------------------------------------------------------------

    std::int32_t encoder_count() const {
        return std::int32_t(round_half_even_signed(plant_.q() / fpic::kResolution));
    }
    void pwm_write(float duty) { duty_ = duty; }
    std::uint32_t micros() {
        const std::uint32_t now = timer0().value;
        ticks_ += std::uint32_t(last_timer_ - now);  // a down counter
        last_timer_ = now;
        return std::uint32_t(ticks_ / (kPclkHz / 1000000u));
    }
    std::size_t serial_read(std::uint8_t* buf, std::size_t cap) {
        CmsdkUart& u = uart0();
        std::size_t n = 0;
        while (n < cap && (u.state & kUartRxFull)) buf[n++] = std::uint8_t(u.data);
        for (std::size_t i = 0; i < n; ++i)
            if (sniff_.feed(buf[i])) on_frame(sniff_.frame());
        return n;
    }
    std::size_t serial_write(const std::uint8_t* buf, std::size_t n) {
        CmsdkUart& u = uart0();
        std::size_t k = 0;
        while (k < n && !(u.state & kUartTxFull)) u.data = buf[k++];
        return k;
    }
    std::size_t flash_size() const { return sizeof flash_; }
    bool flash_read(std::size_t offset, std::uint8_t* buf, std::size_t n) const {
        if (offset > sizeof flash_ || n > sizeof flash_ - offset) return false;
        std::memcpy(buf, flash_ + offset, n);
        return true;
    }
    bool flash_write(std::size_t offset, const std::uint8_t* buf, std::size_t n) {
        if (offset > sizeof flash_ || n > sizeof flash_ - offset) return false;
        std::memcpy(flash_ + offset, buf, n);
        return true;
    }

    // -- the emulated rig -----------------------------------------------------------------------

    // Whether the app runs an experiment (main.cpp tells the board before each poll()).
    void set_running(bool running) { running_ = running; }
    // A new experiment: the plant's sub-steps for the applied control period dt [s].
    void configure(double dt) { plant_.configure(dt); }
    // One control period of the plant with the duty last written.
    void advance() { plant_.integrate(double(duty_)); }
    const MotorPlant& plant() const { return plant_; }

private:
    static long round_half_even_signed(double x) {
        return x < 0 ? -round_half_even(-x) : round_half_even(x);
    }

    void on_frame(const fpic::Frame& f) {
        if (running_ || f.type != fpic::kStart || f.payload_len != 7) return;
        plant_.home(f.payload[0] == fpic::kTrajectory ? 4.0 * fpic::kPi : 0.0);
    }

    MotorPlant plant_;
    float duty_ = 0.0f;
    bool running_ = false;
    std::uint32_t last_timer_ = 0;
    std::uint64_t ticks_ = 0;
    fpic::FrameReader sniff_;
    std::uint8_t flash_[2 * fpic::kSlotSize];  // the two storage slots
};

}  // namespace qemu_rig
