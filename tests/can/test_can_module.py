"""The emulated safety module as CiA 301 asks, seen by `canopen` as an independent master over python-can's slcan
backend: one boot-up per start or reset, and no SDO answer while STOPPED.

Every wait is on a frame or a state, never on the clock: the module handles its frames in order, so an answer it
should not give would arrive before the answer to a later request.
"""

from __future__ import annotations

import threading

import can
import canopen
import pytest
from can_cell import SDO_TIMEOUT_S, TEST_PARAMS
from canopen.sdo.exceptions import SdoCommunicationError

from hil.can.eds import DEFAULT_EDS
from hil.can.emulator.bus import EmulatedBus
from hil.can.emulator.module import SafetyModule
from hil.can.emulator.slcan import SlcanAdapter

NODE = TEST_PARAMS.module_node_id
BOOT_UP, STOPPED, PRE_OPERATIONAL = 0x00, 0x04, 0x7F
WAIT_S = 10.0            # how long a frame that must come may take on a loaded machine


class Heard:
    """The frames of one COB-ID a master receives, in order, to wait on."""

    def __init__(self) -> None:
        self.frames: list[bytes] = []
        self._cond = threading.Condition()

    def __call__(self, can_id: int, data: bytearray, timestamp: float) -> None:
        with self._cond:
            self.frames.append(bytes(data))
            self._cond.notify_all()

    def mark(self) -> int:
        with self._cond:
            return len(self.frames)

    def wait(self, predicate, what: str) -> list[bytes]:
        """The frames heard so far once `predicate(frames)` holds."""
        with self._cond:
            if not self._cond.wait_for(lambda: predicate(self.frames), WAIT_S):
                raise AssertionError(f"waited {WAIT_S} s for {what}; heard {[f.hex() for f in self.frames]}")
            return list(self.frames)


def _states_until_pre_operational_after_boot(frames: list[bytes]) -> list[int] | None:
    """The heartbeat states up to the first PRE-OPERATIONAL that follows a boot-up, or None before it came."""
    states = [f[0] for f in frames if f]
    if BOOT_UP not in states:
        return None
    after = states.index(BOOT_UP)
    if PRE_OPERATIONAL not in states[after:]:
        return None
    return states[:after + states[after:].index(PRE_OPERATIONAL) + 1]


@pytest.fixture
def world():
    """(bus, watch, module, adapter): `watch` is attached before the module, so it hears the module's boot."""
    bus = EmulatedBus(TEST_PARAMS.bitrate)
    watch = bus.attach("watch")
    module = SafetyModule(bus.attach("module"), TEST_PARAMS)
    adapter = SlcanAdapter(bus)
    yield bus, watch, module, adapter
    adapter.close()
    module.close()
    watch.shutdown()
    bus.close()


@pytest.fixture
def master(world):
    """(network, node, heartbeats, sdo_answers): canopen as the master on the emulated adapter, with the EDS."""
    _, _, _, adapter = world
    network = canopen.Network(can.Bus(interface="slcan", channel=adapter.path, bitrate=TEST_PARAMS.bitrate,
                                      sleep_after_open=0))
    network.connect()
    node = network.add_node(NODE, str(DEFAULT_EDS))
    node.sdo.RESPONSE_TIMEOUT = SDO_TIMEOUT_S
    heartbeats, sdo_answers = Heard(), Heard()
    network.subscribe(0x700 + NODE, heartbeats)
    network.subscribe(0x580 + NODE, sdo_answers)
    heartbeats.wait(lambda f: any(x[:1] == bytes((PRE_OPERATIONAL,)) for x in f), "the module's heartbeat")
    yield network, node, heartbeats, sdo_answers
    network.disconnect()


def test_the_module_sends_one_boot_up_when_it_starts(world):
    _, watch, _, _ = world
    states: list[int] = []
    while PRE_OPERATIONAL not in states:
        msg = watch.recv(WAIT_S)
        assert msg is not None, f"no PRE-OPERATIONAL heartbeat within {WAIT_S} s; heard {states}"
        if msg.arbitration_id == 0x700 + NODE:
            states.append(msg.data[0])
    assert states == [BOOT_UP, PRE_OPERATIONAL]


@pytest.mark.parametrize("command", [0x81, 0x82], ids=["reset node", "reset communication"])
def test_an_nmt_reset_gives_one_boot_up(master, command):
    network, node, heartbeats, _ = master
    since = heartbeats.mark()
    node.nmt.send_command(command)
    frames = heartbeats.wait(lambda f: _states_until_pre_operational_after_boot(f[since:]) is not None,
                             "a boot-up and PRE-OPERATIONAL after the reset")
    states = _states_until_pre_operational_after_boot(frames[since:])
    assert states is not None and states.count(BOOT_UP) == 1, f"heartbeat states after the reset: {states}"
    assert node.sdo[0x1018][1].raw == 0x00000E55          # SDO served again in PRE-OPERATIONAL


def test_a_module_reset_gives_one_boot_up(world, master):
    _, _, module, _ = world
    _, _, heartbeats, _ = master
    since = heartbeats.mark()
    module.power_cycle()
    frames = heartbeats.wait(lambda f: _states_until_pre_operational_after_boot(f[since:]) is not None,
                             "a boot-up and PRE-OPERATIONAL after the module reset")
    assert _states_until_pre_operational_after_boot(frames[since:]).count(BOOT_UP) == 1


def _answers_for(frames: list[bytes], index: int, sub: int) -> list[bytes]:
    return [f for f in frames if f[1:4] == index.to_bytes(2, "little") + bytes((sub,))]


def test_a_stopped_module_answers_nmt_and_heartbeat_but_no_sdo(master):
    network, node, heartbeats, sdo_answers = master
    assert node.sdo[0x1018][1].raw == 0x00000E55
    since = heartbeats.mark()
    node.nmt.state = "STOPPED"
    heartbeats.wait(lambda f: any(x[:1] == bytes((STOPPED,)) for x in f[since:]), "a STOPPED heartbeat")
    node.sdo.RESPONSE_TIMEOUT = 0.5
    node.sdo.MAX_RETRIES = 1                               # one request, no retry
    with pytest.raises(SdoCommunicationError):
        node.sdo.upload(0x1018, 2)
    since = heartbeats.mark()
    node.nmt.state = "PRE-OPERATIONAL"
    heartbeats.wait(lambda f: any(x[:1] == bytes((PRE_OPERATIONAL,)) for x in f[since:]),
                    "a PRE-OPERATIONAL heartbeat")
    node.sdo.RESPONSE_TIMEOUT = SDO_TIMEOUT_S
    assert node.sdo[0x1018][3].raw == 0x00010000
    # the module handles frames in order: an answer to the request made while STOPPED comes before this one's
    heard = sdo_answers.wait(lambda f: bool(_answers_for(f, 0x1018, 3)), "the answer in PRE-OPERATIONAL")
    assert _answers_for(heard, 0x1018, 2) == [], f"SDO answers: {[a.hex() for a in heard]}"
