# The boot sequencer's firmware (avr-gcc) and its simulation harness (libsimavr).
#
#   make                 build/sequencer.elf, .hex, .eep and build/harness; prints the flash and RAM figures
#   make flash           write .hex and .eep to a board in its factory DFU bootloader (dfu-programmer)
#   make flash SERIAL=RING-SEQ-0002   ... with that unit's USB serial number in EEPROM
#   make fuses           brown-out at 4.3 V, with an ISP programmer (avrdude): DFU cannot write fuses
#
# PYTHON runs the header generator (it imports the suite's protocol, descriptor model and board file).
PYTHON  ?= python3
BOARD   ?=
SERIAL  ?=
MCU     := atmega32u4
F_CPU   := 16000000UL
B       := build
GEN     := $(B)/gen
ROOT    := ../..

CC      := avr-gcc
OBJCOPY := avr-objcopy
SIZE    := avr-size
CFLAGS  := -mmcu=$(MCU) -DF_CPU=$(F_CPU) -Os -std=gnu99 -Wall -Wextra -Werror -ffunction-sections \
           -fdata-sections -I$(GEN) -Isrc $(if $(SERIAL),-DSEQ_SERIAL='"$(SERIAL)"')
LDFLAGS := -mmcu=$(MCU) -Wl,--gc-sections

# libsimavr-dev ships a pkg-config file; without pkg-config, Debian's paths
SIMAVR_CFLAGS := $(shell pkg-config --cflags simavr 2>/dev/null || echo -I/usr/include/simavr)
SIMAVR_LIBS   := $(shell pkg-config --libs simavr 2>/dev/null || echo -lsimavr)

SRCS    := $(wildcard src/*.c)
OBJS    := $(SRCS:src/%.c=$(B)/obj/%.o)
HEADERS := $(GEN)/protocol.h $(GEN)/pins.h $(GEN)/descriptors.h $(GEN)/version.h
GEN_DEPS := gen_headers.py $(ROOT)/hil/sequencer/protocol.py $(ROOT)/hil/sequencer/emulator/model.py \
            $(ROOT)/hil/usb/emulator/devices.py $(ROOT)/hil/board.py $(or $(BOARD),$(ROOT)/hil/boards/ring6.toml)

.PHONY: all flash fuses clean size
all: $(B)/sequencer.hex $(B)/sequencer.eep $(B)/harness size

# The generator rewrites a header only when its text changes; the stamp runs it when one of its sources did.
$(B)/gen.stamp: $(GEN_DEPS)
	@mkdir -p $(GEN)
	$(PYTHON) gen_headers.py $(GEN) $(BOARD)
	@touch $@
$(HEADERS): $(B)/gen.stamp

$(B)/obj/%.o: src/%.c $(HEADERS) $(wildcard src/*.h) Makefile
	@mkdir -p $(B)/obj
	$(CC) $(CFLAGS) -c -o $@ $<

$(B)/sequencer.elf: $(OBJS)
	$(CC) $(LDFLAGS) -o $@ $^

$(B)/sequencer.hex: $(B)/sequencer.elf
	$(OBJCOPY) -O ihex -R .eeprom $< $@

$(B)/sequencer.eep: $(B)/sequencer.elf
	$(OBJCOPY) -O ihex -j .eeprom --change-section-lma .eeprom=0 $< $@

size: $(B)/sequencer.elf
	@$(SIZE) --format=avr --mcu=$(MCU) $< | grep -E 'Program|Data|EEPROM'

$(B)/harness: harness/harness.c $(GEN)/pins.h Makefile
	cc -O2 -std=gnu11 -Wall -Wextra -Werror -I$(GEN) $(SIMAVR_CFLAGS) -o $@ $< $(SIMAVR_LIBS) -lelf -lpthread

flash: $(B)/sequencer.hex $(B)/sequencer.eep
	dfu-programmer $(MCU) erase
	dfu-programmer $(MCU) flash $(B)/sequencer.hex
	dfu-programmer $(MCU) flash --eeprom $(B)/sequencer.eep
	dfu-programmer $(MCU) launch

fuses:
	avrdude -p m32u4 -c usbasp -U efuse:w:0xF8:m

clean:
	rm -rf $(B)
