/* The pin tables of board.h (in RAM: ready from main on, not in .init3). */
#include "board.h"

const struct pin board_enable[SEQ_CHANNELS] = {SEQ_PINS_ENABLE(PIN_ENTRY)};
const struct pin board_pgood[SEQ_CHANNELS] = {SEQ_PINS_POWER_GOOD(PIN_ENTRY)};
const struct pin board_dip_manual[SEQ_CHANNELS] = {SEQ_PINS_DIP_MANUAL(PIN_ENTRY)};
const struct pin board_dip_on[SEQ_CHANNELS] = {SEQ_PINS_DIP_ON(PIN_ENTRY)};
const struct pin board_led_status = SEQ_PIN_LED_STATUS(PIN_INIT);
const struct pin board_led_fault = SEQ_PIN_LED_FAULT(PIN_INIT);
