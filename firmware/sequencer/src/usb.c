/* usb.h's controller driver, written from the ATmega32u4 datasheet (section 21-22: USB controller, device mode). */
#include <avr/eeprom.h>
#include <avr/interrupt.h>
#include <avr/io.h>
#include <avr/pgmspace.h>
#include <avr/wdt.h>

#include "clock.h"
#include "descriptors.h"
#include "hid.h"
#include "protocol.h"
#include "usb.h"

/* The unit's serial number: `make flash SERIAL=...` writes it; the .eep image carries the default. */
#ifndef SEQ_SERIAL
#define SEQ_SERIAL USB_SERIAL_DEFAULT
#endif
char eeprom_serial[USB_SERIAL_MAX] EEMEM = SEQ_SERIAL;

static const uint8_t device_descriptor[] PROGMEM = USB_DEVICE_DESCRIPTOR;
static const uint8_t config_descriptor[] PROGMEM = USB_CONFIG_DESCRIPTOR;
static const uint8_t report_descriptor[] PROGMEM = USB_HID_REPORT_DESCRIPTOR;
static const uint8_t string0[] PROGMEM = USB_STRING0;
static const uint8_t string1[] PROGMEM = USB_STRING1;
static const uint8_t string2[] PROGMEM = USB_STRING2;

enum usb_state { USB_WAIT_VBUS, USB_ATTACHED, USB_CONFIGURED };
static enum usb_state state;
static uint8_t configuration;

#define EP_CONTROL 0
#define EP_INTERRUPT ((1 << EPTYPE1) | (1 << EPTYPE0))
#define EP_SIZE_64 ((1 << EPSIZE1) | (1 << EPSIZE0))
#define EP0_TIMEOUT_MS 50

enum { REQ_GET_STATUS = 0, REQ_SET_ADDRESS = 5, REQ_GET_DESCRIPTOR = 6, REQ_GET_CONFIGURATION = 8,
       REQ_SET_CONFIGURATION = 9, REQ_GET_INTERFACE = 10, HID_SET_IDLE = 0x0A, HID_SET_PROTOCOL = 0x0B };
enum { DESC_DEVICE = 1, DESC_CONFIG = 2, DESC_STRING = 3, DESC_HID = 0x21, DESC_REPORT = 0x22 };

static uint8_t ep_configure(uint8_t num, uint8_t cfg0, uint8_t cfg1)
{
    UENUM = num;
    UECONX = 1 << EPEN;
    UECFG0X = cfg0;
    UECFG1X = cfg1 | (1 << ALLOC);          /* 22.6: configure, then allocate; CFGOK says it fitted */
    return (UESTA0X & (1 << CFGOK)) != 0;
}

void usb_init(void)
{
    UHWCON = 1 << UVREGE;                    /* the pad regulator: the board runs from VBUS at 5 V */
    USBCON = (1 << USBE) | (1 << FRZCLK);    /* 21.12: enable the controller with its clock frozen ... */
    PLLCSR = (1 << PINDIV) | (1 << PLLE);    /* ... start the PLL from the 16 MHz crystal (PINDIV halves it) ... */
    uint16_t start = clock_ms();
    while (!(PLLCSR & (1 << PLOCK)) && (uint16_t)(clock_ms() - start) < 100)
        wdt_reset();
    USBCON = (1 << USBE) | (1 << OTGPADE);   /* ... then unfreeze it, with the VBUS pad on */
    UDCON = 1 << DETACH;                     /* full speed, detached until VBUS is seen */
    state = USB_WAIT_VBUS;
}

uint8_t usb_configured(void) { return state == USB_CONFIGURED; }

static uint8_t vbus(void) { return (USBSTA & (1 << VBUS)) != 0; }

/* Wait for endpoint 0's bank (TXINI) or the host ending the data stage (RXOUTI) or a new SETUP. */
static uint8_t ep0_wait_in(void)
{
    uint16_t start = clock_ms();
    for (;;) {
        uint8_t i = UEINTX;
        if (i & ((1 << RXOUTI) | (1 << RXSTPI)))
            return 0;
        if (i & (1 << TXINI))
            return 1;
        if ((uint16_t)(clock_ms() - start) > EP0_TIMEOUT_MS)
            return 0;
        wdt_reset();
    }
}

static void ep0_status_out(void)
{
    uint16_t start = clock_ms();
    while (!(UEINTX & ((1 << RXOUTI) | (1 << RXSTPI)))) {
        if ((uint16_t)(clock_ms() - start) > EP0_TIMEOUT_MS)
            return;
        wdt_reset();
    }
    if (UEINTX & (1 << RXOUTI))
        UEINTX = (uint8_t)~(1 << RXOUTI);
}

/* A control read's data stage (from flash or RAM), a zero-length packet where the length is a multiple of the
 * packet size and short of what the host asked, then the status stage. */
static void ep0_send(const uint8_t *data, uint16_t len, uint16_t asked, uint8_t in_flash)
{
    if (len > asked)
        len = asked;
    uint8_t zlp = len < asked && len % USB_EP0_SIZE == 0;
    do {
        if (!ep0_wait_in())
            return;
        uint8_t n = len < USB_EP0_SIZE ? (uint8_t)len : USB_EP0_SIZE;
        for (uint8_t i = 0; i < n; i++)
            UEDATX = in_flash ? pgm_read_byte(data++) : *data++;
        len -= n;
        UEINTX = (uint8_t)~(1 << TXINI);
        if (!len && n < USB_EP0_SIZE)
            zlp = 0;
    } while (len);
    if (zlp && ep0_wait_in())
        UEINTX = (uint8_t)~(1 << TXINI);
    ep0_status_out();
}

static void ep0_ack(void) { UEINTX = (uint8_t)~(1 << TXINI); }   /* a no-data request's status stage */

static void ep0_stall(void) { UECONX |= 1 << STALLRQ; }

static void send_serial(uint16_t asked)
{
    uint8_t d[2 + 2 * USB_SERIAL_MAX];
    uint8_t n = 0;
    while (n < USB_SERIAL_MAX) {
        uint8_t c = eeprom_read_byte((const uint8_t *)&eeprom_serial[n]);
        if (c == 0 || c == 0xFF)                /* NUL-terminated; an erased EEPROM reads 0xFF */
            break;
        d[2 + 2 * n] = c;
        d[3 + 2 * n] = 0;
        n++;
    }
    d[0] = (uint8_t)(2 + 2 * n);
    d[1] = DESC_STRING;
    ep0_send(d, d[0], asked, 0);
}

static void get_descriptor(uint8_t type, uint8_t index, uint16_t asked)
{
    switch (type) {
    case DESC_DEVICE: ep0_send(device_descriptor, sizeof device_descriptor, asked, 1); break;
    case DESC_CONFIG: ep0_send(config_descriptor, sizeof config_descriptor, asked, 1); break;
    case DESC_HID: ep0_send(config_descriptor + USB_HID_DESCRIPTOR_OFFSET, 9, asked, 1); break;
    case DESC_REPORT: ep0_send(report_descriptor, sizeof report_descriptor, asked, 1); break;
    case DESC_STRING:
        switch (index) {
        case 0: ep0_send(string0, sizeof string0, asked, 1); break;
        case 1: ep0_send(string1, sizeof string1, asked, 1); break;
        case 2: ep0_send(string2, sizeof string2, asked, 1); break;
        case USB_SERIAL_INDEX: send_serial(asked); break;
        default: ep0_stall(); break;
        }
        break;
    default: ep0_stall(); break;
    }
}

static void control(void)
{
    uint8_t s[8];
    for (uint8_t i = 0; i < 8; i++)
        s[i] = UEDATX;
    UEINTX = (uint8_t)~((1 << RXSTPI) | (1 << RXOUTI) | (1 << TXINI));   /* 22.12: acknowledge the SETUP */
    uint8_t type = s[0], request = s[1];
    uint16_t value = s[2] | (uint16_t)s[3] << 8, length = s[6] | (uint16_t)s[7] << 8;

    if (type == 0x80 && request == REQ_GET_DESCRIPTOR) {
        get_descriptor((uint8_t)(value >> 8), (uint8_t)value, length);
    } else if (type == 0x81 && request == REQ_GET_DESCRIPTOR) {          /* HID: interface recipient */
        get_descriptor((uint8_t)(value >> 8), (uint8_t)value, length);
    } else if (type == 0x00 && request == REQ_SET_ADDRESS) {
        UDADDR = value & 0x7F;                                          /* 22.7: address first, ADDEN after */
        ep0_ack();
        if (ep0_wait_in())
            UDADDR |= 1 << ADDEN;
    } else if (type == 0x00 && request == REQ_SET_CONFIGURATION && value <= 1) {
        configuration = (uint8_t)value;
        ep0_ack();
        if (configuration) {
            ep_configure(USB_EP_IN, EP_INTERRUPT | (1 << EPDIR), EP_SIZE_64);
            ep_configure(USB_EP_OUT, EP_INTERRUPT, EP_SIZE_64);
            UERST = (1 << USB_EP_IN) | (1 << USB_EP_OUT);                /* fresh FIFOs and data toggles */
            UERST = 0;
            hid_clear();
            state = USB_CONFIGURED;
        } else {
            state = USB_ATTACHED;
        }
        UENUM = 0;
    } else if (type == 0x80 && request == REQ_GET_CONFIGURATION) {
        ep0_send(&configuration, 1, length, 0);
    } else if ((type == 0x80 || type == 0x81 || type == 0x82) && request == REQ_GET_STATUS) {
        static const uint8_t zero[2] = {0, 0};                         /* bus powered, no remote wake-up */
        ep0_send(zero, 2, length, 0);
    } else if (type == 0x81 && request == REQ_GET_INTERFACE) {
        static const uint8_t alt0 = 0;
        ep0_send(&alt0, 1, length, 0);
    } else if (type == 0x21 && (request == HID_SET_IDLE || request == HID_SET_PROTOCOL)) {
        ep0_ack();
    } else {
        ep0_stall();                          /* everything else, GET_REPORT included: the host uses the endpoints */
    }
}

static void bus_reset(void)
{
    UDINT = (uint8_t)~(1 << EORSTI);
    ep_configure(0, EP_CONTROL, EP_SIZE_64);
    UEIENX = 1 << RXSTPE;
    configuration = 0;
    hid_clear();
    state = USB_ATTACHED;
}

static void receive(void)
{
    uint8_t buf[USB_EP_SIZE];
    UENUM = USB_EP_OUT;
    uint8_t n = UEBCLX;
    UEINTX = (uint8_t)~(1 << RXOUTI);        /* 22.13: acknowledge, read the bank, then free it (FIFOCON) */
    if (n > USB_EP_SIZE)
        n = USB_EP_SIZE;
    for (uint8_t i = 0; i < n; i++)
        buf[i] = UEDATX;
    UEINTX = (uint8_t)~(1 << FIFOCON);
    seq_report(buf, n);
}

static void transmit(void)
{
    const uint8_t *report = hid_peek();
    UENUM = USB_EP_IN;
    UEINTX = (uint8_t)~(1 << TXINI);         /* 22.14: take the free bank, fill it, hand it over (FIFOCON) */
    for (uint8_t i = 0; i < PROTO_REPORT_BYTES; i++)
        UEDATX = i < REPORT_USED_BYTES ? report[i] : 0;
    UEINTX = (uint8_t)~(1 << FIFOCON);
    hid_pop();
}

void usb_poll(void)
{
    switch (state) {
    case USB_WAIT_VBUS:
        if (vbus()) {
            UDINT = 0;
            UDIEN = 1 << EORSTE;             /* before attaching, or the first bus reset goes unseen */
            UDCON &= (uint8_t)~(1 << DETACH);
            state = USB_ATTACHED;
        }
        return;
    case USB_ATTACHED:
    case USB_CONFIGURED:
        if (!vbus()) {                       /* unplugged: detach and wait for the next VBUS */
            UDCON |= 1 << DETACH;
            UDIEN = 0;
            hid_clear();
            state = USB_WAIT_VBUS;
            return;
        }
        break;
    default:                                 /* a state that cannot be: start over, detached */
        UDCON |= 1 << DETACH;
        state = USB_WAIT_VBUS;
        return;
    }
    if (UDINT & (1 << EORSTI))
        bus_reset();
    UDIEN = 1 << EORSTE;
    UENUM = 0;
    if (UEINTX & (1 << RXSTPI))
        control();
    UENUM = 0;
    UEIENX = 1 << RXSTPE;
    if (state != USB_CONFIGURED)
        return;
    UENUM = USB_EP_IN;
    while ((UEINTX & (1 << TXINI)) && hid_peek())
        transmit();
    UEIENX = hid_peek() ? 1 << TXINE : 0;
    UENUM = USB_EP_OUT;
    if ((UEINTX & (1 << RXOUTI)) && hid_room() >= HID_ROOM_FOR_A_REQUEST) {
        receive();
        UENUM = USB_EP_IN;                   /* send the reply at once if the bank is free */
        if ((UEINTX & (1 << TXINI)) && hid_peek())
            transmit();
        UEIENX = hid_peek() ? 1 << TXINE : 0;
        UENUM = USB_EP_OUT;
    }
    UEIENX = hid_room() >= HID_ROOM_FOR_A_REQUEST ? 1 << RXOUTE : 0;
}

uint8_t usb_work_pending(void)
{
    uint8_t saved = UENUM, pending = 0;
    if (state == USB_WAIT_VBUS)
        return vbus();
    if (!vbus() || (UDINT & (1 << EORSTI)))
        return 1;
    UENUM = 0;
    pending |= UEINTX & (1 << RXSTPI);
    if (state == USB_CONFIGURED) {
        UENUM = USB_EP_IN;
        pending |= (UEINTX & (1 << TXINI)) && hid_peek();
        UENUM = USB_EP_OUT;
        pending |= (UEINTX & (1 << RXOUTI)) && hid_room() >= HID_ROOM_FOR_A_REQUEST;
    }
    UENUM = saved;
    return pending != 0;
}

/* The vectors only mask their sources: usb_poll does the work and unmasks them. */
ISR(USB_GEN_vect) { UDIEN = 0; }

ISR(USB_COM_vect)
{
    uint8_t saved = UENUM;
    UENUM = 0;
    UEIENX = 0;
    UENUM = USB_EP_IN;
    UEIENX = 0;
    UENUM = USB_EP_OUT;
    UEIENX = 0;
    UENUM = saved;
}
