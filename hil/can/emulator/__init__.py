"""The emulated CAN side of a cell, behind python-can's interfaces: `bus` (the wire, arbitration, error frames),
`slcan` (a USB-CAN adapter on a pty), `module` (the CANopen Safety I/O module), `faults` (IEC 61784-3's
communication errors and the cell's own) and `network` (the four wired together, with a recorder)."""
