"""The boot sequencer in emulation: `model` (the MCU as a Python model), `simavr` (its own firmware under simavr),
`handle` (what a host's `hid.device` handle does over either) and `control` (the USB control requests both answer)."""
