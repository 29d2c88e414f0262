/* The boot sequencer: the six channels, their DIP switches and power-good, the boot sequence, and the protocol of
 * hil/sequencer/protocol.py (requests in, replies and events out through hid.h's queue).
 *
 * The firmware drives each channel's enable; the board's DIP switch can hold a channel on or off whatever the
 * enable says, and the firmware reads both poles to report it. A closed switch whose power-good has not risen
 * within PROTO_POWER_GOOD_TIMEOUT_MS, or whose power-good falls (the load switch limiting an over-current), is
 * opened and its fault latched until the channel is switched on again. */
#ifndef SEQ_SEQUENCER_H
#define SEQ_SEQUENCER_H

#include <stdint.h>

void seq_init(uint8_t reset_cause);
void seq_tick(void);          /* once per millisecond */
void seq_safe(void);          /* every enable off, any sequence abandoned */

#endif
