// The Arduino DUE (SAM3X8E, Cortex-M3, 84 MHz) bound to the firmware's board interface
// (src/fpic/hal.hpp): quadrature encoder, BTS7960 PWM pair, native USB serial, flash storage,
// and the control-period timer. Pin map and wiring: README.md.
#pragma once
#include <stddef.h>
#include <stdint.h>

namespace due {

// Pin map (Arduino DUE pin numbers).
constexpr int kEncoderA = 2;   // TIOA0 (PB25): TC0's quadrature decoder, phase A
constexpr int kEncoderB = 13;  // TIOB0 (PB27): phase B (also the on-board LED "L", buffered)
constexpr int kRpwm = 6;       // BTS7960 RPWM: PWML7 (PC24), drives positive duty
constexpr int kLpwm = 7;       // BTS7960 LPWM: PWML6 (PC23), drives negative duty
constexpr int kREn = 22;       // BTS7960 R_EN (high: half-bridge enabled)
constexpr int kLEn = 23;       // BTS7960 L_EN
constexpr int kEncoderSign = 1;  // −1 if the motor counts down when driven with positive duty

// PWM: analogWrite on pins 6/7 (the PWM peripheral), 8-bit (0…255 = the rig's PWM units), at
// the SAM core's PWM_FREQUENCY (1 kHz).
constexpr uint16_t kPwmFullScale = 255;

// If the loop has not served the control tick for this many periods (e.g. a USB write blocked
// by a host that keeps the port open but stops reading), the timer interrupt disables the
// bridge (R_EN = L_EN = low: the motor coasts) until the next experiment starts.
constexpr uint32_t kMaxLateTicks = 5;

class Board {
public:
    // Pins, encoder, PWM at 0 with the bridge enabled, USB, flash. Call once in setup().
    void begin();

    // -- the board interface of hal.hpp ------------------------------------------------------
    int32_t encoder_count();  // during a tick: the count latched at the tick's timer instant
    void pwm_write(float duty);
    uint32_t micros();
    size_t serial_read(uint8_t* buf, size_t cap);
    size_t serial_write(const uint8_t* buf, size_t n);
    size_t flash_size();         // two slots of whole 256-byte flash pages
    size_t flash_slot_stride();  // the pages of one storage slot
    bool flash_read(size_t offset, uint8_t* buf, size_t n);
    bool flash_write(size_t offset, const uint8_t* buf, size_t n);

    // -- the control period --------------------------------------------------------------------
    // (Re)start the tick timer (TC1 channel 0, MCK/2 = 42 MHz) with this period [µs].
    void start_ticks(uint32_t period_us);
    uint32_t tick_period_us() const { return period_us_; }
    // True once per elapsed period, with the encoder count of that instant latched for
    // encoder_count() until end_tick(). Periods the loop missed are counted in overruns().
    bool begin_tick();
    void end_tick() { in_tick_ = false; }
    uint32_t overruns() const { return overruns_; }
    bool stalled() const { return stalled_; }
    void clear_stall();  // a new experiment: the bridge may be enabled again

    void on_timer_interrupt();  // from TC3_Handler
    void on_encoder_edge();     // from the pin interrupts (FPIC_ENCODER_ISR builds only)

private:
    int32_t read_counter();
    void set_bridge(bool enabled);

    volatile int32_t latched_ = 0;
    volatile uint32_t pending_ = 0;  // periods elapsed and not yet served
    volatile bool stalled_ = false;
    volatile int32_t isr_count_ = 0;  // FPIC_ENCODER_ISR: the software decoder's count
    volatile uint8_t isr_state_ = 0;
    uint32_t overruns_ = 0;
    uint32_t period_us_ = 0;
    bool in_tick_ = false;
};

}  // namespace due
