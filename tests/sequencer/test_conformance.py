"""The Python model held to the firmware: the same random steps (requests, hostile reports, DIP switches,
over-current) give the same reports, byte for byte but for the uptime and the git id, and the same pin timeline.

Each step is followed by a settle (the model: until no timer is pending; the firmware: 205 ms of simulated time),
and the rails rise faster than a sequence's dwell, so what is compared is each side's settled answer and the
order of its events, never a race between two clocks. Timing itself is the firmware
tests' business (tests/sequencer/test_firmware.py), in simulated cycles.
"""

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hil.sequencer import firmware
from hil.sequencer import protocol as p
from hil.sequencer.emulator import SequencerEmulator

pytestmark = pytest.mark.skipif(firmware.unavailable() is not None, reason=str(firmware.unavailable()))

CHANNELS = 6
PGOOD_S = 0.002        # rail rise time on both sides: shorter than a dwell, so their events never race
SETTLE_MS = 7 * 25 + 30

def long_sequence(report: bytes) -> bool:
    """A well-formed SEQUENCE whose dwell outlasts the settle: the comparison would catch it mid-way."""
    return len(report) == 64 and report[0] == p.Command.SEQUENCE and int.from_bytes(report[3:5], "little") > 25


commands = st.one_of(
    st.builds(lambda c, k: (c, p.channel_args(k)), st.sampled_from([p.Command.POWER_ON, p.Command.POWER_OFF]),
              st.integers(0, 7)),
    st.builds(lambda m: (p.Command.SET_MASK, p.mask_args(m)), st.integers(0, 0x7F)),
    st.builds(lambda m, d: (p.Command.SEQUENCE, p.sequence_args(m, d)), st.integers(0, 0x7F),
              st.one_of(st.just(0), st.integers(15, 25))),
    st.sampled_from([(p.Command.GET_STATUS, b""), (p.Command.GET_VERSION, b""), (p.Command.GET_DIAGNOSTICS, b"")]),
)
steps = st.one_of(
    st.tuples(st.just("request"), commands),
    st.tuples(st.just("raw"), st.one_of(
        st.binary(max_size=64),
        st.builds(lambda c, b: (bytes([c]) + b).ljust(64, b"\0"), st.integers(0, 255), st.binary(max_size=4)),
    ).filter(lambda r: not long_sequence(r))),
    st.tuples(st.just("dip"), st.tuples(st.integers(0, CHANNELS - 1), st.sampled_from([True, False, None]))),
    st.tuples(st.just("over_current"), st.integers(0, CHANNELS - 1)),
)


def normalise(report: bytes) -> bytes:
    """The report without what legitimately differs: the uptime, and GET_VERSION's git id."""
    r = bytearray(report)
    if r[0] == p.EVENT_CODE:
        r[4 + 16:4 + 20] = bytes(4)
    elif r[0] == p.Command.GET_VERSION | p.REPLY_FLAG and r[2] == p.Status.OK:
        r[8:16] = bytes(8)
    elif r[0] & p.REPLY_FLAG:
        r[3 + 16:3 + 20] = bytes(4)
    return bytes(r)


class Side:
    """One sequencer (model or firmware), one open handle, and what it reported."""

    def __init__(self, mcu):
        self.mcu = mcu
        self.dev = mcu.device()
        self.dev.open_path(mcu.path)
        self.dev.set_nonblocking(1)
        self.dip = [None] * CHANNELS

    def step(self, kind, arg, seq):
        if kind == "request":
            command, args = arg
            self.dev.write(b"\0" + p.encode_request(p.Request(command, seq, args)))
        elif kind == "raw":
            self.dev.write(b"\0" + arg)
        elif kind == "dip":
            self.mcu.set_dip(*arg)
        elif kind == "over_current":
            self.mcu.inject("over_current", channel=arg)
        if isinstance(self.mcu, SequencerEmulator):
            assert self.mcu.wait_quiet()
        else:
            self.mcu.advance(SETTLE_MS)
        out = []                                # settled: every report is in the handle's queue already
        while data := self.dev.read(64):
            out.append(normalise(bytes(data)))
        return out

    def timeline(self):
        return [(k, on) for _, k, on in self.mcu.log]


@settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(script=st.lists(steps, min_size=1, max_size=8))
def test_the_model_answers_as_the_firmware_does(script):
    model = SequencerEmulator(CHANNELS, path=firmware.DEFAULT_PATH, reply_delay_s=0.0, pgood_delay_s=PGOOD_S)
    chip = firmware.FirmwareSequencer(CHANNELS, speed=0, pgood_delay_s=PGOOD_S)
    try:
        sides = Side(model), Side(chip)
        dips = [None] * CHANNELS
        for seq, (kind, arg) in enumerate(script, start=1):
            if kind == "dip":                       # a real switch only reports a change
                if dips[arg[0]] == arg[1]:
                    continue
                dips[arg[0]] = arg[1]
            got_model, got_chip = (s.step(kind, arg, seq) for s in sides)
            assert [r.hex() for r in got_model] == [r.hex() for r in got_chip], (
                f"step {seq} {kind} {arg!r}: model and firmware differ")
        assert sides[0].timeline() == sides[1].timeline()
    finally:
        model.close()
        chip.close()
