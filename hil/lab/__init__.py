"""The bench rigs as labgrid places: one rig is one place.

- `layout`: which TCP port serves which of a rig's devices on its bench host;
- `rfc2217`, `hidtcp`, `portlist`: the three transports a bench host serves them over (serial ports over RFC 2217,
  the sequencer's raw HID reports, the serial ports the host sees with their USB locations);
- `server`: `RigServer`, a rig's devices served on those transports (`hil lab serve`);
- `export`: the labgrid exporter configuration of a rig (`hil lab export`);
- `spec`: what `--rig` accepts for a place (`labgrid://HOST:PORT/PLACE`, `place:NAME`);
- `place`: acquiring a place through the coordinator and the rig description built from its resources.
"""
