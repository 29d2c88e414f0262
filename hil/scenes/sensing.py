"""What a module makes of the echoes: the cfg's sensing parameters, detection (CFAR, angle grid, clutter
removal, false alarms, the point limit) and the range and Doppler profiles."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from hil.radar.derived import (
    MAX_POINTS,  # the demo's output limit of detected points per frame
)

if TYPE_CHECKING:
    from hil.radar.config import Subframe


#: SNR of the echo of a 1 m² reflector at 1 m, seen at boresight; sets the whole link budget.
REFERENCE_SNR_DB = 57.0
#: How directional a body's reflection is: power ∝ cos^k of the angle between the surface normal and the radar.
SPECULAR_EXPONENT = 4
#: The CFAR noise estimate the firmware reports in side info, in dB.
NOISE_FLOOR_DB = 52.0
_DB_PER_Q9 = 20.0 * math.log10(2.0) / 512.0   # profiles: Q9 log2 magnitude -> dB


@dataclass(frozen=True)
class Sensing:
    """What one (sub)frame configuration lets a module see; built from the firmware's running configuration."""

    range_bin_m: float
    range_bins: int
    max_range_m: float
    doppler_bins: int
    max_velocity_mps: float
    threshold_db: float = 15.0                       # the stricter of the two cfarCfg thresholds
    range_window_m: tuple[float, float] = (0.0, math.inf)            # cfarFovCfg dir 0
    velocity_window_mps: tuple[float, float] = (-math.inf, math.inf)  # cfarFovCfg dir 1
    azimuth_window_deg: tuple[float, float] = (-90.0, 90.0)          # aoaFovCfg
    elevation_window_deg: tuple[float, float] = (-90.0, 90.0)
    clutter_removal: bool = False
    multi_object_threshold: float | None = 0.5       # multiObjBeamForming; None when off
    fov_azimuth_deg: float = 130.0                   # the module's own field of view (board file)
    fov_elevation_deg: float = 130.0
    angle_bins: int = 64                             # angle FFT size (azimuth and elevation)
    virtual_antennas: int = 12
    azimuth_antennas: int = 8
    max_points: int = MAX_POINTS

    @property
    def velocity_bin_mps(self) -> float:
        return 2.0 * self.max_velocity_mps / self.doppler_bins

    @classmethod
    def of(cls, config: Sensing | Subframe, *, fov_azimuth_deg: float = 130.0,
           fov_elevation_deg: float = 130.0) -> Sensing | None:
        """What a running (sub)frame configuration (`hil.radar.config.Subframe`) lets a module with that field of
        view see; a `Sensing` is returned as it is. None when the configuration cannot form a frame."""
        if isinstance(config, Sensing):
            return config
        d = config.derived
        if (d.range_bin_m is None or d.max_range_m is None or d.max_velocity_mps is None
                or not d.range_bins or not d.doppler_bins):
            return None
        thresholds = [c.threshold_db for c in (config.cfar_range, config.cfar_doppler) if c is not None]
        multi = config.settings.multi_obj
        return cls(
            range_bin_m=d.range_bin_m, range_bins=d.range_bins, max_range_m=d.max_range_m,
            doppler_bins=d.doppler_bins, max_velocity_mps=d.max_velocity_mps,
            threshold_db=max(thresholds) if thresholds else 15.0,
            range_window_m=config.range_window_m or (0.0, math.inf),
            velocity_window_mps=config.doppler_window_mps or (-math.inf, math.inf),
            azimuth_window_deg=config.azimuth_window_deg or (-90.0, 90.0),
            elevation_window_deg=config.elevation_window_deg or (-90.0, 90.0),
            clutter_removal=config.clutter_removal,
            multi_object_threshold=multi.threshold if multi is not None and multi.enabled else None,
            fov_azimuth_deg=fov_azimuth_deg, fov_elevation_deg=fov_elevation_deg,
            virtual_antennas=d.virtual_antennas or 12, azimuth_antennas=d.azimuth_antennas or 8,
        )


@dataclass
class Echoes:
    """Every echo one module receives at one instant, in the module's frame: the input of the firmware's chain."""

    range_m: np.ndarray          # (N,)
    radial_mps: np.ndarray       # (N,) positive = receding
    sin_az: np.ndarray           # (N,) x / range: the azimuth phase term of a planar array
    sin_el: np.ndarray           # (N,) z / range
    power: np.ndarray            # (N,) linear, relative to the noise floor (1.0)

    @classmethod
    def empty(cls) -> Echoes:
        z = np.zeros(0)
        return cls(z, z, z, z, z)


def clutter_removed(echoes: Echoes, s: Sensing, d_idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Echo power and Doppler bins after clutterRemoval, which subtracts each range bin's mean over the frame's
    chirps before the Doppler FFT. A reflector at rest vanishes; one moving δ = v / v_bin Doppler bins keeps the part
    of its echo that changes over the frame, 1 - sinc²(δ) of its power (-21 dB at δ = 0.05: a person standing
    still, swaying and breathing, stays visible up close), and what it keeps lies beside the zero bin, on the side
    of its motion."""
    delta = echoes.radial_mps / s.velocity_bin_mps
    power = echoes.power * (1.0 - np.sinc(delta) ** 2)
    return power, np.where(d_idx == 0, np.where(delta >= 0, 1, -1), d_idx)


@dataclass
class Residue:
    """Detections that no echo model gives: what static surfaces and the antenna's leakage leave after the
    firmware's processing (range [m], radial velocity [m/s], direction sines x and z, SNR [dB]); see
    `hil.scenes.realism`."""

    range_m: np.ndarray
    velocity_mps: np.ndarray
    wx: np.ndarray
    wz: np.ndarray
    snr_db: np.ndarray

    @classmethod
    def empty(cls) -> Residue:
        z = np.zeros(0)
        return cls(z, z, z, z, z)


def detect(echoes: Echoes, s: Sensing, rng: np.random.Generator, *,
           false_alarms_per_frame: float = 1.0, residue: Residue | None = None,
           elevation_centroid: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """The firmware's detection chain on a set of echoes: range-Doppler cells, CFAR, angle peaks, windows; with
    the `residue` points added before the windows and the point limit.

    `elevation_centroid`: a point's elevation is its cell's power centroid, as an array too short in elevation to
    resolve a body's parts (the AOP's elevation aperture is two or three half-wavelengths: 40-60° beams) estimates
    it; otherwise the strongest angle bin's, as a fine array would.

    Returns (N, 4) float32 points x, y, z, v in the module frame and (N, 2) int16 side info (snr, noise in 0.1 dB)."""
    cells = _cells(echoes, s, rng)
    keys, key_power, cell_inv, snr_db = _cfar(cells, s, rng)
    pick = _angle_peaks(key_power, cell_inv, snr_db >= s.threshold_db, s.multi_object_threshold)
    points = _points(keys, pick, snr_db[cell_inv[pick]], s)
    if elevation_centroid and len(pick):
        points.wz = _elevation_centroid(keys, key_power, cell_inv, pick, s)
    found = _with_false_alarms(points, s, rng, false_alarms_per_frame)
    if residue is not None and len(residue.range_m):
        found = _Points(*(np.concatenate([mine, its]) for mine, its in zip(
            (found.range_m, found.velocity_mps, found.wx, found.wz, found.snr_db),
            (residue.range_m, residue.velocity_mps, residue.wx, residue.wz, residue.snr_db), strict=True)))
    return _limited(found, s, rng)


#: How far from a cell's strongest elevation bin its other echoes pull the estimate (angle-FFT bins of 64: about
#: ±7°, the main lobe's core); a reflector spanning more (the arm's links up close) keeps its strongest angle's.
ELEVATION_LOBE_BINS = 6


def _elevation_centroid(keys: np.ndarray, key_power: np.ndarray, cell_inv: np.ndarray, pick: np.ndarray,
                        s: Sensing) -> np.ndarray:
    """Each picked key's elevation sine as the power centroid of its cell's echoes within ELEVATION_LOBE_BINS of
    it, on the angle grid."""
    na = s.angle_bins
    el = (keys % na - na // 2).astype(float)
    peak = np.zeros(int(cell_inv.max()) + 1)
    peak[cell_inv[pick]] = el[pick]
    near = np.abs(el - peak[cell_inv]) <= ELEVATION_LOBE_BINS
    picked_cell = np.zeros(len(peak), bool)
    picked_cell[cell_inv[pick]] = True
    w = np.where(near & picked_cell[cell_inv], key_power, 0.0)
    weight = np.bincount(cell_inv, weights=w, minlength=len(peak))
    centre = np.bincount(cell_inv, weights=w * el, minlength=len(peak)) / np.maximum(weight, 1e-300)
    return np.rint(centre[cell_inv[pick]]) * (2.0 / na)


@dataclass
class _Cells:
    """The echoes as the FFTs bin them: range, Doppler (signed) and angle (signed) bins, and their power."""

    r_idx: np.ndarray
    d_idx: np.ndarray
    ax_idx: np.ndarray
    el_idx: np.ndarray
    power: np.ndarray


@dataclass
class _Points:
    """Detected points before the windows: range, radial velocity, direction sines (x and z) and SNR in dB."""

    range_m: np.ndarray
    velocity_mps: np.ndarray
    wx: np.ndarray
    wz: np.ndarray
    snr_db: np.ndarray


def _cells(echoes: Echoes, s: Sensing, rng: np.random.Generator) -> _Cells:
    """Each echo quantised to its bins (Doppler aliased, clutter removed); echoes outside the range bins dropped."""
    nd, na = s.doppler_bins, s.angle_bins
    vbin = s.velocity_bin_mps
    # Noise before each quantisation: the bin a weak echo lands in wanders from frame to frame.
    r_idx = np.rint(echoes.range_m / s.range_bin_m + rng.normal(0, 0.3, echoes.range_m.shape)).astype(np.int64)
    v_idx = np.rint(echoes.radial_mps / vbin + rng.normal(0, 0.15, echoes.radial_mps.shape)).astype(np.int64)
    d_idx = (v_idx + nd // 2) % nd - nd // 2                    # aliasing: wrap into [-Nd/2, Nd/2)
    angle_step = 2.0 / na
    ax_idx = np.clip(np.rint(echoes.sin_az / angle_step + rng.normal(0, 0.3, echoes.sin_az.shape)), -na // 2,
                     na // 2 - 1).astype(np.int64)
    el_idx = np.clip(np.rint(echoes.sin_el / angle_step + rng.normal(0, 0.3, echoes.sin_el.shape)), -na // 2,
                     na // 2 - 1).astype(np.int64)
    power = echoes.power
    if s.clutter_removal:
        power, d_idx = clutter_removed(echoes, s, d_idx)
    ok = (r_idx >= 1) & (r_idx < s.range_bins) & (r_idx * s.range_bin_m <= s.max_range_m) & (power > 0)
    return _Cells(r_idx[ok], d_idx[ok], ax_idx[ok], el_idx[ok], power[ok])


def _cfar(c: _Cells, s: Sensing, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The echoes summed per (cell, angle) key and per range-Doppler cell, each cell's power measured: the keys,
    their power, each key's cell and each cell's SNR in dB (CFAR detects the cells that reach the threshold)."""
    nd, na = s.doppler_bins, s.angle_bins
    cell = c.r_idx * nd + (c.d_idx % nd)
    angle = (c.ax_idx + na // 2) * na + (c.el_idx + na // 2)
    key = cell * (na * na) + angle
    keys, inverse = np.unique(key, return_inverse=True)
    key_power = np.bincount(inverse, weights=c.power, minlength=len(keys))
    key_cell = keys // (na * na)
    cells, cell_inv = np.unique(key_cell, return_inverse=True)
    cell_power = np.bincount(cell_inv, weights=key_power, minlength=len(cells))
    # Swerling-1 fluctuation: the cell's echo power is exponentially distributed about its mean, frame by frame.
    measured = cell_power * rng.exponential(1.0, len(cells))
    return keys, key_power, cell_inv, 10 * np.log10(np.maximum(measured, 1e-12))


def _angle_peaks(key_power: np.ndarray, cell_inv: np.ndarray, detected: np.ndarray,
                 multi_object_threshold: float | None) -> np.ndarray:
    """The keys that give a point: the strongest angle of each detected cell; with multiObjBeamForming, also the
    second strongest when it reaches the threshold fraction of the first."""
    order = np.lexsort((-key_power, cell_inv))
    first = np.ones(len(order), bool)
    first[1:] = cell_inv[order][1:] != cell_inv[order][:-1]
    rank = np.arange(len(order)) - np.maximum.accumulate(np.where(first, np.arange(len(order)), 0))
    peak_power = np.zeros(len(detected))
    peak_power[cell_inv[order][first]] = key_power[order][first]
    chosen = rank == 0
    if multi_object_threshold is not None:
        chosen |= (rank == 1) & (key_power[order] >= multi_object_threshold * peak_power[cell_inv[order]])
    return order[chosen & detected[cell_inv[order]]]


def _points(keys: np.ndarray, pick: np.ndarray, snr_db: np.ndarray, s: Sensing) -> _Points:
    """The picked keys as points at their bins' range, velocity and direction; `snr_db` is each one's cell's."""
    nd, na = s.doppler_bins, s.angle_bins
    angle_step = 2.0 / na
    pk = keys[pick]
    p_cell = pk // (na * na)
    p_r = p_cell // nd
    p_d = p_cell % nd
    p_d = np.where(p_d >= nd // 2, p_d - nd, p_d)
    p_angle = pk % (na * na)
    wx = (p_angle // na - na // 2) * angle_step
    wz = (p_angle % na - na // 2) * angle_step
    return _Points(p_r * s.range_bin_m, p_d * s.velocity_bin_mps, wx, wz, snr_db)


def _with_false_alarms(p: _Points, s: Sensing, rng: np.random.Generator, per_frame: float) -> _Points:
    """`p` and the false detections: noise cells that cross the threshold, fewer the higher it is set."""
    nd, na = s.doppler_bins, s.angle_bins
    angle_step = 2.0 / na
    n_false = rng.poisson(per_frame * math.exp(-(s.threshold_db - 15.0) / 5.0))
    if not n_false:
        return p
    lo = max(1.0, s.range_window_m[0] / s.range_bin_m)
    hi = min(s.range_bins - 1, s.max_range_m / s.range_bin_m, s.range_window_m[1] / s.range_bin_m)
    if not hi > lo:
        return p
    return _Points(
        np.concatenate([p.range_m, np.rint(rng.uniform(lo, hi, n_false)) * s.range_bin_m]),
        np.concatenate([p.velocity_mps, rng.integers(-nd // 2, nd // 2, n_false) * s.velocity_bin_mps]),
        np.concatenate([p.wx, rng.integers(-na // 4, na // 4, n_false) * angle_step]),
        np.concatenate([p.wz, rng.integers(-na // 8, na // 8, n_false) * angle_step]),
        np.concatenate([p.snr_db, s.threshold_db + rng.exponential(1.5, n_false)]),
    )


def _limited(p: _Points, s: Sensing, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """The points inside the cfarFovCfg and aoaFovCfg windows, at most `max_points` of them (the strongest), as the
    firmware sends them: x, y, z, v and the side info (snr, noise in 0.1 dB)."""
    wx, wz, rng_m, vel = p.wx, p.wz, p.range_m, p.velocity_mps
    wy = np.sqrt(np.maximum(1.0 - wx**2 - wz**2, 0.0))
    az = np.degrees(np.arctan2(wx, wy))
    el = np.degrees(np.arcsin(np.clip(wz, -1, 1)))
    keep = ((wx**2 + wz**2 < 1.0)
            & (rng_m >= s.range_window_m[0]) & (rng_m <= s.range_window_m[1])
            & (vel >= s.velocity_window_mps[0]) & (vel <= s.velocity_window_mps[1])
            & (az >= s.azimuth_window_deg[0]) & (az <= s.azimuth_window_deg[1])
            & (el >= s.elevation_window_deg[0]) & (el <= s.elevation_window_deg[1]))
    idx = np.flatnonzero(keep)
    if len(idx) > s.max_points:
        idx = idx[np.argsort(-p.snr_db[idx], kind="stable")[: s.max_points]]
        idx.sort()
    r_k = rng_m[idx]
    points = np.stack([r_k * wx[idx], r_k * wy[idx], r_k * wz[idx], vel[idx]], axis=1).astype(np.float32)
    noise = NOISE_FLOOR_DB + rng.normal(0, 1.0, len(idx)) + 3.0 * np.exp(-r_k / 0.5)
    side = np.stack([np.clip(np.rint(p.snr_db[idx] * 10), 0, 32767), np.rint(noise * 10)], axis=1).astype(np.int16)
    return points.reshape(-1, 4), side.reshape(-1, 2)


# ---------------------------------------------------------------------------------------------------------- profiles
def _to_q9(db: np.ndarray) -> np.ndarray:
    return np.clip(np.rint(db / _DB_PER_Q9), 0, 65535).astype(np.uint16)


def range_profile(echoes: Echoes, s: Sensing, rng: np.random.Generator, *, doppler_bin: int = 0) -> np.ndarray:
    """TLV 2 (`doppler_bin` 0) or TLV 3 (Nd/2 - 1): log2 magnitude in Q9 per range bin at one Doppler bin."""
    r_idx = np.rint(echoes.range_m / s.range_bin_m).astype(np.int64)
    d_idx = np.rint(echoes.radial_mps / s.velocity_bin_mps).astype(np.int64) % s.doppler_bins
    sel = (r_idx < s.range_bins) & (d_idx == doppler_bin % s.doppler_bins)
    if s.clutter_removal and doppler_bin % s.doppler_bins == 0:
        sel[:] = False                              # the zero-Doppler bin is what clutter removal takes away
    power = np.bincount(r_idx[sel], weights=echoes.power[sel], minlength=s.range_bins)[: s.range_bins]
    db = NOISE_FLOOR_DB + 10 * np.log10(1.0 + power) + rng.normal(0, 0.8, s.range_bins)
    return _to_q9(db)


def range_doppler_heatmap(echoes: Echoes, s: Sensing, rng: np.random.Generator) -> np.ndarray:
    """TLV 5: the detection matrix, (Nr, Nd) log2 magnitude in Q9, Doppler bins in FFT order."""
    nr, nd = s.range_bins, s.doppler_bins
    r_idx = np.rint(echoes.range_m / s.range_bin_m).astype(np.int64)
    d_idx = np.rint(echoes.radial_mps / s.velocity_bin_mps).astype(np.int64) % nd
    power = echoes.power
    if s.clutter_removal:
        power, d_idx = clutter_removed(echoes, s, d_idx)
        d_idx %= nd
    sel = r_idx < nr
    power = np.bincount(r_idx[sel] * nd + d_idx[sel], weights=power[sel], minlength=nr * nd)[: nr * nd]
    db = NOISE_FLOOR_DB + 10 * np.log10(1.0 + power) + rng.normal(0, 0.8, nr * nd)
    return _to_q9(db).reshape(nr, nd)


def azimuth_heatmap(echoes: Echoes, s: Sensing, rng: np.random.Generator, antennas: int, *,
                    azimuth_only: bool = False) -> np.ndarray:
    """TLV 8 (all `antennas` virtual antennas) or TLV 4 (`azimuth_only`: a row of azimuth antennas): (Nr, antennas,
    2) int16 {imag, real} of the zero-Doppler echoes per range bin, as an array of half-wavelength spacing sees them.
    All antennas form four columns across and rows upward, a simplification of the AOP's antenna layout."""
    nr = s.range_bins
    r_idx = np.rint(echoes.range_m / s.range_bin_m).astype(np.int64)
    d_idx = np.rint(echoes.radial_mps / s.velocity_bin_mps).astype(np.int64) % s.doppler_bins
    sel = (r_idx < nr) & (d_idx == 0)
    index = np.arange(antennas)
    col, row = (index, np.zeros(antennas)) if azimuth_only else (index % 4, index // 4)
    phase = math.pi * (echoes.sin_az[sel, None] * col[None] + echoes.sin_el[sel, None] * row[None])
    amp = np.sqrt(echoes.power[sel]) * 32.0
    scatter = amp[:, None] * np.exp(1j * (phase + rng.uniform(0, 2 * math.pi, (int(sel.sum()), 1))))
    out = np.zeros((nr, antennas), complex)
    np.add.at(out, r_idx[sel], scatter)
    out += rng.normal(0, 20, out.shape) + 1j * rng.normal(0, 20, out.shape)
    pairs = np.stack([out.imag, out.real], axis=-1)
    return np.clip(np.rint(pairs), -32768, 32767).astype(np.int16)


