"""The IWR6843AOP firmware emulator: each module a CLI pty and a data pty behind the same transport as the bench.

`module.RadarEmulator` is one module; `host.LocalModules` and `host.ModuleProcess` are the `ModuleHost`s the emulated
boot sequencer powers. The pieces: `uart` (raw ptys, wire-rate pacing), `cliport` (banner, echo, prompt, replies
from the firmware model), `dataport` (the frame schedule and TLVs, points from `hil.scenes`), `faults`,
`framelog` (when each frame's last byte left), `replay` (a recording played back on the data port).
"""
