"""The emulated tree through pyusb, as any pyusb user would drive it."""

import errno
import time

import pytest
import usb.core
import usb.util

from hil.usb.emulator import devices
from hil.usb.emulator.tree import EmulatedUsb
from hil.usb.hub import location_of


@pytest.fixture
def tree(rig):
    t = EmulatedUsb(rig.board, rig.hub_location)
    t.plug(7, devices.sequencer(rig.board, "SEQ-1"))
    return t


def test_find_lists_root_hub_ring_hub_and_sequencer_with_parents(tree, rig):
    found = {(d.idVendor, d.idProduct): d for d in usb.core.find(find_all=True, backend=tree)}
    seq_id = (rig.board.sequencer.id.vid, rig.board.sequencer.id.pid)
    assert set(found) == {(0x1D6B, 0x0002), (0x04E2, 0x0417), seq_id}
    seq = found[seq_id]
    assert seq.port_numbers == (2, 7) and seq.port_number == 7 and seq.speed == usb.util.SPEED_FULL
    assert seq.parent.idProduct == 0x0417 and seq.parent.parent.idVendor == 0x1D6B
    assert seq.parent.parent.parent is None
    assert location_of(seq) == "1-2.7" and location_of(seq.parent.parent) == "usb1"


def test_a_module_appears_only_after_its_enumeration_delay(tree, rig):
    tree.plug(2, devices.cp2105(rig.board, "00E24001"), after_s=0.3)
    assert usb.core.find(idVendor=0x10C4, backend=tree) is None
    assert tree.plugged(2) is not None and tree.enumerated(2) is None
    time.sleep(0.35)
    dev = usb.core.find(idVendor=0x10C4, backend=tree)
    assert dev is not None and dev.serial_number == "00E24001" and location_of(dev) == "1-2.2"


def test_descriptors_over_the_wire_agree_with_what_pyusb_reports(tree, rig):
    tree.plug(1, devices.cp2105(rig.board, "00E24002"))
    dev = usb.core.find(idVendor=0x10C4, backend=tree)
    raw = bytes(dev.ctrl_transfer(0x80, 6, 0x0100, 0, 18))
    assert raw[0] == 18 and int.from_bytes(raw[8:10], "little") == 0x10C4 and int.from_bytes(raw[10:12], "little") == 0xEA70
    cfg = bytes(dev.ctrl_transfer(0x80, 6, 0x0200, 0, 255))
    assert int.from_bytes(cfg[2:4], "little") == len(cfg) == 9 + 2 * (9 + 2 * 7)
    assert dev.get_active_configuration().bNumInterfaces == 2
    names = [usb.util.get_string(dev, i.iInterface) for i in dev.get_active_configuration()]
    assert names == ["Enhanced Com Port", "Standard Com Port"]
    assert dev.langids == (0x0409,)


def test_the_sequencer_presents_a_vendor_raw_hid_interface(tree, rig):
    dev = usb.core.find(idVendor=rig.board.sequencer.id.vid, backend=tree)
    intf = dev.get_active_configuration()[(0, 0)]
    assert intf.bInterfaceClass == 3 and [e.wMaxPacketSize for e in intf] == [64, 64]
    assert dev.is_kernel_driver_active(0)                          # usbhid, as on a real host
    dev.detach_kernel_driver(0)
    report = bytes(dev.ctrl_transfer(0x81, 6, 0x2200, 0, 255))
    assert report[:3] == bytes([0x06, 0x60, 0xFF])                  # usage page 0xFF60
    assert report.count(bytes([0x95, 64])) == 2                    # a 64-byte input and output report


def test_the_hub_has_single_and_multi_tt_alternate_settings(tree):
    hub = usb.core.find(idVendor=0x04E2, backend=tree)
    alts = [(i.bInterfaceNumber, i.bAlternateSetting, i.bInterfaceProtocol) for i in hub.get_active_configuration()]
    assert alts == [(0, 0, 1), (0, 1, 2)] and hub.bDeviceProtocol == 2


def test_kernel_drivers_hold_the_interfaces_until_detached(tree, rig):
    tree.plug(1, devices.cp2105(rig.board, "00E24003"))
    dev = usb.core.find(idVendor=0x10C4, backend=tree)
    assert dev.is_kernel_driver_active(1)
    with pytest.raises(usb.core.USBError) as err:
        usb.util.claim_interface(dev, 1)
    assert err.value.errno == errno.EBUSY and "cp210x" in str(err.value)
    dev.detach_kernel_driver(1)
    usb.util.claim_interface(dev, 1)
    with pytest.raises(usb.core.USBError, match="pseudo-terminals"):
        dev.read(0x82, 64, 100)


def test_unknown_requests_stall_and_vanished_devices_are_no_device(tree, rig):
    tree.plug(4, devices.cp2105(rig.board, "00E24004"))
    dev = usb.core.find(idVendor=0x10C4, backend=tree)
    with pytest.raises(usb.core.USBError) as err:
        dev.ctrl_transfer(0xC0, 0xFF, 0, 0, 8)
    assert err.value.errno == errno.EPIPE
    tree.unplug(4)
    with pytest.raises(usb.core.USBError) as err:
        dev.ctrl_transfer(0x80, 6, 0x0100, 0, 18)
    assert err.value.errno == errno.ENODEV


def test_the_status_change_endpoint_reports_a_new_connection(tree, rig):
    hub = usb.core.find(idVendor=0x04E2, backend=tree)
    hub.detach_kernel_driver(0)
    assert bytes(hub.read(0x81, 1, 200)) == bytes([1 << 7])       # the sequencer's connection on port 7
    hub.ctrl_transfer(0x23, 1, 16, 7)                              # ClearPortFeature(C_PORT_CONNECTION)
    with pytest.raises(usb.core.USBError) as err:
        hub.read(0x81, 1, 50)
    assert err.value.errno == errno.ETIMEDOUT
    tree.plug(5, devices.cp2105(rig.board, "00E24005"))
    assert bytes(hub.read(0x81, 1, 500)) == bytes([1 << 5])
