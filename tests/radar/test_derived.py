"""Derived parameters against the numbers TI prints in the headers of its own SDK 3.5 cfgs, and the formulas' edges."""

from __future__ import annotations

import math
import re
from pathlib import Path

import pytest

from hil.radar.check import check_text
from hil.radar.derived import frame_bytes, next_pow2, usable_beat_fraction, wire_time_ms
from hil.radar.grammar import Firmware
from hil.radar.records import GuiMonitor
from tests.radar.cfgtext import BASE, check, edit

CORPUS = Path(__file__).resolve().parents[2] / ".." / "shared" / "corpus" / "cfg"
needs_corpus = pytest.mark.skipif(not CORPUS.is_dir(), reason=f"the public cfg corpus is not at {CORPUS}")


def _start_lambda(d, profile):
    """TI's headers take the wavelength at the start frequency; the firmware takes it at the centre frequency."""
    return d.centre_frequency_ghz / profile.start_freq_ghz


# header label -> (how to read our value, absolute tolerance: TI rounds its figures)
HEADER = {
    "Sweep BW (useful)": (lambda d, p: d.sampled_bandwidth_mhz, 0.01),
    "Max distance (80%)": (lambda d, p: d.max_range_m, 0.006),
    "Range resolution  m": (lambda d, p: d.range_resolution_m, 0.0006),
    "Number of chirp intervals in frame": (lambda d, p: d.chirps_per_frame, 0),
    "Number of TX (TDM MIMO)": (lambda d, p: d.tx_count, 0),
    "Frame time (total)": (lambda d, p: d.active_frame_time_ms, 0.0006),
    "Range FFT size": (lambda d, p: d.range_bins, 0),
    "Doppler FFT size": (lambda d, p: d.doppler_bins, 0),
    "Radar data memory required": (lambda d, p: (d.radar_cube_bytes + d.detection_matrix_bytes) / 1024, 0),
    "Velocity Maximum": (lambda d, p: d.max_velocity_mps * _start_lambda(d, p), 0.006),
    "Velocity resolution   m/s": (lambda d, p: d.velocity_resolution_mps * _start_lambda(d, p), 0.006),
}

# SDK files whose header describes their own commands (profile_3d.cfg's header is the 2 TX one of profile_2d).
HEADED = [
    ("sdk35_xwr64xx_profile_3d_aop.cfg", Firmware.XWR64XX_AOP),
    ("sdk35_xwr64xx_profile_2d.cfg", Firmware.XWR64XX_AOP),
    ("sdk35_xwr68xx_profile_2d.cfg", Firmware.XWR68XX),
    ("sdk35_xwr68xx_profile_advanced_subframe.cfg", Firmware.XWR68XX),
    ("sdk35_xwr64xx_profile_advanced_subframe.cfg", Firmware.XWR64XX_AOP),
]


def ti_header(text: str) -> dict[str, list[float]]:
    """The numeric columns of TI's "% <label> <unit> <value>..." header lines, by label."""
    out = {}
    for line in text.splitlines():
        if not line.startswith("%"):
            break
        for label in HEADER:
            if line[1:].lstrip().startswith(label):
                numbers = re.findall(r"(?<![\w.])[-+]?\d+(?:\.\d+)?", line[1 + len(label) + 1:])
                out[label] = [float(n) for n in numbers if not (label.startswith("Max distance") and n == "80")]
    return out


@needs_corpus
@pytest.mark.parametrize(("name", "firmware"), HEADED, ids=[h[0] for h in HEADED])
def test_derived_values_match_ti_headers(name, firmware):
    text = (CORPUS / name).read_text()
    result = check_text(text, firmware=firmware, source=name)
    assert result.accepted, result.errors
    header = ti_header(text)
    assert len(header) == len(HEADER), sorted(set(HEADER) - set(header))
    subframes = result.config.subframes
    for label, columns in header.items():
        read, tolerance = HEADER[label]
        assert len(columns) == len(subframes), (label, columns)
        for sub, expected in zip(subframes, columns, strict=True):
            ours = read(sub.derived, sub.profile)
            assert ours == pytest.approx(expected, abs=tolerance + 1e-9), f"{label} subframe {sub.index}"


@needs_corpus
def test_profile_3d_aop_report_fields():
    result = check_text((CORPUS / "sdk35_xwr64xx_profile_3d_aop.cfg").read_text())
    d = result.derived
    assert d["range_bins"] == 256 and d["doppler_bins"] == 32 and d["virtual_antennas"] == 12
    assert d["radar_cube_bytes"] == 256 * 32 * 12 * 4 and d["l3_bytes"] == 400 * 1024
    assert d["frame_period_ms"] == 100 and d["duty_cycle"] == pytest.approx(2.976 / 100)
    # firmware formulas: fc = f0 + adcStart*S + B/2, vmax = lambda_c / (4 * 3 chirps * 31 us)
    fc = 60.25e9 + 3e-6 * 156e12 + 3194.88e6 / 2
    assert d["max_velocity_mps"] == pytest.approx(3e8 / fc / (4 * 93e-6))
    assert d["azimuth_antennas"] == 12        # TLV 8 sends every virtual antenna on the AOP image


def test_ring_cfg_numbers():
    d = check(BASE).derived
    assert d["range_resolution_m"] == pytest.approx(3e8 * 5e6 / (2 * 60e12 * 128))
    assert d["max_range_m"] == pytest.approx(0.8 * 5e6 * 3e8 / (2 * 60e12))
    assert d["chirps_per_frame"] == 192 and d["doppler_bins"] == 64 and d["range_bins"] == 128
    assert d["active_frame_time_ms"] == pytest.approx(64 * 3 * 62e-3)
    assert d["max_frame_bytes"] == 10080       # 40 + (8 + 16*500) + (8 + 4*500), padded to 32
    assert d["max_wire_time_ms"] == pytest.approx(10080 * 10 / 921600 * 1e3)
    assert d["azimuth_resolution_deg"] == pytest.approx(math.degrees(2 / 4))   # 4 azimuth positions of the AOP


def test_68xx_azimuth_antennas_leave_out_the_elevation_tx():
    lines = [*BASE[:-1], "bpmCfg -1 0 0 1", BASE[-1]]
    d = check(lines, Firmware.XWR68XX).derived
    assert d["virtual_antennas"] == 12 and d["azimuth_antennas"] == 8
    assert d["azimuth_resolution_deg"] == pytest.approx(math.degrees(2 / 8))


def test_doppler_bins_are_padded_differently_per_image():
    few = edit(BASE, "frameCfg 0 2 4 0 66.667 1 0")
    assert check(few).derived["doppler_bins"] == 8                      # AOP: <= 4 chirps -> 8 bins
    lines = [*few[:-1], "bpmCfg -1 0 0 1", few[-1]]
    assert check(lines, Firmware.XWR68XX).derived["doppler_bins"] == 16   # 68xx: <= 8 chirps -> 16 bins
    assert check(edit(BASE, "frameCfg 0 2 20 0 66.667 1 0")).derived["doppler_bins"] == 32


def test_1024_range_bins_with_12_antennas_become_1022():
    lines = edit(BASE, "profileCfg 0 60.25 30 6 90 0 0 30 1 1000 12500 0 0 158", "frameCfg 0 2 8 0 66.667 1 0")
    assert check(lines).derived["range_bins"] == 1022


def test_frame_bytes_per_tlv_and_padding():
    points_only = GuiMonitor(2, 0, 0, 0, 0, 0)
    assert frame_bytes(points_only, 0, 256, 32, 12) == 64                  # 40 + 8 = 48 -> 64
    assert frame_bytes(points_only, 1, 256, 32, 12) == 64                  # 40 + 8 + 16 = 64, already aligned
    everything = GuiMonitor(1, 1, 1, 1, 1, 1)
    size = 40 + 8 + 16 * 10 + 8 + 4 * 10 + 2 * (8 + 2 * 256) + 8 + 4 * 256 * 12 + 8 + 2 * 256 * 32 + 8 + 24 + 8 + 28
    assert frame_bytes(everything, 10, 256, 32, 12) == size + (-size) % 32
    assert frame_bytes(GuiMonitor(1, 0, 0, 0, 0, 0), 0, 256, 32, 12) == 64  # empty TLV 1, no TLV 7
    assert frame_bytes(None, 5, 256, 32, 12) is None
    assert wire_time_ms(1152, 115200) == pytest.approx(100.0)


def test_helpers():
    assert [next_pow2(n) for n in (1, 2, 3, 64, 65, 1000)] == [1, 2, 4, 64, 128, 1024]
    assert usable_beat_fraction(1) == 0.8 and usable_beat_fraction(2) == 0.4


def test_incomplete_configurations_derive_what_they_can():
    lines = edit(BASE, drop=("frameCfg",))
    d = check(lines).derived
    assert d["range_resolution_m"] is not None and d["max_range_m"] is not None
    assert d["chirps_per_frame"] is None and d["frame_period_ms"] is None and d["max_velocity_mps"] is None
    nothing = check(["sensorStart"]).derived
    assert all(value is None for value in nothing.values())
