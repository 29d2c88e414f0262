"""How messy the emulated sensor is: the parts of a real IWR6843AOP's picture that a clean geometric model leaves
out, each a named parameter whose default reproduces a figure of the reference recordings.

The reference is 216 walks of three people in a room in front of an IWR6843AOPEVM (30 794 frames; the project's
reference `radar-real-recordings.md` gives the repositories, and `hil capture stats` measures any capture the same
way). What it shows and a clean model does not:

- a walker's return fluctuates from frame to frame far more than a rigid target's: the body's glints change with
  the aspect it shows the module and with the gait, so a walker drops under 10 points in 21 % of frames and the
  count's coefficient of variation is 0.71 (`body_fade_db`, `body_fade_hz`; each part also fades on its own, a
  Swerling-1 draw per part and frame, `part_swerling`);
- the returns come from the trunk and thighs far more than from the head and shanks: the cloud's height span has a
  median of 0.51 m (`part_weights`);
- the link budget is lower than a bare radar equation with the AOP's gains says, so the SNR tail is short and the
  count falls with range as the radar equation pushes cells under the CFAR threshold (`link_loss_db`);
- floor and ceiling act as mirrors: 2.4 points per frame lie below the floor or above 2.6 m, images of the person
  (`Surface.reflection_db`, the double bounce through each surface of the scene's `Room`);
- walls return the person's echo on a longer path (a single bounce): a third of the stray points carry the
  person's Doppler (`multipath_samples`);
- the antenna's near-field leakage (TX to RX coupling through the package and radome) leaves 1.6 points per frame
  under 0.4 m (`near_field_per_frame`);
- static surfaces are not removed perfectly (phase noise, vibration): a band of points at a wall's range
  (`Surface.band_per_frame`) and scattered low-SNR clutter across the room (`clutter_per_frame`); 7.4 points per
  frame when nobody is there;
- the recording host read frames late now and then and then got two at once: 1.8 % of intervals over 1.5 periods
  (`late_read_share`, `late_read_periods`; off by default, see there).

⚠ The reference ran TI's 3D People Tracking demo (Capon beamforming, range-angle CFAR), not the out-of-box demo the
ring runs: dropouts, clutter, ghosts and the cloud's shape are physics and carry over; absolute point counts and SNR
are indicative. Every value here is a calibration against that one room, not a fact of the sensor: keep them
configurable (`Realism(...)`) and measure them again on the ring's own rig.

`realism = "ideal"` (`Realism.resolve("ideal")` is None) keeps the clean world: every body part as bright as its
area, no mirrors, no leakage, no clutter residue, frames on the clock.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

#: The reference's body-part shares of the return, in `hil.scenes.bodies.PART_NAMES` order (torso, head, left and
#: right arm, left and right thigh, left and right shank). Chosen to bring the emulated cloud's height span toward
#: the reference's median 0.51 m (it reaches 0.71 m with the ring cfg: more trunk would cost the counts): the trunk
#: is a large surface facing the radar, the shanks small and grazing.
PART_WEIGHTS = (0.95, 0.005, 0.01, 0.01, 0.01, 0.01, 0.0025, 0.0025)


@dataclass(frozen=True)
class Surface:
    """A flat surface of the room that reflects: the plane through `point` with unit `normal` facing the room.

    `reflection_db` is its power reflection coefficient for one bounce (concrete at 60 GHz: -5 to -10 dB; a metal
    wall about 0); `band_per_frame` the clutter residue it leaves per frame in a module that faces it (the reference's
    wall band at 7 m)."""

    point: tuple[float, float, float]
    normal: tuple[float, float, float]
    reflection_db: float = -8.0
    band_per_frame: float = 0.0

    def mirror(self, xyz: np.ndarray) -> np.ndarray:
        """(N, 3) points mirrored through the plane."""
        n = np.asarray(self.normal, float)
        d = (xyz - np.asarray(self.point, float)) @ n
        return xyz - 2 * d[:, None] * n[None]

    def mirror_vectors(self, v: np.ndarray) -> np.ndarray:
        """(N, 3) directions (velocities, normals) mirrored through the plane."""
        n = np.asarray(self.normal, float)
        return v - 2 * (v @ n)[:, None] * n[None]


def floor(reflection_db: float = -6.0) -> Surface:
    """The floor at z = 0 (a smooth concrete or vinyl floor: a strong mirror at grazing incidence)."""
    return Surface((0.0, 0.0, 0.0), (0.0, 0.0, 1.0), reflection_db)


def ceiling(height_m: float = 3.0, reflection_db: float = -9.0) -> Surface:
    """A ceiling `height_m` above the floor (suspended tiles: a weaker mirror than the floor)."""
    return Surface((0.0, 0.0, height_m), (0.0, 0.0, -1.0), reflection_db)


@dataclass(frozen=True)
class Room:
    """The surfaces that reflect: the floor, the ceiling, walls. A scene without one has a floor and a ceiling."""

    surfaces: tuple[Surface, ...] = field(default_factory=lambda: (floor(), ceiling()))


@dataclass(frozen=True)
class Realism:
    """The sensor's mess; see the module docstring for what each parameter reproduces."""

    # The whole body's slowly varying fade [dB, standard deviation] and its rate [Hz]: the glint pattern of a walking
    # body as a function of its aspect and gait. With the part draws and the link budget, 2.5 dB at about 1.5 Hz
    # gives frames under 10 points near the reference's 21 % (22-26 %), a count CV of 0.56-0.60 (reference 0.71) and
    # a frame-to-frame change of 35-37 % of the mean (48 %): a stronger fade drops the walker more often still.
    body_fade_db: float = 2.5
    body_fade_hz: float = 1.5
    # Each body part's own Swerling-1 draw per frame (an exponential power factor): parts come and go.
    part_swerling: bool = True
    part_weights: tuple[float, ...] = PART_WEIGHTS
    # Along the trunk the return peaks at the chest (the broadest surface facing the radar, the ribcage under thin
    # cloth); the band's centre and width as fractions of the trunk from the hips up. With the part weights they set
    # the cloud's height span (reference median 0.51 m).
    chest_at: float = 0.65
    chest_width: float = 0.15
    # Subtracted from the radar equation's SNR (`hil.scenes.sensing.REFERENCE_SNR_DB`). With the trunk carrying
    # most of the return, the bare link budget already makes the count fall with range as the reference's does
    # (3-3.5 m / 1.5-2 m: 0.57) while keeping frames under 10 points near its 21 %: -2.5 dB (2.5 dB over the bare
    # budget). The reference's SNR (p95 21 dB) is a different demo's scale; its tail is not matched
    # (docs/guides/emulator-calibration.md#what-it-still-does-not-model).
    link_loss_db: float = -2.5
    # Mirror images: how many of each body's surface samples are mirrored through each surface (fewer than the body
    # has: an image is weaker, and fewer echoes cost less).
    mirror_samples: int = 80
    # Single-bounce paths via each surface (out direct, back via the surface): how many samples take one. Their
    # Doppler is the mean of the direct path's and the image's, close to the person's off the floor and off a
    # wall along the walk: the reference's stray points carry the person's Doppler 32 % of the time.
    multipath_samples: int = 60
    # A single bounce's loss beyond the surface's reflection: the body's echo toward the surface is a sidelobe of its
    # glint, not its main lobe (set with the samples so the stray points' person-Doppler share is near the 32 %).
    single_bounce_db: float = -16.0
    near_field_per_frame: float = 1.6       # leakage points per frame at 0.05-0.4 m (reference: 1.6 under 0.4 m)
    near_field_m: float = 0.4
    clutter_per_frame: float = 2.5          # scattered residue of static clutter across the field of view
    # The host's late reads: this share of frames is held back by a uniform draw of `late_read_periods` frame
    # periods, the next frame following right after it. 0.018 reproduces the reference's host (1.8 % of intervals
    # over 1.5 periods, 0.9 % under half a period: `RECORDING_HOST_LATE_READS`), but that host was a recording GUI
    # whose thread also wrote the CSV; the ring's path reads its ports from a real-time thread, and its own late
    # reads are the machine's, real in the emulated world already. At the reference's share every module would
    # cross the path's 1.5-period loss limit every 4 s, so the default is 0
    # (docs/guides/emulator-calibration.md#what-it-still-does-not-model).
    late_read_share: float = 0.0
    late_read_periods: tuple[float, float] = (0.55, 0.95)

    @staticmethod
    def resolve(value: Realism | str | None) -> Realism | None:
        """A `Realism` from a name: "real" (the defaults) or "ideal" (None: the clean world)."""
        if value is None or isinstance(value, Realism):
            return value
        if value == "real":
            return Realism()
        if value == "ideal":
            return None
        raise ValueError(f"realism {value!r}: give 'real' or 'ideal'")


#: The reference recording host's late reads (`Realism.late_read_share`).
RECORDING_HOST_LATE_READS = 0.018


def body_fade(realism: Realism, seed: int, person_id: int, aspect_rad: float, t: float) -> float:
    """The whole body's power factor at scene time t as a module at `aspect_rad` (the direction it is seen from,
    relative to the body's heading) sees it: a log-normal fade with unit mean, smooth in time and aspect, the same for
    the same (seed, person, aspect, t) in every process."""
    if realism.body_fade_db <= 0:
        return 1.0
    g = np.random.default_rng([seed, person_id, 7919]).random((6, 3))
    freq = realism.body_fade_hz * (0.4 + 1.2 * g[:, 0])
    order = np.floor(1 + 3 * g[:, 1])
    x = np.cos(2 * math.pi * (freq * t + g[:, 2]) + order * aspect_rad).sum() / math.sqrt(3.0)   # unit variance
    sigma = realism.body_fade_db * math.log(10) / 10
    return math.exp(sigma * x - sigma * sigma / 2)


def late_read_s(realism: Realism | None, period_s: float, rng: np.random.Generator) -> float:
    """How long the host's read of one frame comes late [s] (0 for most frames)."""
    if realism is None or realism.late_read_share <= 0 or rng.random() >= realism.late_read_share:
        return 0.0
    lo, hi = realism.late_read_periods
    return float(rng.uniform(lo, hi)) * period_s
