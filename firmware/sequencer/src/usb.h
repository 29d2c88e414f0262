/* The ATmega32u4's USB device controller: attach on VBUS, bus reset, control transfers on endpoint 0, the HID
 * interface's interrupt IN (reports from hid.h's queue) and OUT (requests to the sequencer) endpoints.
 *
 * Everything runs from the main loop (usb_poll); the two USB vectors only mask their sources and wake the CPU, so
 * the datasheet's level-triggered interrupts never re-enter and a flag raised while masked is still seen by the
 * next poll. Descriptors are generated from the Python descriptor model (descriptors.h); the serial number is read
 * from EEPROM, where `make flash` writes each board's own. */
#ifndef SEQ_USB_H
#define SEQ_USB_H

#include <stdint.h>

void usb_init(void);
void usb_poll(void);
uint8_t usb_configured(void);
uint8_t usb_work_pending(void);     /* a flag usb_poll would act on: do not sleep */

/* The sequencer's side: one OUT report of `len` bytes (a short one too); called only with queue room. */
void seq_report(const uint8_t *buf, uint8_t len);

#endif
