import re

import pytest

from hil.board import load_board
from hil.errors import InputError
from pcb_tools.udev import udev_rules

# one udev key: NAME or NAME{attr}, an operator, a double-quoted value
KEY = re.compile(r'\s*([A-Z_]+(?:\{[A-Za-z_]+\})?)\s*(==|!=|\+=|-=|:=|=)\s*"((?:[^"\\]|\\.)*)"\s*')


def rules(text):
    """Each rule line as a list of (key, op, value), checking that the whole line is made of keys."""
    out = []
    for line in text.splitlines():
        if not line.strip() or line.startswith("#"):
            continue
        parts, pos = [], 0
        while pos < len(line):
            m = KEY.match(line, pos)
            assert m, f"not a udev key at column {pos}: {line!r}"
            parts.append(m.groups())
            pos = m.end()
            if pos < len(line):
                assert line[pos] == ",", f"keys must be separated by commas: {line!r}"
                pos += 1
        out.append(parts)
    return out


def symlink_rules(text):
    return {dict((k, v) for k, _, v in r)["SYMLINK"]: dict((k, v) for k, _, v in r)
            for r in rules(text) if any(k == "SYMLINK" for k, _, _ in r)}


def test_every_slot_gets_a_cli_and_a_data_name_matched_on_its_hub_port_and_interface():
    board = load_board()
    named = symlink_rules(udev_rules(board))
    assert len(named) == 2 * len(board.slots) + 1
    for slot in board.slots:
        cli, data = named[f"radar/slot{slot.index}-cli"], named[f"radar/slot{slot.index}-data"]
        assert cli["ENV{ID_USB_INTERFACE_NUM}"] == "00" and data["ENV{ID_USB_INTERFACE_NUM}"] == "01"
        assert cli["ENV{ID_PATH}"] == f"*-usb-0:*.{slot.hub_port}:1.0"
        assert data["ENV{ID_PATH}"] == f"*-usb-0:*.{slot.hub_port}:1.1"
        for rule in (cli, data):
            assert rule["SUBSYSTEM"] == "tty"
            assert (rule["ENV{ID_VENDOR_ID}"], rule["ENV{ID_MODEL_ID}"]) == ("10c4", "ea70")
            assert (rule["ATTRS{idVendor}"], rule["ATTRS{idProduct}"]) == ("04e2", "0417")   # behind the ring's hub
            assert rule["ENV{ID_MM_DEVICE_IGNORE}"] == "1"


def test_a_hub_location_pins_the_usb_path():
    text = udev_rules(load_board(), hub_location="3-1.4")
    named = symlink_rules(text)
    assert named["radar/slot2-cli"]["ENV{ID_PATH}"] == "*-usb-0:1.4.3:1.0"
    assert named["radar/sequencer"]["ENV{ID_PATH}"] == "*-usb-0:1.4.7:1.*"
    assert 'KERNEL=="3-1.4.7"' in text


def test_the_sequencer_is_named_and_opened_to_the_group_and_ignored_by_modemmanager():
    board = load_board()
    vid, pid = f"{board.sequencer.id.vid:04x}", f"{board.sequencer.id.pid:04x}"
    text = udev_rules(board, group="radar")
    seq = symlink_rules(text)["radar/sequencer"]
    assert seq["SUBSYSTEM"] == "hidraw" and seq["GROUP"] == "radar"
    assert (seq["ENV{ID_VENDOR_ID}"], seq["ENV{ID_MODEL_ID}"]) == (vid, pid)
    usb = [dict((k, v) for k, _, v in r) for r in rules(text)]
    assert any(r.get("ATTR{idVendor}") == vid and r.get("ENV{ID_MM_DEVICE_IGNORE}") == "1" for r in usb)
    assert any(r.get("DRIVER") == "hub" and "disable" in r.get("RUN", "") for r in usb)


def test_the_rules_skip_removals_and_flag_the_unverified_hub_pid():
    text = udev_rules(load_board())
    assert rules(text)[0] == [("ACTION", "==", "remove"), ("GOTO", "=", "radar_ring_end")]
    assert text.rstrip().endswith('LABEL="radar_ring_end"')
    assert "UNVERIFIED" in text


def test_a_bad_hub_location_is_an_input_error():
    with pytest.raises(InputError, match="hub-location"):
        udev_rules(load_board(), hub_location="usb1")
