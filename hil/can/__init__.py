"""The safety stop channel on CAN: CANopen Safety (EN 50325-5) SRDOs from the host to a safety I/O module.

`srdo` holds the frames (the codec and the consumer's checks), `params` the timing and COB-IDs with their
defaults, `signature` the safety configuration signature, `eds` the module's object dictionary file, `host` the
host's side on any python-can bus, `records` the log writer and decoder, `resource` the rig's `[can]` section.
`emulator` is the other end: the bus, the USB-CAN adapter, the safety I/O module and the network that wires them.
Nothing here is a certified safety controller: the suite tests the channel and the cell's reaction to it.
"""
