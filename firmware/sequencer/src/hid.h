/* The HID class's report queue: replies and events wait here for the host's next IN transaction.
 *
 * An entry holds a report's first REPORT_USED_BYTES bytes (the rest of the 64 are zero on the wire). The queue is
 * filled by the sequencer and drained by usb.c; an event that finds it full is dropped and counted, and usb.c takes
 * an OUT report only while there is room for its reply and the events it may cause. */
#ifndef SEQ_HID_H
#define SEQ_HID_H

#include <stdint.h>

#include "protocol.h"

#define HID_QUEUE_LEN 24
#define HID_ROOM_FOR_A_REQUEST 12     /* a reply, a switch event per channel, an abort, spare */

uint8_t *hid_push(void);             /* a zeroed entry to fill, or 0 when full */
uint8_t hid_room(void);
const uint8_t *hid_peek(void);       /* the oldest entry, or 0 */
void hid_pop(void);
void hid_clear(void);

#endif
