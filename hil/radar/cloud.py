"""The point cloud of a decoded frame, whatever its format: x, y, z, Doppler and SNR in the sensor's frame.

The sensor's frame is the module's: y along boresight, x to the right, z up (as the out-of-box demo and TI's GUIs
give it). sdk3 frames carry x, y, z, v (TLV 1) and the SNR in 0.1 dB (side info, TLV 7); pplcount and tracking3d
frames carry compressed spherical points whose SNR is a linear ratio, given here as 10·log10 of it. An SNR the frame
does not carry (no side info, a ratio of 0) is NaN.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from hil.radar.frames import Frame
from hil.radar.pplcount import PeopleCountingFrame
from hil.radar.tracking3d import Tracking3dFrame

AnyFrame = Frame | PeopleCountingFrame | Tracking3dFrame
COLUMNS = ("x", "y", "z", "doppler", "snr_db")


def cloud(frame: AnyFrame) -> np.ndarray:
    """(N, 5) float64 x, y, z [m], Doppler [m/s], SNR [dB] of `frame`'s points (COLUMNS)."""
    if isinstance(frame, Frame):
        pts = np.zeros((0, 4)) if frame.points is None else np.asarray(frame.points, np.float64)
        snr = np.full(len(pts), np.nan)
        if frame.side_info is not None and len(frame.side_info) == len(pts):
            snr = np.asarray(frame.side_info, np.float64)[:, 0] / 10.0
        return np.column_stack([pts, snr])
    linear = frame.spherical()[:, 4].astype(np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        snr = np.where(linear > 0, 10.0 * np.log10(linear), np.nan)
    return np.column_stack([frame.cartesian().astype(np.float64), snr])


def frame_record(frame: AnyFrame) -> dict[str, Any]:
    """One line of `hil capture export --jsonl`: arrival time [s] (when known), frame number, points as rows of
    COLUMNS (metres and m/s to 0.1 mm and 0.1 mm/s, dB to 0.01; null where a value is not finite)."""
    record: dict[str, Any] = {}
    if frame.arrival_time is not None:
        record["t"] = round(frame.arrival_time, 6)
    record["frame"] = frame.frame_number
    record["points"] = [[_finite(x, 4), _finite(y, 4), _finite(z, 4), _finite(v, 4), _finite(s, 2)]
                        for x, y, z, v, s in cloud(frame).tolist()]
    return record


def _finite(value: float, digits: int) -> float | None:
    return round(value, digits) if math.isfinite(value) else None
