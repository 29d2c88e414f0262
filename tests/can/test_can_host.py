"""python-can's own slcan backend against the emulated adapter, and the bring-up errors: one clear line each."""

from __future__ import annotations

import dataclasses
import os
import time

import can
import pytest
import serial
from can_cell import REALTIME, SDO_TIMEOUT_S, started_as_emulator

from fixtures.waits import wait_for
from hil.can.eds import DEFAULT_EDS, load_module_od
from hil.can.emulator.bus import EmulatedBus
from hil.can.emulator.module import SafetyModule
from hil.can.emulator.network import CanNetwork
from hil.can.emulator.slcan import SlcanAdapter, wait_closed
from hil.can.host import SafetyChannel, _BusErrors, open_bus
from hil.can.resource import CanResource
from hil.can.srdo import State
from hil.errors import BringUpError, InputError
from hil.rig import DEFAULT_RIG, parse_rig
from hil.tomlfile import parse_toml


@pytest.fixture
def adapter():
    bus = EmulatedBus(500_000)
    a = SlcanAdapter(bus)
    yield a
    a.close()
    bus.close()


def test_python_cans_slcan_backend_opens_the_emulated_adapter(adapter):
    peer = adapter.bus.attach("peer")
    bus = can.Bus(interface="slcan", channel=adapter.path, bitrate=500_000, sleep_after_open=0)
    try:
        assert bus.get_version(1.0) == (10, 13)
        assert bus.get_serial_number(1.0) == "E55A"
        assert adapter.is_open and adapter.bitrate == 500_000
        bus.send(can.Message(arbitration_id=0x123, data=b"\x01\x02\x03", is_extended_id=False))
        bus.send(can.Message(arbitration_id=0x1ABCDE, data=b"", is_extended_id=True))
        got = [peer.recv(1.0), peer.recv(1.0)]
        assert [(m.arbitration_id, bytes(m.data), m.is_extended_id) for m in got] == [
            (0x123, b"\x01\x02\x03", False), (0x1ABCDE, b"", True)]
        peer.send(can.Message(arbitration_id=0x7FF, data=b"\xff" * 8, is_extended_id=False))
        m = bus.recv(1.0)
        assert m.arbitration_id == 0x7FF and bytes(m.data) == b"\xff" * 8
    finally:
        bus.shutdown()
        peer.shutdown()
    assert wait_closed(adapter)                # python-can closes the channel (C) on shutdown


def test_bad_commands_get_bel(adapter):
    port = serial.serial_for_url(adapter.path, timeout=1.0)
    try:
        def ask(cmd: bytes) -> bytes:
            port.write(cmd + b"\r")
            out = b""
            while not out.endswith((b"\r", b"\x07")):
                chunk = port.read(1)
                assert chunk, f"no answer to {cmd!r}"
                out += chunk
            return out
        assert ask(b"O") == b"\x07"            # open before a bit rate
        assert ask(b"F") == b"\x07"            # status while closed
        assert ask(b"t1230") == b"\x07"        # a frame while closed
        assert ask(b"S9") == b"\x07"           # no such bit rate
        assert ask(b"S6") == b"\r" and ask(b"O") == b"\r"
        assert ask(b"S4") == b"\x07"           # bit rate while open
        assert ask(b"t12") == b"\x07" and ask(b"t1239") == b"\x07" and ask(b"t1232001") == b"\x07"
        assert ask(b"Q") == b"\x07" and ask(b"x" * 80) == b"\x07"
        assert ask(b"F") == b"F00\r"
        assert ask(b"t1230") == b"z\r" and ask(b"T000001231AA") == b"Z\r"
    finally:
        port.close()


def test_an_adapter_answering_bel_fails_bring_up_naming_it(adapter):
    resource = CanResource("slcan", "emulated")
    adapter.refuse_all = True
    with pytest.raises(BringUpError, match=r"slcan:.*did not answer 'V'"):
        open_bus(dataclasses.replace(resource, sleep_after_open_s=0.0), adapter.path)


def test_a_port_that_does_not_exist_fails_bring_up():
    with pytest.raises(BringUpError, match="cannot open the CAN interface"):
        open_bus(CanResource("slcan", "emulated", sleep_after_open_s=0.0), "/dev/does-not-exist-can")


def test_a_node_that_never_answers_sdo_gives_one_clear_error(adapter):
    resource = CanResource("slcan", "emulated", sleep_after_open_s=0.0)
    channel = SafetyChannel(open_bus(resource, adapter.path), resource)
    try:
        with pytest.raises(BringUpError, match=r"node 16: no SDO answer for 0x1018sub1 \(vendor id\)"):
            channel.bring_up()
    finally:
        channel.close()


@pytest.mark.parametrize("change, message", [
    ({"vendor_id": 0x1234}, "identity mismatch: vendor id is 0x00000E55, the rig expects 0x00001234"),
    ({"signatures": (0x1111, 0x2222)}, "signature mismatch: SRDO 1 is 0xC682, the rig expects 0x1111"),
])
def test_a_module_that_is_not_what_the_rig_expects_is_refused(adapter, change, message):
    module = SafetyModule(adapter.bus.attach("module"))
    resource = dataclasses.replace(CanResource("slcan", "emulated", sleep_after_open_s=0.0), **change)
    channel = SafetyChannel(open_bus(resource, adapter.path), resource, sdo_timeout_s=SDO_TIMEOUT_S)
    try:
        with pytest.raises(BringUpError, match=message.replace("(", r"\(").replace(")", r"\)")):
            channel.bring_up()
        assert module.outputs == 0 and module.latched
    finally:
        channel.close()
        module.close()


def test_an_invalid_configuration_is_refused_and_the_module_stays_safe(adapter):
    module = SafetyModule(adapter.bus.attach("module"))
    module._write(0x13FE, None, 0x00)
    resource = CanResource("slcan", "emulated", sleep_after_open_s=0.0)
    channel = SafetyChannel(open_bus(resource, adapter.path), resource, sdo_timeout_s=SDO_TIMEOUT_S)
    try:
        with pytest.raises(BringUpError, match="0x13FE is 0x00, expected 0xA5"):
            channel.bring_up()
        channel.node.nmt.send_command(0x01)     # a host that starts it anyway: the module refuses OPERATIONAL
        wait_for(lambda: module.fault.name == "CONFIG", 5.0, "the module's CONFIG fault")
        assert not module.operational and module.fault.name == "CONFIG" and module.outputs == 0
    finally:
        channel.close()
        module.close()


def test_demand_never_blocks_even_on_a_dead_port(cell):
    world, channel, outputs = cell
    world.adapter.unplug()
    t = time.monotonic()
    for k in range(1000):
        channel.demand(State.STOP if k % 2 else State.RUN)
    assert time.monotonic() - t < 5.0          # generous: 1000 calls that only store a value
    wait_for(lambda: channel.error is not None, 5.0, "the channel's error")
    assert "CAN slcan:emulated node 16" in str(channel.error)


def running_with_reopen(tmp_path, resource) -> tuple[CanNetwork, SafetyChannel]:
    """A CAN cell behind a stable adapter link, scheduled as in the world, its channel able to reopen the adapter,
    brought up and demanding RUN with the module's outputs high."""
    world = started_as_emulator(lambda: CanNetwork(resource.params, link_path=tmp_path / "usb-slcan"))
    channel = SafetyChannel(open_bus(resource, world.channel), resource, sdo_timeout_s=SDO_TIMEOUT_S,
                            realtime=REALTIME.policy("path"), reopen=lambda: open_bus(resource, world.channel))
    try:
        channel.bring_up(timeout_s=10.0)
        channel.demand(State.RUN)
        wait_for(lambda: world.module.outputs == 0xF, 10.0, "the module's outputs high after RUN")
    except BaseException:
        channel.close()
        world.close()
        raise
    return world, channel


def test_an_adapter_plugged_back_in_is_opened_again_by_its_stable_path(tmp_path, resource):
    """Pulled out, the adapter's port vanishes and the module latches its safe state; plugged back in (a new pty
    behind the same link, as udev's by-id link), the channel opens it again, and only the host's reset releases the
    module."""
    world, channel = running_with_reopen(tmp_path, resource)
    first = world.adapter.path
    try:
        world.unplug()
        assert not os.path.lexists(world.channel)
        wait_for(lambda: channel.error is not None, 5.0, "the channel's error on the vanished port")
        wait_for(lambda: world.module.latched and world.module.outputs == 0, 5.0, "the module's safe state")
        started_as_emulator(world.clear)                    # plugged back in (its threads as an emulator's)
        assert world.adapter.path != first and os.path.realpath(world.channel) == world.adapter.path
        wait_for(lambda: channel.error is None, 5.0, "the channel to open the adapter again")
        assert channel.reopened == 1
        time.sleep(0.5)                                      # a valid stream again, but no reset asked for
        assert world.module.latched and world.module.outputs == 0
        channel.request_reset()
        wait_for(lambda: world.module.outputs == 0xF, 10.0, "the module's outputs high after the reset")
    finally:
        channel.close()
        world.close()
    assert not (tmp_path / "usb-slcan").exists()


def test_a_bad_eds_names_the_file_and_the_object(tmp_path):
    bad = tmp_path / "bad.eds"
    bad.write_text(DEFAULT_EDS.read_text().replace("[13FE]", "[23FE]"))
    with pytest.raises(InputError, match=r"bad.eds: object 0x13FE \(configuration valid\) is missing"):
        load_module_od(bad)
    garbage = tmp_path / "garbage.eds"
    garbage.write_bytes(b"\x00\xff[[[\n=")
    with pytest.raises(InputError, match="garbage.eds: not a readable EDS file"):
        load_module_od(garbage)
    with pytest.raises(InputError, match="no such EDS file"):
        load_module_od(tmp_path / "none.eds")


@pytest.mark.parametrize("section, message", [
    ('interface = "nope"\nchannel = "emulated"', "can.interface: must be one of"),
    ('interface = "slcan"\nchannel = "/dev/ttyACM0"', 'can.channel: must be "emulated" on an emulated rig'),
    ('interface = "slcan"\nchannel = "emulated"\nbitrate = 333', "can.bitrate: must be one of"),
    ('interface = "slcan"\nchannel = "emulated"\nrefresh_ms = 60', r"can.timing: refresh_ms \(60\) must be less than"),
    ('interface = "slcan"\nchannel = "emulated"\nnode = 3', "can.node: is not a known key"),
])
def test_a_bad_rig_can_section_names_the_key(section, message):
    text = DEFAULT_RIG.read_text().split("[can]")[0] + "[can]\n" + section + "\n"
    with pytest.raises(InputError, match=message):
        parse_rig(parse_toml(text, "rig.toml"), DEFAULT_RIG)


def test_the_default_rig_names_the_emulated_channel():
    rig = parse_rig(parse_toml(DEFAULT_RIG.read_text(), str(DEFAULT_RIG)), DEFAULT_RIG)
    assert rig.can is not None and rig.can.emulated and rig.can.params.module_node_id == 16
    assert os.path.basename(str(DEFAULT_EDS)) == "safety_io.eds"


def test_the_channel_describes_what_it_sent_and_where_its_sender_is(cell):
    world, channel, outputs = cell
    wait_for(lambda: channel.sent_pairs > 0 and channel.module.status_at is not None, 5.0, "a pair sent and heard")
    described = channel.describe()
    assert "demand pairs sent, the latest" in described and "module status heard" in described
    assert "demanded RUN" in described and "its sender at " in described    # waiting, or inside a write
    channel.close()
    assert "the sender thread is not running" in channel.describe()


def test_a_receive_error_on_an_adapter_still_there_reopens_it_and_the_demands_go_on(tmp_path, resource):
    """A garbled line (bytes an overrun dropped) fails the receive thread while the adapter stays plugged in: the
    channel opens the same adapter afresh, and the module keeps getting demands. (Opened before the old bus was
    shut down, the old one's close command closed the one adapter under the new bus: the demands stopped for good,
    with no error.)"""
    world, channel = running_with_reopen(tmp_path, resource)
    try:
        assert channel.network.notifier is not None
        failure = ValueError("non-hexadecimal number found in fromhex() arg at position 3")
        channel.network.notifier.exception = failure        # what python-can's receive thread keeps after a failure
        _BusErrors(channel).on_error(failure)
        wait_for(lambda: channel.reopened == 1 and channel.error is None, 5.0, "the channel to reopen the adapter")
        counter = world.module.counter
        time.sleep(1.0)                                      # several SCTs
        assert world.adapter.is_open, f"the adapter was closed; its last commands: {list(world.adapter.commands)[-8:]}"
        assert world.module.counter != counter and not world.module.latched and world.module.outputs == 0xF, \
            channel.describe()
    finally:
        channel.close()
        world.close()
