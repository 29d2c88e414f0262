"""The ring's USB side: the XR22417 hub and its port power (`hub`), serial-port discovery (`discovery`); the
emulated pyusb tree and its devices' descriptors are in `emulator`."""
