import pytest

from hil.board import load_board
from pcb_tools.checks import (
    USB_FULL_SPEED_PPM,
    boot_inrush,
    coverage,
    crystal,
    hub_ports,
    port_power,
    power_budget,
    run_checks,
    usb_identities,
)


def by_name(checks):
    return {c.name: c for c in checks}


def test_default_board_has_no_failure_and_says_what_it_found():
    checks = by_name(run_checks(load_board()))
    assert set(checks) == {"power budget", "boot inrush", "hub ports", "port power", "usb identities", "crystal",
                           "coverage"}
    assert all(c.status != "fail" for c in checks.values())
    # six at 0.5 A peak is exactly the 3 A supply: no headroom, so a warning rather than a pass
    assert checks["power budget"].status == "warn" and "3.00 A of the 3.00 A supply" in checks["power budget"].detail
    assert checks["usb identities"].status == "warn" and "unverified" in checks["usb identities"].detail
    assert checks["hub ports"].status == "pass" and checks["port power"].status == "pass"


def test_power_budget_fails_when_the_supply_is_too_small(board_variant):
    board = board_variant({"supply_limit_a = 3.0": "supply_limit_a = 2.5"})
    check = power_budget(board)
    assert check.status == "fail" and "0.50 A over" in check.detail
    assert check.data["modules_peak_a"] == pytest.approx(3.0)


def test_power_budget_counts_hub_and_sequencer_on_the_cable(board_variant):
    board = board_variant({"cable_limit_a = 5.0": "cable_limit_a = 3.1", "supply_limit_a = 3.0": "supply_limit_a = 4.0"})
    check = power_budget(board)
    assert check.status == "fail" and check.data["cable_a"] == pytest.approx(3.15)


def test_boot_inrush_one_at_a_time_fits_but_all_at_once_would_not():
    check = boot_inrush(load_board())
    assert check.data["sequenced_peak_a"] == pytest.approx(5 * 0.4 + 0.8)
    assert check.data["all_at_once_a"] == pytest.approx(4.8)
    assert "recovering one module" in check.detail      # 5 x 0.5 + 0.8 = 3.3 A > 3 A
    assert check.status == "warn"


def test_boot_inrush_fails_when_the_settle_time_is_shorter_than_a_transient(board_variant):
    board = board_variant({"dwell_s = 0.5 ": "dwell_s = 0.01 "})
    check = boot_inrush(board)
    assert check.status == "fail" and "two modules would be in their transient at once" in check.detail


def test_hub_ports_fail_when_two_slots_share_a_port(board_variant):
    text_slot4 = "index = 4\nangle_deg = 240.0\nhub_port = 5"
    board = board_variant({text_slot4: "index = 4\nangle_deg = 240.0\nhub_port = 2"})
    check = hub_ports(board)
    assert check.status == "fail" and "port 2 is given to slot 1 and slot 4" in check.detail


def test_hub_ports_fail_when_a_slot_takes_the_sequencers_port(board_variant):
    board = board_variant({"index = 5\nangle_deg = 300.0\nhub_port = 6": "index = 5\nangle_deg = 300.0\nhub_port = 7"})
    assert "port 7 is given to slot 5 and the sequencer" in hub_ports(board).detail


def test_port_power_says_clearly_when_ganged_or_none(board_variant):
    ganged = port_power(board_variant({'power_switching = "per-port"': 'power_switching = "ganged"'}))
    assert ganged.status == "warn" and "all ports together" in ganged.detail
    none = port_power(board_variant({'power_switching = "per-port"': 'power_switching = "none"'}))
    assert none.status == "warn" and "cannot switch port power" in none.detail


def test_port_power_refuses_per_port_switching_on_the_small_package(board_variant):
    check = port_power(board_variant({'package = "LQFP-64"': 'package = "LQFP-48"'}))
    assert check.status == "fail" and "LQFP-64 package only" in check.detail


def test_usb_identities_pass_once_the_hub_pid_is_verified(board_variant):
    assert usb_identities(board_variant({"pid_verified = false": "pid_verified = true"})).status == "pass"


def test_usb_identities_fail_when_two_devices_share_an_id(board_variant):
    seq = load_board().sequencer.id
    board = board_variant({f"vid = 0x{seq.vid:04X}": "vid = 0x10C4", f"pid = 0x{seq.pid:04X}": "pid = 0xEA70"})
    check = usb_identities(board)
    assert check.status == "fail" and "share 10c4:ea70" in check.detail


def test_crystal_load_and_pull_follow_the_series_formula():
    check = crystal(load_board())
    assert check.data["load_pf"] == pytest.approx(22 * 22 / 44 + 5)          # 16 pF
    assert check.data["pull_ppm"] == pytest.approx(-15 * (16 - 12))          # -60 ppm
    assert check.data["matching_cap_pf"] == pytest.approx(14)
    assert check.status == "pass" and "within USB full speed" in check.detail


def test_crystal_fails_when_the_pull_exceeds_usb_full_speed(board_variant):
    board = board_variant({"pullability_ppm_per_pf = 15.0": "pullability_ppm_per_pf = 1000.0"})
    check = crystal(board)
    assert abs(check.data["pull_ppm"]) > USB_FULL_SPEED_PPM
    assert check.status == "fail" and "outside" in check.detail


def test_coverage_passes_far_out_and_says_where_double_coverage_starts():
    check = coverage(load_board())
    assert check.status == "pass" and check.data["min_modules"] >= 2
    assert 0.3 < check.data["double_coverage_from_m"] < 1.0
    assert check.data["single_coverage_from_m"] < check.data["double_coverage_from_m"]


def test_coverage_near_the_ring_names_the_sectors_seen_once():
    check = coverage(load_board(), range_m=0.3)
    assert check.status == "fail"
    gaps = check.data["gaps"]
    assert len(gaps) == 6                                         # one around each boresight
    assert {g["slots"][0] for g in gaps} == set(range(6))
    assert all(len(g["slots"]) == 1 for g in gaps)
    assert "seen by slot 0 only" in check.detail


def test_coverage_with_a_narrow_field_of_view_fails_between_the_modules(board_variant):
    board = board_variant({"fov_azimuth_deg = 130.0": "fov_azimuth_deg = 100.0"})
    check = coverage(board)
    assert check.status == "fail" and check.data["double_coverage_from_m"] is None
    # far away each module sees +-50 deg: the 10 deg around each boresight is seen by that one module only
    spans = [(g["from_deg"], g["to_deg"]) for g in check.data["gaps"]]
    assert any(f <= 60 <= t for f, t in spans)
    mid = [g for g in check.data["gaps"] if g["from_deg"] <= 60 <= g["to_deg"]][0]
    assert mid["slots"] == [1] and mid["width_deg"] == pytest.approx(20, abs=1.5)


def test_coverage_with_three_modules_leaves_single_coverage_everywhere_but_the_overlaps(board_variant):
    # a ring with slots 0, 2, 4 only (120 deg apart): every azimuth is seen, but most of them once
    text = load_board().path.read_text()
    cut = text.index("[[slot]]\nindex = 0")
    slots = "".join(
        f'[[slot]]\nindex = {i}\nangle_deg = {a}\nhub_port = {p}\ncfg = "ring_ssm.cfg"\n\n'
        for i, (a, p) in enumerate([(0.0, 1), (120.0, 3), (240.0, 5)])
    )
    board = board_variant({text[cut:]: slots})
    check = coverage(board)
    assert check.status == "fail" and check.data["min_modules"] == 1
    covered = 360 - sum(g["width_deg"] for g in check.data["gaps"])
    assert covered == pytest.approx(3 * 10, abs=3)              # 130 - 120 = 10 deg of overlap at each seam
