"""The public cfg corpus on both images, with the verdict the rules give and why, written down per file."""

from __future__ import annotations

from pathlib import Path

import pytest

from hil.radar.check import check_file
from hil.radar.grammar import Firmware

CORPUS = Path(__file__).resolve().parents[2] / ".." / "shared" / "corpus" / "cfg"

# Reasons, as the commands the errors cite:
SWEEP = {"profileCfg"}          # a 77 GHz chirp outside the 60-64 GHz the demo calibrates
NO_BPM = {"sensorStart"}        # the 68xx image's mandatory bpmCfg is missing: "Full configuration must be provided"
OK = set()

# file -> (errors on xwr64xx-aop, errors on xwr68xx); an empty set means accepted.
EXPECTED: dict[str, tuple[set[str], set[str]]] = {
    # SDK 3.5 xwr68xx profiles: right for the ISK/ODS image; the AOP image only warns that bpmCfg (BPM off) is
    # unknown to it, except profile_2d_bpm whose chirps send on TX0 and TX2 at once (BPM), which AOP cannot do.
    "sdk35_xwr68xx_profile_2d.cfg": (OK, OK),
    "sdk35_xwr68xx_profile_3d.cfg": (OK, OK),
    "sdk35_xwr68xx_profile_calibration.cfg": (OK, OK),
    "sdk35_xwr68xx_profile_advanced_subframe.cfg": (OK, OK),
    "sdk35_xwr68xx_profile_2d_bpm.cfg": ({"bpmCfg", "chirpCfg"}, OK),
    # SDK 3.5 xwr64xx (HWA-only) profiles: no bpmCfg, so the 68xx image refuses the first start.
    "sdk35_xwr64xx_profile_2d.cfg": (OK, NO_BPM),
    "sdk35_xwr64xx_profile_3d.cfg": (OK, NO_BPM),
    "sdk35_xwr64xx_profile_3d_aop.cfg": (OK, NO_BPM),
    "sdk35_xwr64xx_profile_calibration.cfg": (OK, NO_BPM),
    "sdk35_xwr64xx_profile_advanced_subframe.cfg": (OK, NO_BPM),
    # xwr18xx (77 GHz) profiles: the sweep is outside 60-64 GHz; the 68xx image also misses bpmCfg.
    "sdk35_xwr18xx_profile_2d.cfg": (SWEEP, SWEEP | NO_BPM),
    "sdk35_xwr18xx_profile_3d.cfg": (SWEEP, SWEEP | NO_BPM),
    "sdk35_xwr18xx_profile_3d_aop.cfg": (SWEEP, SWEEP | NO_BPM),
    # ROS driver copies and community cfgs.
    "ros2_6843AOP_2d.cfg": (OK, NO_BPM),
    "ros2_6843AOP_3d.cfg": (OK, NO_BPM),
    "ros2_6843ISK_3d.cfg": (OK, OK),
    "ros2_6843ISK_3d_editted.cfg": (OK, OK),
    "ros2_6843_2d.cfg": (OK, OK),
    "ros2_6843_3d.cfg": (OK, OK),
    "ros2_1843_3d.cfg": (SWEEP, SWEEP | NO_BPM),
    "ethz_6843AOP_shortRange_30fps.cfg": (OK, NO_BPM),
    "ethz_1843AOP_shortRange_30fps.cfg": (SWEEP, SWEEP | NO_BPM),
    "kirkster96_xwr68xxconfig.cfg": (OK, OK),
    "ibai_AWR1843config.cfg": (SWEEP, SWEEP | NO_BPM),
    "radarlab_1843es1_long_range_3d.cfg": (SWEEP, SWEEP | NO_BPM),
    # Toolbox 4.7: fine motion uses the linear CFAR threshold of SDK < 3.2 (1200 > 100 dB) and lacks the newer
    # mandatory commands; high accuracy uses SDK 2 argument counts (adcbufCfg 4, guiMonitor 6) and its own
    # RangeLimitCfg, with one RX (the AOP image needs all four) and 10 loops (the 68xx DSP needs a multiple of 4).
    "tbx47_68xx_fine_motion.cfg": ({"cfarCfg", "sensorStart"}, {"cfarCfg", "sensorStart"}),
    "tbx47_high_accuracy_demo_68xx.cfg": ({"RangeLimitCfg", "adcbufCfg", "guiMonitor", "sensorStart", "channelCfg"},
                                          {"RangeLimitCfg", "adcbufCfg", "guiMonitor", "sensorStart", "frameCfg"}),
}
# Toolbox labs for other firmware (people counting, area scanner, doors, traffic): their own commands are unknown
# to the out-of-box demo. The test asserts the file is refused and that the unknown commands are among the errors.
OTHER_FIRMWARE = {
    "tbx47_3Dpc_AOP_6m_default.cfg": {"trackingCfg", "boundaryBox", "dynamicRACfarCfg", "sensorStart"},
    "tbx47_3Dpc_ISK_6m_default.cfg": {"trackingCfg", "boundaryBox", "dynamicRACfarCfg", "sensorStart"},
    "tbx47_3Dpc_ODS_6m_default.cfg": {"trackingCfg", "boundaryBox", "dynamicRACfarCfg", "sensorStart"},
    "tbx47_area_scanner_68xx_AOP.cfg": {"trackingCfg", "boundaryBox", "heatmapGenCfg"},
    "tbx47_automated_doors_AOP.cfg": {"trackingCfg", "heatmapGenCfg"},
    "tbx47_automated_doors_ISK.cfg": {"trackingCfg", "heatmapGenCfg"},
    "tbx47_68xx_traffic_monitoring_70m_MIMO_3D.cfg": {"trackingCfg", "boundaryBox", "gatingParam"},
}
FILES = sorted([*EXPECTED, *OTHER_FIRMWARE])


def test_every_corpus_file_has_a_verdict():
    if not CORPUS.is_dir():
        pytest.skip(f"the public cfg corpus is not at {CORPUS} (../shared relative to the repository)")
    assert sorted(p.name for p in CORPUS.glob("*.cfg")) == FILES


@pytest.mark.skipif(not CORPUS.is_dir(), reason=f"the public cfg corpus is not at {CORPUS}")
@pytest.mark.parametrize("firmware", list(Firmware), ids=[f.value for f in Firmware])
@pytest.mark.parametrize("name", FILES)
def test_corpus_verdict(name, firmware):
    result = check_file(CORPUS / name, firmware=firmware)
    cited = {f.command for f in result.errors}
    if name in OTHER_FIRMWARE:
        assert not result.accepted
        assert OTHER_FIRMWARE[name] <= cited, cited
        return
    expected = EXPECTED[name][0 if firmware is Firmware.XWR64XX_AOP else 1]
    assert cited == expected, [f"{f.line} {f.command}: {f.message}" for f in result.errors]
    assert result.accepted == (not expected)
    assert all(f.line is not None for f in result.errors)
    if result.accepted:
        assert result.config is not None and result.derived["chirps_per_frame"]
