"""The HID codec: round trips, and random or hostile reports raise nothing but ProtocolError."""

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hil.errors import ProtocolError
from hil.sequencer import protocol as p


@st.composite
def snapshots(draw):
    n = draw(st.integers(1, p.MAX_CHANNELS))
    mask = st.integers(0, (1 << n) - 1)
    dip_on = draw(mask)
    dip_off = draw(mask) & ~dip_on
    running = draw(st.booleans())
    return p.Snapshot(
        power_mask=draw(mask), drive_mask=draw(mask), dip_on_mask=dip_on, dip_off_mask=dip_off,
        pgood_mask=draw(mask), channels=n, sequence_running=running,
        sequence_next=draw(st.integers(0, n - 1)) if running else 0,
        faults=tuple(draw(st.lists(st.sampled_from(list(p.Fault)), min_size=n, max_size=n))),
        uptime_ms=draw(st.integers(0, 2**32 - 1)),
    )


versions = st.builds(
    p.Version, st.integers(0, 255), st.integers(0, 255), st.integers(0, 255), st.integers(0, 255),
    st.integers(1, p.MAX_CHANNELS), st.text(alphabet=st.characters(min_codepoint=0x21, max_codepoint=0x7E), max_size=8))


diagnostics = st.builds(p.Diagnostics, st.builds(p.ResetCause, st.integers(0, 0x1F)), st.integers(0, 0xFFFF),
                        st.integers(0, 255))


@st.composite
def replies(draw):
    command = draw(st.sampled_from(list(p.Command)))
    status = draw(st.sampled_from(list(p.Status)))
    seq = draw(st.integers(0, 255))
    if command is p.Command.GET_VERSION and status is p.Status.OK:
        return p.Reply(command, seq, status, version=draw(versions))
    if command is p.Command.GET_DIAGNOSTICS and status is p.Status.OK:
        return p.Reply(command, seq, status, snapshot=draw(snapshots()), diagnostics=draw(diagnostics))
    return p.Reply(command, seq, status, snapshot=draw(snapshots()))


@st.composite
def events(draw):
    s = draw(snapshots())
    channel = draw(st.one_of(st.none(), st.integers(0, s.channels - 1)))
    return p.Event(draw(st.integers(0, 255)), draw(st.sampled_from(list(p.EventKind))), channel, s)


@settings(max_examples=200)
@given(reply=replies())
def test_replies_round_trip(reply):
    report = p.encode_reply(reply)
    assert len(report) == p.REPORT_BYTES and report[0] == reply.command | 0x80
    assert p.decode_report(report) == reply


@settings(max_examples=200)
@given(event=events())
def test_events_round_trip(event):
    report = p.encode_event(event)
    assert len(report) == p.REPORT_BYTES and report[0] == p.EVENT_CODE
    assert p.decode_report(report) == event


@settings(max_examples=100)
@given(command=st.sampled_from(list(p.Command)), seq=st.integers(0, 255), data=st.data())
def test_requests_round_trip(command, seq, data):
    args = data.draw(st.binary(min_size=p.ARG_BYTES[command], max_size=p.ARG_BYTES[command]))
    report = p.encode_request(p.Request(command, seq, args))
    assert len(p.hid_write_buffer(report)) == 65 and p.hid_write_buffer(report)[0] == 0
    assert p.decode_request(report) == p.Request(command, seq, args)


@settings(max_examples=300)
@given(data=st.binary(max_size=80))
def test_random_reports_decode_or_raise_protocol_error(data):
    try:
        report = p.decode_report(data)
    except ProtocolError:
        return
    assert isinstance(report, (p.Reply, p.Event))
    again = p.encode_reply(report) if isinstance(report, p.Reply) else p.encode_event(report)
    assert p.decode_report(again) == report          # whatever decodes is self-consistent


@settings(max_examples=300)
@given(reply=replies(), flips=st.lists(st.tuples(st.integers(0, 63), st.integers(1, 255)), min_size=1, max_size=6))
def test_corrupted_replies_decode_or_raise_protocol_error(reply, flips):
    report = bytearray(p.encode_reply(reply))
    for i, x in flips:
        report[i] ^= x
    try:
        decoded = p.decode_report(bytes(report))
    except ProtocolError:
        return
    if isinstance(decoded, p.Reply) and decoded.snapshot is not None:
        s = decoded.snapshot
        assert s.power_mask < 1 << s.channels and not s.dip_on_mask & s.dip_off_mask


@settings(max_examples=200)
@given(data=st.binary(max_size=80))
def test_random_requests_decode_or_raise_protocol_error(data):
    try:
        request = p.decode_request(data)
    except ProtocolError:
        assert len(data) != p.REPORT_BYTES or data[0] not in set(p.Command)
        return
    assert len(request.args) == p.ARG_BYTES[request.command]


def test_short_and_long_reports_are_refused_with_the_length():
    with pytest.raises(ProtocolError, match="report of 63 bytes, expected 64"):
        p.decode_report(bytes(63))
    with pytest.raises(ProtocolError, match="request of 65 bytes"):
        p.decode_request(bytes([1, 1]) + bytes(63))


def test_a_snapshot_names_channels_that_do_not_exist_is_refused():
    s = p.Snapshot(0b1000000, 0, 0, 0, 0, channels=6, faults=(p.Fault.NONE,) * 6)
    with pytest.raises(ProtocolError, match="power mask 0x40 names channels beyond 6"):
        p.decode_report(p.encode_reply(p.Reply(p.Command.GET_STATUS, 1, p.Status.OK, snapshot=s)))


def test_event_code_is_not_any_reply_code():
    assert not p.EVENT_CODE & p.REPLY_FLAG
    assert all(c < 0x80 for c in p.Command)


def test_sequence_args_pack_mask_and_dwell_little_endian():
    assert p.sequence_args(0b111111, 500) == bytes([0x3F, 0xF4, 0x01])
    with pytest.raises(ValueError):
        p.sequence_args(1, 70000)
