/* The millisecond clock: Timer0 in CTC mode, one compare match per millisecond at F_CPU = 16 MHz.
 * USB has no SOF in the simulator and SOF stops in suspend on the board, so all time-keeping uses this timer. */
#ifndef SEQ_CLOCK_H
#define SEQ_CLOCK_H

#include <stdint.h>

void clock_init(void);
uint16_t clock_ms(void);           /* wraps every 65.5 s: compare differences only */
uint32_t clock_uptime_ms(void);
uint8_t clock_take_tick(void);     /* 1 once for every millisecond elapsed since the last call */
uint8_t clock_tick_pending(void);

#endif
