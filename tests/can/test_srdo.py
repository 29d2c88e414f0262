"""The SRDO codec and the consumer's checks: every communication error gives its fault, hostile frames never raise."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hil.can.params import ChannelParams, srdo_cob_ids
from hil.can.signature import crc16_ccitt, expected_signatures
from hil.can.srdo import (
    Demand,
    DemandChecker,
    Fault,
    PairChecker,
    State,
    Status,
    decode_demand,
    invert,
    outputs_for,
    pair,
)
from hil.errors import ConfigurationError

P = ChannelParams()


def demand_pair(counter: int, state: State = State.RUN, dest: int = P.module_node_id, src: int = P.host_address,
                reset: bool = False):
    return pair(P.demand_cob_ids, Demand(state, counter, dest, src, reset).payload())


def feed_pair(checker: DemandChecker, frames, t: float):
    (c1, d1), (c2, d2) = frames
    assert checker.feed(c1, d1, t) is None
    return checker.feed(c2, d2, t + 0.0003)


def fresh() -> DemandChecker:
    c = DemandChecker(P)
    c.restart(0.0)
    return c


def test_a_valid_stream_is_accepted_and_counts_on():
    c = fresh()
    for k in range(300):
        got = feed_pair(c, demand_pair(k & 0xFF), k * 0.02)
        assert isinstance(got, Demand) and got.counter == k & 0xFF


def test_the_state_codes_are_four_bits_apart_and_stop_drops_every_output():
    codes = [int(s) for s in State]
    assert all(bin(a ^ b).count("1") >= 4 for a in codes for b in codes if a != b)
    assert outputs_for(State.STOP) == 0 and outputs_for(State.RUN) == 0xF and outputs_for(State.REDUCED) == 0x3


@pytest.mark.parametrize("byte", range(5))
@pytest.mark.parametrize("bit", range(8))
def test_every_single_bit_flip_of_either_frame_is_caught(byte, bit):
    for which in (0, 1):
        c = fresh()
        feed_pair(c, demand_pair(0), 0.0)
        frames = list(demand_pair(1))
        cob, data = frames[which]
        bad = bytearray(data)
        bad[byte] ^= 1 << bit
        frames[which] = (cob, bytes(bad))
        assert feed_pair(c, frames, 0.02) == Fault.INVERSION


def test_repetition_sequence_address_source_and_state_faults():
    c = fresh()
    feed_pair(c, demand_pair(7), 0.0)
    assert feed_pair(c, demand_pair(7), 0.02) == Fault.REPETITION
    assert feed_pair(c, demand_pair(9), 0.04) == Fault.SEQUENCE
    assert feed_pair(c, demand_pair(10, dest=P.module_node_id + 1), 0.06) == Fault.ADDRESS
    assert feed_pair(c, demand_pair(10, src=P.host_address + 1), 0.08) == Fault.SOURCE
    (c1, _), (c2, _) = pair(P.demand_cob_ids, bytes((0x77, 10, P.module_node_id, P.host_address, 0)))
    assert c.feed(c1, bytes((0x77, 10, P.module_node_id, P.host_address, 0)), 0.1) is None
    assert c.feed(c2, invert(bytes((0x77, 10, P.module_node_id, P.host_address, 0))), 0.1) == Fault.STATE


def test_pair_order_length_and_srvt():
    c = fresh()
    (c1, d1), (c2, d2) = demand_pair(0)
    assert c.feed(c2, d2, 0.0) == Fault.PAIR                  # inverted frame with no normal one
    assert c.feed(c1, d1, 0.0) is None
    assert c.feed(c1, d1, 0.001) == Fault.PAIR                # two normal frames
    assert c.feed(c2, d2, 0.001 + P.srvt_ms / 1000 + 0.001) == Fault.SRVT
    assert c.feed(c1, d1[:4], 0.1) == Fault.LENGTH


def test_sct_expires_once_per_sct_without_a_valid_pair():
    c = fresh()
    feed_pair(c, demand_pair(0), 0.0)
    sct = P.sct_ms / 1000
    assert c.expired(sct * 0.9) is None
    assert c.expired(sct + 0.001) == Fault.SCT
    assert c.expired(sct + 0.002) is None
    assert c.expired(2 * sct + 0.01) == Fault.SCT


def test_srvt_expires_for_a_half_pair():
    c = fresh()
    (c1, d1), _ = demand_pair(0)
    c.feed(c1, d1, 0.0)
    assert c.expired(P.srvt_ms / 1000 + 0.001) == Fault.SRVT


def test_params_refuse_what_the_reference_rules_out():
    assert srdo_cob_ids(1) == (0x101, 0x102) and srdo_cob_ids(64) == (0x17F, 0x180)
    with pytest.raises(ConfigurationError, match="odd id"):
        ChannelParams(demand_cob_ids=(0x102, 0x103))
    with pytest.raises(ConfigurationError, match="0x101-0x180"):
        ChannelParams(demand_cob_ids=(0x181, 0x182))
    with pytest.raises(ConfigurationError, match="less than sct_ms"):
        ChannelParams(refresh_ms=50, sct_ms=50)
    with pytest.raises(ConfigurationError, match="distinct"):
        ChannelParams(status_cob_ids=P.demand_cob_ids)


def test_signature_is_crc16_ccitt_and_changes_with_any_parameter():
    assert crc16_ccitt(b"123456789") == 0x31C3          # CRC-16/XMODEM check value
    base = expected_signatures(P)
    assert expected_signatures(ChannelParams(sct_ms=60)) [0] != base[0]
    assert expected_signatures(ChannelParams(status_refresh_ms=25))[1] != base[1]


frames = st.tuples(st.sampled_from([0x000, 0x001, 0x101, 0x102, 0x103, 0x104, 0x7FF]),
                   st.binary(max_size=8), st.floats(0, 10, allow_nan=False))


@settings(max_examples=100)
@given(st.lists(frames, max_size=30))
def test_hostile_frames_never_raise(stream):
    c = fresh()
    status = PairChecker(P.status_cob_ids, 7, 0.01)
    t = 0.0
    for cob, data, dt in stream:
        t += dt / 100
        got = c.feed(cob, data, t)
        assert got is None or isinstance(got, (Demand, Fault))
        assert c.expired(t) in (None, Fault.SCT, Fault.SRVT)
        s = status.feed(cob, data, t)
        if isinstance(s, bytes):
            Status.from_payload(s)
        decode_demand(data)
        Status.from_payload(data)


@settings(max_examples=200)
@given(st.binary(min_size=5, max_size=5), st.binary(min_size=5, max_size=5))
def test_a_pair_is_accepted_only_when_the_second_frame_is_the_inverse(normal, second):
    c = fresh()
    c.feed(P.demand_cob_ids[0], normal, 0.0)
    got = c.feed(P.demand_cob_ids[1], second, 0.0001)
    if second != invert(normal):
        assert got == Fault.INVERSION
    else:
        assert got != Fault.INVERSION
