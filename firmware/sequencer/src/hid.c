/* The report queue of hid.h: a ring of fixed entries, no allocation. */
#include <string.h>

#include "hid.h"

static uint8_t queue[HID_QUEUE_LEN][REPORT_USED_BYTES];
static uint8_t head, count;

uint8_t *hid_push(void)
{
    if (count == HID_QUEUE_LEN)
        return 0;
    uint8_t *entry = queue[(uint8_t)(head + count) % HID_QUEUE_LEN];
    count++;
    memset(entry, 0, REPORT_USED_BYTES);
    return entry;
}

uint8_t hid_room(void) { return HID_QUEUE_LEN - count; }

const uint8_t *hid_peek(void) { return count ? queue[head] : 0; }

void hid_pop(void)
{
    if (count) {
        head = (uint8_t)(head + 1) % HID_QUEUE_LEN;
        count--;
    }
}

void hid_clear(void) { head = count = 0; }
