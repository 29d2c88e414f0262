"""The Python model held to the firmware: the same random steps (requests, hostile reports, DIP switches,
over-current, control requests: USB 2.0 chapter 9 and the HID class's) give the same reports and the same answers
on the control pipe, byte for byte but for the uptime and the git id, and the same pin timeline.

Each step is followed by a settle (the model: until no timer is pending; the firmware: 205 ms of simulated time),
and the rails rise faster than a sequence's dwell, so what is compared is each side's settled answer and the
order of its events, never a race between two clocks. Timing itself is the firmware
tests' business (tests/sequencer/test_firmware.py), in simulated cycles.

The random steps never halt the IN endpoint: reports then wait in the firmware's queue of 24, which the model does
not bound, and a few steps would fill it. A fixed script halts it with a couple of reports waiting.
"""

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hil.sequencer import protocol as p
from hil.sequencer.emulator import control as c
from hil.sequencer.emulator import simavr as firmware
from hil.sequencer.emulator.model import SequencerEmulator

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
ENDPOINT_INDICES = [0x00, 0x80, 0x81, 0x01, 0x02, 0x82, 0x03, 0x83]
out_report = st.one_of(
    st.builds(lambda cmd, seq: p.encode_request(p.Request(cmd[0], seq, cmd[1])), commands, st.integers(0, 255)),
    st.binary(max_size=4), st.just(bytes(65)),
).filter(lambda r: not long_sequence(r))
controls = st.one_of(
    st.builds(lambda rt, index, n: (rt, c.GET_STATUS, 0, index, n), st.sampled_from([0x80, 0x81, 0x82, 0x83]),
              st.sampled_from(ENDPOINT_INDICES), st.sampled_from([2, 1, 8])),
    st.builds(lambda rt, req, feature, index: (rt, req, feature, index, b""), st.sampled_from([0x00, 0x01, 0x02]),
              st.sampled_from([c.CLEAR_FEATURE, c.SET_FEATURE]), st.sampled_from([c.ENDPOINT_HALT, 1, 2]),
              st.sampled_from(ENDPOINT_INDICES)).filter(
        lambda r: r[:4] != (c.TO_ENDPOINT, c.SET_FEATURE, c.ENDPOINT_HALT, c.EP_IN)),
    st.builds(lambda value, index, n: (c.CLASS_IN, c.HID_GET_REPORT, value, index, n),
              st.sampled_from([0x0100, 0x0101, 0x0200, 0x0300]), st.sampled_from([0, 1]), st.sampled_from([64, 3])),
    st.builds(lambda value, index, data: (c.CLASS_OUT, c.HID_SET_REPORT, value, index, data),
              st.sampled_from([0x0200, 0x0200, 0x0300, 0x0100]), st.sampled_from([0, 0, 1]), out_report),
    st.sampled_from([(0x80, c.GET_CONFIGURATION, 0, 0, 1), (0x81, c.GET_INTERFACE, 0, 0, 1),
                     (0x81, c.GET_INTERFACE, 0, 1, 1), (0x00, c.SET_CONFIGURATION, 1, 0, b""),
                     (0x00, c.SET_CONFIGURATION, 2, 0, b""), (0x01, c.SET_INTERFACE, 0, 0, b""),
                     (c.CLASS_OUT, c.HID_SET_IDLE, 0, 0, b""), (c.CLASS_OUT, c.HID_SET_PROTOCOL, 1, 0, b""),
                     (c.CLASS_IN, c.HID_GET_IDLE, 0, 0, 1), (0x40, 1, 0, 0, b""), (0xC0, 1, 0, 0, 4),
                     (0x82, 12, 0, 0x81, 2)]),
)
steps = st.one_of(
    st.tuples(st.just("request"), commands),
    st.tuples(st.just("control"), controls),
    st.tuples(st.just("input_report"), st.sampled_from([65, 8])),
    st.tuples(st.just("raw"), st.one_of(
        st.binary(max_size=64),
        st.builds(lambda code, b: (bytes([code]) + b).ljust(64, b"\0"), st.integers(0, 255), st.binary(max_size=4)),
    ).filter(lambda r: not long_sequence(r))),
    st.tuples(st.just("dip"), st.tuples(st.integers(0, CHANNELS - 1), st.sampled_from([True, False, None]))),
    st.tuples(st.just("over_current"), st.integers(0, CHANNELS - 1)),
)


def normalise(report: bytes) -> bytes:
    """The report (or the part of it a short GET_REPORT returned) without what legitimately differs: the uptime,
    and GET_VERSION's git id."""
    r = bytearray(report)

    def zero(start: int, end: int) -> None:
        r[start:end] = bytes(len(r[start:end]))

    if not r:
        return b""
    if r[0] == p.EVENT_CODE:
        zero(4 + 16, 4 + 20)
    elif r[0] == p.Command.GET_VERSION | p.REPLY_FLAG and len(r) > 2 and r[2] == p.Status.OK:
        zero(8, 16)
    elif r[0] & p.REPLY_FLAG:
        zero(3 + 16, 3 + 20)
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
        out = []
        if kind == "request":
            command, args = arg
            out.append(("written", self.dev.write(b"\0" + p.encode_request(p.Request(command, seq, args)))))
        elif kind == "raw":
            out.append(("written", self.dev.write(b"\0" + arg)))
        elif kind == "control":
            try:
                out.append(("control", normalise(self.mcu.control(*arg)).hex()))
            except c.ControlStall:
                out.append(("control", "STALL"))
        elif kind == "input_report":
            out.append(("input report", normalise(bytes(self.dev.get_input_report(0, arg))[1:]).hex()))
        elif kind == "dip":
            self.mcu.set_dip(*arg)
        elif kind == "over_current":
            self.mcu.inject("over_current", channel=arg)
        if isinstance(self.mcu, SequencerEmulator):
            assert self.mcu.wait_quiet()
        else:
            self.mcu.advance(SETTLE_MS)
        while data := self.dev.read(64):        # settled: every report is in the handle's queue already
            out.append(("report", normalise(bytes(data)).hex()))
        return out

    def timeline(self):
        return [(k, on) for _, k, on in self.mcu.log]


def sides():
    model = SequencerEmulator(CHANNELS, path=firmware.DEFAULT_PATH, reply_delay_s=0.0, pgood_delay_s=PGOOD_S)
    chip = firmware.FirmwareSequencer(CHANNELS, speed=0, pgood_delay_s=PGOOD_S)
    return model, chip


def play(script):
    """Run `script` on both sides, comparing after every step; returns what the firmware answered."""
    model, chip = sides()
    try:
        both = Side(model), Side(chip)
        dips = [None] * CHANNELS
        answers = []
        for seq, (kind, arg) in enumerate(script, start=1):
            if kind == "dip":                       # a real switch only reports a change
                if dips[arg[0]] == arg[1]:
                    continue
                dips[arg[0]] = arg[1]
            got_model, got_chip = (s.step(kind, arg, seq) for s in both)
            assert got_model == got_chip, f"step {seq} {kind} {arg!r}: model and firmware differ"
            answers.append(got_chip)
        assert both[0].timeline() == both[1].timeline()
        return answers
    finally:
        model.close()
        chip.close()


@settings(max_examples=10, suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(script=st.lists(steps, min_size=1, max_size=8))
def test_the_model_answers_as_the_firmware_does(script):
    play(script)


def replies(answer):
    """The replies among the reports a step saw (events left out), as hex."""
    return [r[:6] for k, r in answer if k == "report" and int(r[:2], 16) & p.REPLY_FLAG]


def halt(ep, on=True):
    return ("control", (c.TO_ENDPOINT, c.SET_FEATURE if on else c.CLEAR_FEATURE, c.ENDPOINT_HALT, ep, b""))


def endpoint_status(ep):
    return ("control", (0x82, c.GET_STATUS, 0, ep, 2))


def test_both_halt_and_clear_the_interrupt_endpoints_as_chapter_9_says():
    """USB 2.0 9.4.1, 9.4.5, 9.4.9: SET_FEATURE(ENDPOINT_HALT) stalls the endpoint, GET_STATUS shows it in bit 0,
    CLEAR_FEATURE ends it; meanwhile a halted OUT endpoint takes no report and a halted IN one sends none."""
    status = (p.Command.GET_STATUS, b"")
    answers = play([
        endpoint_status(c.EP_OUT), halt(c.EP_OUT), endpoint_status(c.EP_OUT), ("request", status),
        halt(c.EP_OUT, False), endpoint_status(c.EP_OUT), ("request", status),
        halt(c.EP_IN), endpoint_status(c.EP_IN), ("request", status), ("request", (p.Command.SET_MASK, b"\x01")),
        halt(c.EP_IN, False), endpoint_status(c.EP_IN),
    ])
    ok, halted = ("control", "0000"), ("control", "0100")
    assert answers[0] == [ok] and answers[2] == [halted] and answers[5] == [ok]
    assert answers[1] == [("control", "")]
    assert answers[3] == [("written", -1)]                                    # the OUT endpoint STALLs the report
    assert answers[6][0] == ("written", 65) and [k for k, _ in answers[6]] == ["written", "report"]
    assert answers[8] == [halted] and answers[12] == [ok]
    assert [k for k, _ in answers[9]] == ["written"] and [k for k, _ in answers[10]] == ["written"]   # held
    assert [r[:4] for r in replies(answers[11])] == ["900a", "830b"]          # held, then sent in order


def test_both_answer_get_report_with_the_state_now_and_take_set_report_as_an_out_report():
    """HID 1.11 7.2.1, 7.2.2: GET_REPORT(Input) is hidapi's get_input_report; SET_REPORT(Output) on the control
    pipe is a request whose reply comes on the IN endpoint, as for one written to the OUT endpoint."""
    on = p.encode_request(p.Request(p.Command.SET_MASK, 7, p.mask_args(0b10)))
    answers = play([
        ("input_report", 65),
        ("control", (c.CLASS_OUT, c.HID_SET_REPORT, c.REPORT_OUTPUT << 8, c.INTERFACE, on)),
        ("input_report", 65), ("raw", on),
        ("control", (c.CLASS_OUT, c.HID_SET_REPORT, c.REPORT_OUTPUT << 8, c.INTERFACE, bytes([0x10, 9, 0]))),
    ])
    first = p.decode_report(bytes.fromhex(answers[0][0][1]))
    assert (first.command, first.seq, first.status) == (p.Command.GET_STATUS, p.INPUT_REPORT_SEQ, p.Status.OK)
    assert len(answers[0]) == 1                                  # GET_REPORT queued nothing on the IN endpoint
    assert p.decode_report(bytes.fromhex(answers[2][0][1])).snapshot.power_mask == 0b10
    assert replies(answers[1]) == replies(answers[3]) == ["830700"]          # SET_MASK's reply: seq 7, OK
    assert [k for k, _ in answers[1]].count("report") == 3                    # and the switch's two events
    assert replies(answers[4]) == ["900902"]                                  # a short one: BAD_LENGTH
