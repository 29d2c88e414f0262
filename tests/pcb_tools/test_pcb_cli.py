import json

from hil.board import DEFAULT_BOARD
from pcb_tools.cli import main


def test_check_json_lists_every_check_and_exits_0_on_the_default_board(capsys):
    assert main(["check", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert {c["name"] for c in out["checks"]} >= {"power budget", "hub ports", "crystal", "coverage"}
    for c in out["checks"]:
        assert c["status"] in ("pass", "warn", "fail") and isinstance(c["detail"], str) and c["detail"]


def test_check_exits_1_on_a_failing_check_and_prints_one_line_per_check(capsys):
    assert main(["check", "--coverage-range-m", "0.3"]) == 1
    out = capsys.readouterr().out.splitlines()
    assert any(line.startswith("FAIL  coverage:") for line in out)
    assert out[-1].endswith("1 failed")


def test_check_of_a_broken_board_file_names_the_file_and_key_and_exits_2(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text(DEFAULT_BOARD.read_text().replace("ports = 7", "ports = 99"))
    assert main(["check", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"pcb-tools: {bad}: usb.hub.ports: must be 1..15, got 99"


def test_udev_rules_go_to_stdout_or_a_file(tmp_path, capsys):
    assert main(["udev-rules"]) == 0
    assert "radar/slot5-data" in capsys.readouterr().out
    out = tmp_path / "99-radar-ring.rules"
    assert main(["udev-rules", "--hub-location", "1-2", "-o", str(out)]) == 0
    assert "*-usb-0:2.1:1.0" in out.read_text()
    assert main(["udev-rules", "--hub-location", "nope"]) == 2


def test_extrinsics_json_has_a_4x4_matrix_per_slot(capsys):
    assert main(["extrinsics", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert len(data["slots"]) == 6
    assert all(len(s["module_to_ring"]) == 4 and all(len(r) == 4 for r in s["module_to_ring"]) for s in data["slots"])
