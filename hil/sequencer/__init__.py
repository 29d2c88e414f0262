"""The ATmega32u4 boot sequencer: its raw HID protocol (`protocol`) and the driver (`driver`). `emulator` holds the
two devices the driver meets in emulation, both behind hidapi's `hid.device` interface: the Python model of the MCU
(`model`) and the sequencer's own firmware under simavr (`simavr`)."""
