"""The composition of emulated devices: `rig.EmulatedRig` wires the radar modules, the boot sequencer, the USB tree
and the serial-port provider as the board wires them, and hands the drivers what a bench hands them."""
