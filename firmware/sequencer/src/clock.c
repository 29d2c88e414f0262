/* clock.h's Timer0: datasheet section 13 (8-bit Timer/Counter0), CTC mode, prescaler 64, OCR0A 249. */
#include <avr/interrupt.h>
#include <avr/io.h>
#include <util/atomic.h>

#include "clock.h"

#if F_CPU != 16000000UL
#error "clock.c divides a 16 MHz clock: the board's crystal"
#endif

static volatile uint32_t uptime;
static volatile uint8_t ticks;

void clock_init(void)
{
    TCCR0A = 1 << WGM01;                 /* CTC: count to OCR0A, then start over */
    OCR0A = 249;                         /* 16 MHz / 64 / 250 = 1 kHz */
    TIMSK0 = 1 << OCIE0A;
    TCCR0B = (1 << CS01) | (1 << CS00);  /* clk/64 */
}

ISR(TIMER0_COMPA_vect)
{
    uptime++;
    if (ticks != 0xFF)
        ticks++;
}

uint32_t clock_uptime_ms(void)
{
    uint32_t t;
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE) { t = uptime; }
    return t;
}

uint16_t clock_ms(void) { return (uint16_t)clock_uptime_ms(); }

uint8_t clock_take_tick(void)
{
    uint8_t taken = 0;
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE)
    {
        if (ticks) {
            ticks--;
            taken = 1;
        }
    }
    return taken;
}

uint8_t clock_tick_pending(void) { return ticks != 0; }
