/* The boot sequencer's firmware for the ring board's ATmega32u4 (16 MHz crystal, bus powered).
 *
 * Start-up makes the pins safe before anything else (every enable low), keeps MCUSR's reset cause for the host,
 * turns JTAG off (its pins carry DIP poles), arms the watchdog, and then runs one loop: USB, the millisecond tick,
 * sleep until an interrupt. A hang anywhere is ended by the watchdog, whose reset leaves the enables floating low
 * (the board's pull-downs) until start-up drives them low again. Brown-out detection is a fuse (BODLEVEL, set by
 * `make fuses`); its reset is reported like the others. */
#include <avr/interrupt.h>
#include <avr/io.h>
#include <avr/sleep.h>
#include <avr/wdt.h>

#include "board.h"
#include "clock.h"
#include "sequencer.h"
#include "usb.h"

/* Kept across the C start-up: .noinit is neither zeroed nor loaded. */
static uint8_t reset_cause __attribute__((section(".noinit")));

/* Runs in .init3, before .data and .bss are set up: the pins go safe within a few microseconds of reset, and the
 * watchdog (left running by a watchdog reset, at its shortest period) is stopped before it fires again. */
void early(void) __attribute__((naked, used, section(".init3")));
void early(void)
{
    reset_cause = MCUSR;
    MCUSR = 0;                            /* WDRF must be cleared before WDE can be (datasheet 8.9.2) */
    wdt_disable();
    board_safe();
}

int main(void)
{
    MCUCR = 1 << JTD;                     /* JTAG off: two writes within four cycles (datasheet 26.5.1) */
    MCUCR = 1 << JTD;
    clock_init();
    seq_init(reset_cause & 0x1F);
    usb_init();
    wdt_enable(WDTO_250MS);
    set_sleep_mode(SLEEP_MODE_IDLE);      /* idle: the timer and the USB controller keep running */
    sei();
    for (;;) {
        wdt_reset();
        usb_poll();
        while (clock_take_tick())
            seq_tick();
        cli();
        if (!usb_work_pending() && !clock_tick_pending()) {
            sleep_enable();
            sei();                        /* sei; sleep: the interrupt that wakes us cannot slip in between */
            sleep_cpu();
            sleep_disable();
        }
        sei();
    }
}
