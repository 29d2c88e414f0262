/* The board's lines behind a few inline functions, so the logic reads without register names.
 *
 * Pins come from the generated pins.h (the board file's [usb.sequencer.pins]). Enables are active high with a
 * pull-down on the board, so a floating pin (reset, a watchdog restart) leaves every module off. The DIP switch's
 * two poles per channel and the power-good lines are read through the port's PIN register; the DIP poles close to
 * ground and use the internal pull-ups. */
#ifndef SEQ_BOARD_H
#define SEQ_BOARD_H

#include <avr/io.h>
#include <stdint.h>

#include "pins.h"

struct pin {
    volatile uint8_t *port, *ddr, *in;
    uint8_t mask;
};

#define PIN_INIT(k, P, b) {&PORT##P, &DDR##P, &PIN##P, (uint8_t)(1u << (b))}
#define PIN_ENTRY(k, P, b) PIN_INIT(k, P, b),
extern const struct pin board_enable[SEQ_CHANNELS];
extern const struct pin board_pgood[SEQ_CHANNELS];
extern const struct pin board_dip_manual[SEQ_CHANNELS];
extern const struct pin board_dip_on[SEQ_CHANNELS];
extern const struct pin board_led_status;
extern const struct pin board_led_fault;

static inline void pin_write(const struct pin *p, uint8_t on)
{
    if (on)
        *p->port |= p->mask;
    else
        *p->port &= (uint8_t)~p->mask;
}

static inline uint8_t pin_read(const struct pin *p) { return (*p->in & p->mask) != 0; }

/* Close (1) or open (0) channel k's opto switch. */
static inline void board_enable_write(uint8_t k, uint8_t on) { pin_write(&board_enable[k], on); }

/* The rail's supervisor says the module's 5 V is up. */
static inline uint8_t board_power_good(uint8_t k) { return pin_read(&board_pgood[k]); }

/* The DIP switch of channel k: 0 free (the MCU drives it), 1 held on, 2 held off. */
enum dip { DIP_FREE = 0, DIP_HELD_ON = 1, DIP_HELD_OFF = 2 };
static inline enum dip board_dip(uint8_t k)
{
    if (pin_read(&board_dip_manual[k]))        /* pole 1 open (pulled up): the MCU decides */
        return DIP_FREE;
    return pin_read(&board_dip_on[k]) ? DIP_HELD_OFF : DIP_HELD_ON;
}

static inline void board_led_status_write(uint8_t on) { pin_write(&board_led_status, on); }
/* The fault LED hangs from 5 V into its pin (active low): the pin is PE2, HWB, which must read high at reset or
 * the chip starts its DFU bootloader instead of the firmware. */
static inline void board_led_fault_write(uint8_t on) { pin_write(&board_led_fault, !on); }

/* Every enable low and driven, LEDs off, inputs with their pull-ups: the safe state. Plain register writes with
 * constant addresses (no table), so it works in .init3, before .data is loaded. */
#define SAFE_OUTPUT(k, P, b) PORT##P &= (uint8_t)~(1u << (b)); DDR##P |= (uint8_t)(1u << (b));
#define SAFE_INPUT(k, P, b) DDR##P &= (uint8_t)~(1u << (b)); PORT##P &= (uint8_t)~(1u << (b));
#define SAFE_PULLUP(k, P, b) DDR##P &= (uint8_t)~(1u << (b)); PORT##P |= (uint8_t)(1u << (b));
#define SAFE_HIGH(k, P, b) PORT##P |= (uint8_t)(1u << (b)); DDR##P |= (uint8_t)(1u << (b));
static inline void board_safe(void)
{
    SEQ_PINS_ENABLE(SAFE_OUTPUT)          /* low first, then driven: the line never goes high on the way */
    SEQ_PINS_POWER_GOOD(SAFE_INPUT)       /* driven by the rail supervisors */
    SEQ_PINS_DIP_MANUAL(SAFE_PULLUP)      /* DIP poles close to ground */
    SEQ_PINS_DIP_ON(SAFE_PULLUP)
    SEQ_PIN_LED_STATUS(SAFE_OUTPUT)
    SEQ_PIN_LED_FAULT(SAFE_HIGH)          /* active low: off */
}

#endif
