// COMPILE-CHECK STUB, not the Arduino SAM core: the declarations of Arduino.h (with the SAM
// core's CMSIS/libsam parts: sam3x8e.h, pio.h, pmc.h, efc.h, tc.h) that the sketch uses, with
// the SAM core's signatures and register layouts, so that arm-none-eabi-g++ can compile the
// sketch where arduino:sam is not installed (tests/test_firmware_timing.py,
// tests/test_firmware_due_core.py; the latter also builds against the real core when
// FPIC_ARDUINO_SAM_CORE names one). Nothing here is linked or run; the real build uses the core
// (README.md).
//
// The real Arduino.h includes the C headers below first, then defines the function-like macros
// of wiring_constants.h (min, max, abs, round, constrain, ..., interrupts(), noInterrupts()) and
// `true`/`false` as integers; they stay defined for every header included after it (the core's
// own <math.h>/<stdlib.h> have already pulled in <cmath>/<cstdlib>, so including those again
// does not #undef them). This stub does the same, in the same order and with the same
// definitions (arduino:sam 1.6.12, cores/arduino/Arduino.h and wiring_constants.h), so that a
// core header that would collide with them (`std::min(a, b)`, `std::round(x)`, a member named
// `round`, `numeric_limits<T>::max()` after the macros...) fails here as it would on the board.
// Not mirrored: binary.h's B0...B11111111, variant.h's pin names, sam3x8e.h's peripheral
// macros (only the real-core build catches a collision with those).
#pragma once
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#include <math.h>

#include <stddef.h>

// -- CMSIS core_cmFunc.h (as in the core: no "memory" clobber) ----------------------------------
__attribute__((always_inline)) static inline void __enable_irq(void) {
    __asm__ volatile("cpsie i");
}
__attribute__((always_inline)) static inline void __disable_irq(void) {
    __asm__ volatile("cpsid i");
}

// -- cores/arduino/wiring_constants.h, verbatim ---------------------------------------------------
#ifdef __cplusplus
extern "C"{
#endif // __cplusplus

#define HIGH 0x1
#define LOW  0x0

#define INPUT 0x0
#define OUTPUT 0x1
#define INPUT_PULLUP 0x2

#define true 0x1
#define false 0x0

#define PI 3.1415926535897932384626433832795
#define HALF_PI 1.5707963267948966192313216916398
#define TWO_PI 6.283185307179586476925286766559
#define DEG_TO_RAD 0.017453292519943295769236907684886
#define RAD_TO_DEG 57.295779513082320876798154814105
#define EULER 2.718281828459045235360287471352

#define SERIAL  0x0
#define DISPLAY 0x1

enum BitOrder {
	LSBFIRST = 0,
	MSBFIRST = 1
};

//      LOW 0
//      HIGH 1
#define CHANGE 2
#define FALLING 3
#define RISING 4

#define DEFAULT 1
#define EXTERNAL 0

// undefine stdlib's abs if encountered
#ifdef abs
#undef abs
#endif // abs

#ifndef min
#define min(a,b) ((a)<(b)?(a):(b))
#endif // min

#ifndef max
#define max(a,b) ((a)>(b)?(a):(b))
#endif // max

#define abs(x) ((x)>0?(x):-(x))
#define constrain(amt,low,high) ((amt)<(low)?(low):((amt)>(high)?(high):(amt)))
#define round(x)     ((x)>=0?(long)((x)+0.5):(long)((x)-0.5))
#define radians(deg) ((deg)*DEG_TO_RAD)
#define degrees(rad) ((rad)*RAD_TO_DEG)
#define sq(x) ((x)*(x))

#define interrupts() __enable_irq()
#define noInterrupts() __disable_irq()

#define lowByte(w) ((uint8_t) ((w) & 0xff))
#define highByte(w) ((uint8_t) ((w) >> 8))

#define bitRead(value, bit) (((value) >> (bit)) & 0x01)
#define bitSet(value, bit) ((value) |= (1UL << (bit)))
#define bitClear(value, bit) ((value) &= ~(1UL << (bit)))
#define bitWrite(value, bit, bitvalue) (bitvalue ? bitSet(value, bit) : bitClear(value, bit))

typedef unsigned int word;

#define bit(b) (1UL << (b))

typedef bool boolean ;
typedef uint8_t byte ;

#ifdef __cplusplus
} // extern "C"
#endif // __cplusplus

// -- Arduino API (cores/arduino, variants/arduino_due_x/variant.h) -------------------------------
#define VARIANT_MCK 84000000
#define NUM_DIGITAL_PINS (66u)
#define digitalPinToInterrupt(p) ((p) < NUM_DIGITAL_PINS ? (p) : -1)

extern "C" {
void pinMode(uint32_t pin, uint32_t mode);
void digitalWrite(uint32_t pin, uint32_t val);
int digitalRead(uint32_t pin);
void analogWrite(uint32_t pin, uint32_t val);
void analogWriteResolution(int res);
uint32_t millis(void);
uint32_t micros(void);
void delay(uint32_t ms);
}
void attachInterrupt(uint32_t pin, void (*callback)(void), uint32_t mode);

class Serial_ {  // cores/arduino/USB/USBAPI.h (the native port's CDC)
public:
    void begin(uint32_t baud_count);
    int available(void);
    int availableForWrite(void);
    int read(void);
    size_t write(const uint8_t* buffer, size_t size);
    bool dtr();
};
extern Serial_ SerialUSB;

// -- CMSIS / sam3x8e.h -------------------------------------------------------------------------
typedef volatile uint32_t RwReg;
typedef volatile const uint32_t RoReg;
typedef volatile uint32_t WoReg;
typedef enum IRQn { TC3_IRQn = 30 } IRQn_Type;
void NVIC_SetPriority(IRQn_Type irq, uint32_t priority);
void NVIC_EnableIRQ(IRQn_Type irq);

typedef struct {  // component_tc.h
    WoReg TC_CCR;
    RwReg TC_CMR;
    RwReg TC_SMMR;
    RoReg Reserved1[1];
    RwReg TC_CV;
    RwReg TC_RA;
    RwReg TC_RB;
    RwReg TC_RC;
    RoReg TC_SR;
    WoReg TC_IER;
    WoReg TC_IDR;
    RoReg TC_IMR;
    RoReg Reserved2[4];
} TcChannel;
typedef struct {
    TcChannel TC_CHANNEL[3];
    WoReg TC_BCR;
    RwReg TC_BMR;
    WoReg TC_QIER;
    WoReg TC_QIDR;
    RoReg TC_QIMR;
    RoReg TC_QISR;
    RwReg TC_FMR;
    RoReg Reserved1[2];
    RwReg TC_WPMR;
} Tc;
#define TC0 ((Tc*)0x40080000U)
#define TC1 ((Tc*)0x40084000U)
#define ID_TC0 27
#define ID_TC3 30
#define TC_CCR_CLKEN (0x1u << 0)
#define TC_CCR_CLKDIS (0x1u << 1)
#define TC_CCR_SWTRG (0x1u << 2)
#define TC_CMR_TCCLKS_TIMER_CLOCK1 (0x0u << 0)
#define TC_CMR_TCCLKS_XC0 (0x5u << 0)
#define TC_CMR_WAVSEL_UP_RC (0x2u << 13)
#define TC_CMR_WAVE (0x1u << 15)
#define TC_IER_CPCS (0x1u << 4)
#define TC_BMR_QDEN (0x1u << 8)
#define TC_BMR_POSEN (0x1u << 9)
#define TC_BMR_EDGPHA (0x1u << 12)
#define TC_BMR_FILTER (0x1u << 19)
#define TC_BMR_MAXFILT(value) ((0x3fu << 20) & ((value) << 20))

typedef struct {
    RwReg EEFC_FMR;
    WoReg EEFC_FCR;
    RoReg EEFC_FSR;
    RoReg EEFC_FRR;
} Efc;
#define EFC1 ((Efc*)0x400E0C00U)
#define IFLASH1_ADDR (0x000C0000u)
#define IFLASH1_SIZE (0x40000u)
#define IFLASH1_PAGE_SIZE (256u)

typedef struct {
    RwReg PIO_Reserved[64];
} Pio;
#define PIOB ((Pio*)0x400E1000U)
#define PIO_PB25B_TIOA0 (1u << 25)
#define PIO_PB27B_TIOB0 (1u << 27)
#define PIO_DEFAULT (0u << 0)
typedef enum _EPioType { PIO_NOT_A_PIN, PIO_PERIPH_A, PIO_PERIPH_B } EPioType;

extern "C" {
uint32_t PIO_Configure(Pio* pPio, const EPioType dwType, const uint32_t dwMask,
                       const uint32_t dwAttribute);  // pio.h
uint32_t pmc_enable_periph_clk(uint32_t ul_id);     // pmc.h
uint32_t efc_perform_command(Efc* p_efc, uint32_t ul_command, uint32_t ul_argument);  // efc.h
}
#define EFC_FCMD_EWP 0x03
#define EFC_FCMD_CLB 0x09
