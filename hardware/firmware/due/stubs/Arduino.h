// COMPILE-CHECK STUB, not the Arduino SAM core: the declarations of Arduino.h (with the SAM
// core's CMSIS/libsam parts: sam3x8e.h, pio.h, pmc.h, efc.h, tc.h) that the sketch uses, with
// the SAM core's signatures and register layouts, so that arm-none-eabi-g++ can compile the
// sketch here (tests/test_firmware_timing.py) where arduino:sam is not installed. Nothing here
// is linked or run; the real build uses the core (README.md).
#pragma once
#include <stddef.h>
#include <stdint.h>

// -- Arduino API (cores/arduino) -----------------------------------------------------------------
#define HIGH 0x1
#define LOW 0x0
#define INPUT 0x0
#define OUTPUT 0x1
#define INPUT_PULLUP 0x2
#define CHANGE 2
#define VARIANT_MCK 84000000
#define digitalPinToInterrupt(p) (p)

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
inline void noInterrupts() { __asm__ volatile("cpsid i" ::: "memory"); }
inline void interrupts() { __asm__ volatile("cpsie i" ::: "memory"); }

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
