"""The sequencer's USB identity: the board file's, built into the firmware from there, and named nowhere else."""

import re
import sys
from pathlib import Path

from hil.board import DEFAULT_BOARD, load_board
from pcb_tools.udev import udev_rules

ROOT = Path(__file__).resolve().parents[2]
FIRMWARE_DIR = ROOT / "firmware" / "sequencer"
#: Everything but the tests and the board file that could match the sequencer by VID:PID.
SOURCES = ("hil/**/*.py", "pcb_tools/**/*.py", "fixtures/**/*.py", "bench/*.py", "rigs/*.toml", "conftest.py",
           "firmware/sequencer/src/*", "firmware/sequencer/harness/*", "firmware/sequencer/*.py",
           "firmware/sequencer/Makefile")
#: pid.codes' test PID (https://pid.codes/1209/0002/): for testing in-house, never on a board that leaves the lab.
PID_CODES_TEST_ID = (0x1209, 0x0002)


def gen_headers():
    sys.path.insert(0, str(FIRMWARE_DIR))
    try:
        import gen_headers
    finally:
        sys.path.remove(str(FIRMWARE_DIR))
    return gen_headers


def test_the_board_file_ships_a_test_id_that_is_no_products():
    seq = load_board().sequencer.id
    assert (seq.vid, seq.pid) == PID_CODES_TEST_ID


def test_nothing_but_the_board_file_names_it():
    seq = load_board().sequencer.id
    literal = re.compile(rf"0x{seq.vid:04x}\b|\b{seq.vid:04x}:{seq.pid:04x}\b", re.IGNORECASE)
    files = {path for pattern in SOURCES for path in ROOT.glob(pattern) if path.is_file()}
    named = sorted(str(path.relative_to(ROOT)) for path in files if literal.search(path.read_text(errors="replace")))
    assert named == []


def test_another_identity_in_the_board_file_reaches_the_firmware_and_the_udev_rules(tmp_path):
    seq = load_board().sequencer.id
    text = DEFAULT_BOARD.read_text()
    for old, new in ((f"vid = 0x{seq.vid:04X}", "vid = 0x1234"), (f"pid = 0x{seq.pid:04X}", "pid = 0x5678")):
        assert text.count(old) == 1, old
        text = text.replace(old, new)
    board = tmp_path / "board.toml"
    board.write_text(text)
    header = gen_headers().descriptors_h(str(board))
    device = re.search(r"#define USB_DEVICE_DESCRIPTOR \{ (.*) \}", header).group(1).split(", ")
    assert [int(b, 16) for b in device[8:12]] == [0x34, 0x12, 0x78, 0x56]     # idVendor, idProduct (LE)
    assert 'ATTR{idVendor}=="1234", ATTR{idProduct}=="5678"' in udev_rules(load_board(board))
