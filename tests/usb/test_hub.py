"""The hub driver over pyusb, against the emulated tree (and the bench's hub under --hw where nothing is switched)."""

import time

import pytest

from hil.errors import DeviceDisconnected, DeviceError
from hil.usb import hub as ch11
from hil.usb.emulator import devices
from hil.usb.emulator.tree import EmulatedUsb
from hil.usb.hub import HubDescriptor, PortStatus, UsbHub


def test_the_ring_hub_is_found_by_the_board_ids_at_the_rig_location(ring_hub, rig):
    assert ring_hub.location == rig.hub_location
    assert ring_hub.ports == rig.board.hub.ports
    assert ring_hub.power_switching in ("per-port", "ganged", "none")


def test_the_descriptor_says_per_port_switching_and_the_soldered_sequencer(ring_hub, rig):
    d = ring_hub.descriptor()
    assert d.power_switching == rig.board.hub.power_switching == "per-port"
    assert d.over_current == "per-port" and not d.compound
    assert d.removable[rig.board.sequencer.hub_port - 1] is False


def test_the_sequencer_sits_behind_its_port(ring_hub, rig):
    children = ring_hub.children()
    seq = children[rig.board.sequencer.hub_port]
    assert (seq.idVendor, seq.idProduct) == (rig.board.sequencer.id.vid, rig.board.sequencer.id.pid)
    status = ring_hub.port_status(rig.board.sequencer.hub_port)
    assert status.powered and status.connected and status.enabled and status.speed == "full"


def test_port_power_cuts_and_restores_a_port(emulated_usb, rig):
    board = rig.board
    emulated_usb.plug(3, devices.cp2105(board, "00E24282"), after_s=0.05)
    hub = UsbHub.find(board.hub.id.vid, board.hub.id.pid, backend=emulated_usb)
    edges = []
    emulated_usb.on_port_power.append(lambda port, on: edges.append((port, on)))
    deadline = time.monotonic() + 2
    while 3 not in hub.children() and time.monotonic() < deadline:
        time.sleep(0.01)
    first = hub.children()[3]
    off = hub.set_port_power(3, False)
    assert not off.powered and not off.connected and 3 not in hub.children()
    assert hub.port_status(4).powered                              # per-port: the neighbour keeps its power
    on = hub.set_port_power(3, True, settle=False)
    assert on.powered
    deadline = time.monotonic() + 2
    while 3 not in hub.children() and time.monotonic() < deadline:
        time.sleep(0.01)
    again = hub.children()[3]
    assert again.address != first.address                         # enumerated anew
    assert edges == [(3, False), (3, True)]
    status = hub.port_status(3)
    assert status.change & 0x1                                     # C_PORT_CONNECTION latched until cleared
    again_ctrl = hub.device.ctrl_transfer(ch11.RT_PORT_OUT, ch11.CLEAR_FEATURE, ch11.C_PORT_CONNECTION, 3)
    assert again_ctrl == 0 and hub.port_status(3).change == 0


def test_a_ganged_hub_refuses_per_port_switching_and_says_why(rig):
    tree = EmulatedUsb(rig.board, rig.hub_location, power_switching="ganged")
    hub = UsbHub.find(rig.board.hub.id.vid, rig.board.hub.id.pid, backend=tree)
    assert hub.power_switching == "ganged"
    with pytest.raises(DeviceError, match=r"ganged\): switching port 3 off would switch every port"):
        hub.set_port_power(3, False)


def test_a_ganged_hub_keeps_the_gang_powered_while_any_port_is(rig):
    tree = EmulatedUsb(rig.board, rig.hub_location, power_switching="ganged")
    hub = UsbHub.find(rig.board.hub.id.vid, rig.board.hub.id.pid, backend=tree)
    for port in range(1, 7):
        hub.device.ctrl_transfer(ch11.RT_PORT_OUT, ch11.CLEAR_FEATURE, ch11.PORT_POWER, port)
    assert all(hub.port_status(p).powered for p in range(1, 8))        # port 7 still on: the gang stays up
    hub.device.ctrl_transfer(ch11.RT_PORT_OUT, ch11.CLEAR_FEATURE, ch11.PORT_POWER, 7)
    assert not any(hub.port_status(p).powered for p in range(1, 8))


def test_a_hub_without_power_switching_is_refused_and_a_lying_one_is_caught(rig):
    tree = EmulatedUsb(rig.board, rig.hub_location, power_switching="none")
    hub = UsbHub.find(rig.board.hub.id.vid, rig.board.hub.id.pid, backend=tree)
    with pytest.raises(DeviceError, match="has no port power switching: its ports are always powered"):
        hub.set_port_power(2, False)
    # a hub whose descriptor claims per-port switching but whose VBUS never moves
    hub._descriptor = HubDescriptor(7, 0x0001, 100, 100, (True,) * 7)
    with pytest.raises(DeviceError, match="port 2 is still powered after ClearPortFeature.PORT_POWER.: the hub does"):
        hub.set_port_power(2, False)


def test_a_missing_hub_says_where_else_one_is(emulated_usb, rig):
    with pytest.raises(DeviceError, match=r"not found \(there is one at 1-2\)"):
        UsbHub.find(rig.board.hub.id.vid, rig.board.hub.id.pid, location="3-1", backend=emulated_usb)
    with pytest.raises(DeviceError, match="board file's hub PID"):
        UsbHub.find(rig.board.hub.id.vid, 0x1234, backend=emulated_usb)


def test_ports_outside_the_hub_are_refused(ring_hub):
    with pytest.raises(DeviceError, match="no port 9: the hub has ports 1..7"):
        ring_hub.port_status(9)


def test_a_hub_that_went_away_raises_disconnected(rig):
    tree = EmulatedUsb(rig.board, "3-1.4")
    hub = UsbHub.find(rig.board.hub.id.vid, rig.board.hub.id.pid, location="3-1.4", backend=tree)
    upstream = UsbHub(hub.device.parent)
    assert upstream.location == "3-1" and upstream.power_switching == "ganged"
    tree.root.hub.power[1] = False            # the host's root port 1 goes dark: everything below is gone
    with pytest.raises(DeviceDisconnected, match="the hub is gone"):
        hub.port_status(1)


def test_descriptor_and_status_codecs_round_trip():
    d = HubDescriptor(7, 0x0009, 100, 100, (True,) * 6 + (False,))
    assert HubDescriptor.decode(d.encode()) == d and len(d.encode()) == 9
    s = PortStatus(3, 0x0103, 0x0001)
    assert PortStatus.decode(3, s.encode()) == s and str(s) == "port 3: power connect enable (full speed)"
