// due::Board: the DUE's peripherals behind the firmware's board interface (hal.hpp).
//
// Encoder: TC0's hardware quadrature decoder (QDEC) on TIOA0/TIOB0 = pins 2/13 counts every
// edge of both phases (4 counts per line) in TC0 channel 0's counter with no CPU time and no
// lost edges at any speed the motor reaches; building with -DFPIC_ENCODER_ISR instead decodes
// in pin-change interrupts (attachInterrupt on both phases), for boards wired to other pins.
// PWM: analogWrite (8 bit, 1 kHz) on pins 6/7. Serial: SerialUSB (the native USB port).
// Flash: the last 2 × kSlotPages 256-byte pages of bank 1 (EFC1), kSlotPages per storage slot
// (flash_slot_stride() = kSlotPages × 256), each erased and written whole through the ROM's IAP
// (efc_perform_command, command EWP), so saving one slot never touches the other's pages.
// Tick: TC1 channel 0 (TC3 interrupt) latches the encoder count at each period and counts the
// periods; the loop serves them. A failed assert() (libsam's PWM driver) stops the motor and
// halts (__assert_func at the end: keeps newlib's stdio and malloc out of the image).
#include <Arduino.h>
#include <assert.h>  // newlib's __assert_func declaration, which the definition below must match
#include <string.h>

#include "due_board.hpp"
#include "src/fpic/hal.hpp"
#include "src/fpic/storage.hpp"

namespace due {

namespace {
constexpr uint32_t kPageSize = IFLASH1_PAGE_SIZE;  // 256 B
constexpr uint32_t kPagesInBank = IFLASH1_SIZE / IFLASH1_PAGE_SIZE;
constexpr uint32_t kSlots = 2;
// Whole pages per slot (33 for the 8 219-byte slot: room for 2000 f32 taps).
constexpr uint32_t kSlotPages = (fpic::kSlotSize + kPageSize - 1) / kPageSize;
constexpr uint32_t kFirstPage = kPagesInBank - kSlots * kSlotPages;  // the end of bank 1

inline uint32_t page_address(uint32_t page) { return IFLASH1_ADDR + page * kPageSize; }

Board* g_board = nullptr;
}  // namespace

void Board::begin() {
    g_board = this;
    pinMode(kREn, OUTPUT);
    pinMode(kLEn, OUTPUT);
    set_bridge(false);
    analogWriteResolution(8);
    analogWrite(kRpwm, 0);
    analogWrite(kLpwm, 0);
#if defined(FPIC_ENCODER_ISR)
    pinMode(kEncoderA, INPUT);
    pinMode(kEncoderB, INPUT);
    isr_state_ = uint8_t(digitalRead(kEncoderA) << 1 | digitalRead(kEncoderB));
    attachInterrupt(digitalPinToInterrupt(kEncoderA), [] { g_board->on_encoder_edge(); }, CHANGE);
    attachInterrupt(digitalPinToInterrupt(kEncoderB), [] { g_board->on_encoder_edge(); }, CHANGE);
#else
    // TIOA0 = PB25, TIOB0 = PB27 to peripheral B; TC0 channel 0 clocked by the decoder (XC0),
    // position mode, both edges of both phases, glitch filter of 8 × MCK periods.
    PIO_Configure(PIOB, PIO_PERIPH_B, PIO_PB25B_TIOA0 | PIO_PB27B_TIOB0, PIO_DEFAULT);
    pmc_enable_periph_clk(ID_TC0);
    TC0->TC_CHANNEL[0].TC_CMR = TC_CMR_TCCLKS_XC0;
    TC0->TC_BMR = TC_BMR_QDEN | TC_BMR_POSEN | TC_BMR_EDGPHA | TC_BMR_FILTER | TC_BMR_MAXFILT(7);
    TC0->TC_CHANNEL[0].TC_CCR = TC_CCR_CLKEN | TC_CCR_SWTRG;
#endif
    SerialUSB.begin(0);  // the baud rate means nothing on the native port
    // Clear the lock bits of the two storage pages (a no-op when unlocked, the default).
    for (uint32_t k = 0; k < kSlots * kSlotPages; ++k)
        efc_perform_command(EFC1, EFC_FCMD_CLB, kFirstPage + k);
    set_bridge(true);
}

int32_t Board::read_counter() {
#if defined(FPIC_ENCODER_ISR)
    return isr_count_;
#else
    return int32_t(TC0->TC_CHANNEL[0].TC_CV);
#endif
}

int32_t Board::encoder_count() { return kEncoderSign * (in_tick_ ? latched_ : read_counter()); }

void Board::set_bridge(bool enabled) {
    digitalWrite(kREn, enabled ? HIGH : LOW);
    digitalWrite(kLEn, enabled ? HIGH : LOW);
}

void Board::pwm_write(float duty) {
    const fpic::BridgeDuty d = fpic::bts7960_split(stalled_ ? 0.0f : duty, kPwmFullScale);
    analogWrite(kRpwm, d.rpwm);
    analogWrite(kLpwm, d.lpwm);
}

uint32_t Board::micros() { return ::micros(); }

size_t Board::serial_read(uint8_t* buf, size_t cap) {
    size_t n = 0;
    while (n < cap && SerialUSB.available() > 0) buf[n++] = uint8_t(SerialUSB.read());
    return n;
}

size_t Board::serial_write(const uint8_t* buf, size_t n) {
    // Nothing goes out until a host opens the port (DTR); at most one USB packet per call.
    if (!SerialUSB.dtr()) return 0;
    const int room = SerialUSB.availableForWrite();
    if (room <= 0) return 0;
    return SerialUSB.write(buf, n < size_t(room) ? n : size_t(room));
}

size_t Board::flash_size() { return kSlots * kSlotPages * kPageSize; }

// slot k from page kFirstPage + k × kSlotPages
size_t Board::flash_slot_stride() { return kSlotPages * kPageSize; }

bool Board::flash_read(size_t offset, uint8_t* buf, size_t n) {
    if (offset > flash_size() || n > flash_size() - offset) return false;
    memcpy(buf, reinterpret_cast<const void*>(page_address(kFirstPage) + offset), n);
    return true;
}

bool Board::flash_write(size_t offset, const uint8_t* buf, size_t n) {
    if (offset > flash_size() || n > flash_size() - offset) return false;
    while (n > 0) {  // page by page: the rest of each page is kept
        const uint32_t page = kFirstPage + uint32_t(offset / kPageSize);
        const size_t within = offset % kPageSize;
        const size_t run = n < kPageSize - within ? n : kPageSize - within;
        uint32_t image[kPageSize / 4];
        memcpy(image, reinterpret_cast<const void*>(page_address(page)), kPageSize);
        memcpy(reinterpret_cast<uint8_t*>(image) + within, buf, run);
        // The page's latch buffer takes 32-bit writes to any address in the page.
        volatile uint32_t* latch = reinterpret_cast<volatile uint32_t*>(page_address(page));
        for (uint32_t w = 0; w < kPageSize / 4; ++w) latch[w] = image[w];
        if (efc_perform_command(EFC1, EFC_FCMD_EWP, page) != 0) return false;
        if (memcmp(reinterpret_cast<const void*>(page_address(page) + within), buf, run) != 0)
            return false;
        offset += run;
        buf += run;
        n -= run;
    }
    return true;
}

void Board::start_ticks(uint32_t period_us) {
    period_us_ = period_us;
    pmc_enable_periph_clk(ID_TC3);  // TC1 channel 0
    TC1->TC_CHANNEL[0].TC_CCR = TC_CCR_CLKDIS;
    TC1->TC_CHANNEL[0].TC_CMR =
        TC_CMR_TCCLKS_TIMER_CLOCK1 | TC_CMR_WAVE | TC_CMR_WAVSEL_UP_RC;  // MCK/2, up to RC
    TC1->TC_CHANNEL[0].TC_RC = (VARIANT_MCK / 2 / 1000000) * period_us;
    TC1->TC_CHANNEL[0].TC_IER = TC_IER_CPCS;
    TC1->TC_CHANNEL[0].TC_IDR = ~TC_IER_CPCS;
    NVIC_SetPriority(TC3_IRQn, 0);  // above USB: the sampling instant stays exact
    NVIC_EnableIRQ(TC3_IRQn);
    pending_ = 0;
    TC1->TC_CHANNEL[0].TC_CCR = TC_CCR_CLKEN | TC_CCR_SWTRG;
}

void Board::on_timer_interrupt() {
    (void)TC1->TC_CHANNEL[0].TC_SR;  // reading the status clears the compare flag
    latched_ = read_counter();
    const uint32_t late = pending_ + 1;
    pending_ = late;
    if (late > kMaxLateTicks && !stalled_) {
        stalled_ = true;
        set_bridge(false);  // the loop is stuck: let the motor coast
    }
}

bool Board::begin_tick() {
    // The core's noInterrupts()/interrupts() are CMSIS's cpsid/cpsie without a "memory"
    // clobber: the barriers keep the compiler from moving the accesses out of the section.
    noInterrupts();
    __asm__ volatile("" ::: "memory");
    const uint32_t due_now = pending_;
    pending_ = 0;
    in_tick_ = due_now > 0;
    __asm__ volatile("" ::: "memory");
    interrupts();
    if (due_now > 1) overruns_ += due_now - 1;  // periods lost: served once, counted
    return in_tick_;
}

void Board::clear_stall() {
    if (!stalled_) return;
    stalled_ = false;
    set_bridge(true);
}

void Board::on_encoder_edge() {
#if defined(FPIC_ENCODER_ISR)
    // Gray-code step table: index (previous AB << 2 | current AB) → −1, 0, +1 (0 also for the
    // impossible double step).
    static const int8_t kStep[16] = {0, 1, -1, 0, -1, 0, 0, 1, 1, 0, 0, -1, 0, -1, 1, 0};
    const uint8_t now = uint8_t(digitalRead(kEncoderA) << 1 | digitalRead(kEncoderB));
    isr_count_ = isr_count_ + kStep[(isr_state_ << 2) | now];
    isr_state_ = now;
#endif
}

}  // namespace due

// TC1 channel 0's interrupt vector (the SAM core names it TC3).
extern "C" void TC3_Handler() {
    if (due::g_board) due::g_board->on_timer_interrupt();
}

#if !defined(FPIC_NEWLIB_ASSERT)
// A failed assert(). The only asserts in the image are those of libsam's PWM and TC drivers
// (pwmc.c, tc.c: precompiled in the core's libsam_sam3x8e_gcc_rel.a, reached through
// analogWrite): a wrong channel configuration, i.e. a programming error, not a run-time
// condition. newlib's __assert_func prints the message with fiprintf and aborts, which links
// stdio and malloc into the image (13 424 B of the 58 980 B .bin and 1 460 B of RAM, measured
// with arduino:sam 1.6.12 and gcc 12.2.1; ../README.md) although nothing here could show the
// message. This definition replaces newlib's (the linker takes the sketch's before searching
// libc): it disables both half-bridges (the motor coasts) and halts with the interrupts off, so
// nothing drives the bridge again until a reset. It must not return: libsam's callers are
// compiled as if it never does. -DFPIC_NEWLIB_ASSERT keeps newlib's (to measure the difference).
extern "C" __attribute__((noreturn)) void __assert_func(const char*, int, const char*,
                                                        const char*) {
    noInterrupts();
    digitalWrite(due::kREn, LOW);
    digitalWrite(due::kLEn, LOW);
    for (;;) __asm__ volatile("wfi");
}
#endif
