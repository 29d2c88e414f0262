"""Slot discovery by USB location, from pyserial's own port records."""

from hypothesis import given, settings
from hypothesis import strategies as st
from serial.tools.list_ports_common import ListPortInfo

from hil.errors import InputError
from hil.usb.discovery import UsbLocation, discover


def port(device, location, vid=0x10C4, pid=0xEA70, serial="00E24282"):
    info = ListPortInfo(device, skip_link_detection=True)
    info.vid, info.pid, info.serial_number, info.location = vid, pid, serial, location
    info.manufacturer, info.product = "Silicon Labs", "CP2105 Dual USB to UART Bridge Controller"
    info.apply_usb_info()
    return info


def test_locations_parse_into_bus_ports_and_interface():
    loc = UsbLocation.parse("1-2.3:1.0")
    assert (loc.bus, loc.ports, loc.config, loc.interface) == (1, (2, 3), 1, 0)
    assert loc.device == "1-2.3" and str(loc) == "1-2.3:1.0"
    assert loc.port_under(UsbLocation.parse("1-2")) == 3
    assert loc.port_under(UsbLocation.parse("1-2.3")) is None
    assert UsbLocation.parse("3-1.4.7").port_under(UsbLocation.parse("3-1.4")) == 7


def test_each_slot_gets_its_cli_and_data_port_and_serial(rig):
    records = [port("/dev/ttyUSB4", "1-2.3:1.1", serial="B"), port("/dev/ttyUSB3", "1-2.3:1.0", serial="B"),
               port("/dev/ttyUSB0", "1-2.1:1.0", serial="A"), port("/dev/ttyUSB1", "1-2.1:1.1", serial="A"),
               port("/dev/ttyS0", None, vid=None, pid=None, serial=None)]
    found = discover(rig.board, "1-2", records)
    assert set(found.slots) == {0, 2}
    s2 = found.slots[2]
    assert (s2.cli, s2.data, s2.serial, s2.hub_port, s2.location) == ("/dev/ttyUSB3", "/dev/ttyUSB4", "B", 3, "1-2.3")
    assert s2.complete and found.at_hub_port(1).slot == 0 and found.hub_ports() == {1, 3}
    assert found.stray == []


def test_ports_elsewhere_are_stray_with_a_reason(rig):
    records = [port("/dev/ttyUSB0", "1-3:1.0"), port("/dev/ttyUSB1", "1-2.7:1.0"), port("/dev/ttyUSB2", "1-2.2:1.2"),
               port("/dev/ttyUSB3", "garbage"), port("/dev/ttyUSB4", "1-2.4.1:1.0"), port("/dev/ttyUSB5", None)]
    found = discover(rig.board, "1-2", records)
    assert found.slots == {}
    reasons = {s.device: s.reason for s in found.stray}
    assert reasons["/dev/ttyUSB0"] == "not behind the ring hub at 1-2"
    assert reasons["/dev/ttyUSB1"] == "on hub port 7, which no slot of the board uses"
    assert reasons["/dev/ttyUSB2"] == "interface 2 is neither CLI nor data"
    assert "not a USB location" in reasons["/dev/ttyUSB3"] and "not a USB location" in reasons["/dev/ttyUSB5"]
    assert reasons["/dev/ttyUSB4"] == "not behind the ring hub at 1-2"


def test_a_port_with_only_one_interface_enumerated_is_incomplete(rig):
    found = discover(rig.board, "1-2", [port("/dev/ttyUSB9", "1-2.6:1.0")])
    assert found.slots[5].cli == "/dev/ttyUSB9" and found.slots[5].data is None and not found.slots[5].complete


@settings(max_examples=300)
@given(text=st.one_of(st.text(max_size=20), st.text(alphabet="0123456789-.:", max_size=20)))
def test_random_locations_parse_or_raise_input_error(text):
    try:
        loc = UsbLocation.parse(text)
    except InputError as err:
        assert repr(text) in err.message
        return
    assert UsbLocation.parse(str(loc)) == loc


@settings(max_examples=200)
@given(bus=st.integers(1, 20), chain=st.lists(st.integers(1, 15), min_size=1, max_size=6),
       iface=st.one_of(st.none(), st.tuples(st.integers(1, 2), st.integers(0, 3))))
def test_generated_locations_round_trip(bus, chain, iface):
    text = f"{bus}-{'.'.join(map(str, chain))}" + (f":{iface[0]}.{iface[1]}" if iface else "")
    assert str(UsbLocation.parse(text)) == text


@settings(max_examples=100)
@given(records=st.lists(st.tuples(st.sampled_from(["1-2.1:1.0", "1-2.2:1.1", "1-2.9:1.0", "x", "1-2.3:1.7", None]),
                                  st.text(max_size=8)), max_size=12))
def test_discovery_never_raises_on_odd_records(rig, records):
    found = discover(rig.board, "1-2", [port(f"/dev/ttyUSB{i}", loc, serial=s) for i, (loc, s) in enumerate(records)])
    claimed = [p for s in found.slots.values() for p in (s.cli, s.data) if p]
    assert len(claimed) + len(found.stray) == len(records)
