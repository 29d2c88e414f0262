"""Point clouds of decoded frames in the sensor's frame, for every format; the export's JSON line."""

from __future__ import annotations

import json

import numpy as np
import pytest

from hil.radar.cloud import cloud, frame_record
from hil.radar.frames import Frame
from hil.radar.pplcount import POINT_DTYPE, PeopleCountingFrame
from hil.radar.tracking3d import Tracking3dFrame

UNITS = np.array([0.01, 0.01, 0.00028, 0.00025, 0.04], np.float32)


def compressed(r_m: float, az_rad: float, el_rad: float, v_mps: float, snr: float) -> np.ndarray:
    p = np.zeros(1, POINT_DTYPE)
    p["range"], p["azimuth"], p["elevation"] = round(r_m / 0.00025), round(az_rad / 0.01), round(el_rad / 0.01)
    p["doppler"], p["snr"] = round(v_mps / 0.00028), round(snr / 0.04)
    return p


def test_an_sdk3_frame_gives_its_points_and_the_side_info_snr_in_db():
    f = Frame(3, points=np.array([[0.5, 2.0, -0.1, 0.3]], np.float32), side_info=np.array([[123, 40]], np.int16))
    assert cloud(f)[0].tolist() == pytest.approx([0.5, 2.0, -0.1, 0.3, 12.3]) and len(cloud(f)) == 1
    assert np.isnan(cloud(Frame(3, points=np.zeros((2, 4), np.float32)))[:, 4]).all()   # no side info: no SNR
    assert cloud(Frame(3)).shape == (0, 5)


@pytest.mark.parametrize("make", [
    lambda p: Tracking3dFrame(1, point_units=UNITS, points=p),
    lambda p: PeopleCountingFrame(1, point_units=UNITS, points=p),
])
def test_compressed_points_are_cartesian_with_the_linear_snr_in_db(make):
    (x, y, z, v, snr_db), = cloud(make(compressed(2.0, 0.3, -0.2, -0.5, 10.0))).tolist()
    assert (x, y, z) == pytest.approx((2.0 * np.cos(-0.2) * np.sin(0.3), 2.0 * np.cos(-0.2) * np.cos(0.3),
                                       2.0 * np.sin(-0.2)), abs=1e-3)
    assert v == pytest.approx(-0.5, abs=1e-3) and snr_db == pytest.approx(10.0, abs=0.01)


def test_a_zero_snr_is_no_snr_and_the_record_writes_null():
    f = Tracking3dFrame(9, point_units=UNITS, points=compressed(1.0, 0.0, 0.0, 0.0, 0.0))
    f.arrival_time = 1.25
    record = json.loads(json.dumps(frame_record(f), allow_nan=False))
    assert record == {"t": 1.25, "frame": 9, "points": [[0.0, 1.0, 0.0, 0.0, None]]}
    f.arrival_time = None
    assert "t" not in frame_record(f)
