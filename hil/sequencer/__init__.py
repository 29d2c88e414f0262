"""The ATmega32u4 boot sequencer: its raw HID protocol, the driver, the emulated MCU (the Python model), and its own
firmware under simavr behind the same hid.device interface (`firmware`)."""
