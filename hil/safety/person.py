"""People in a fused, base-frame point cloud: gates, the arm's own reflections, clustering, closest point, approach.

In order: the SNR gate (weak detections are noise; skipped for points without side info), the velocity gate (a
reflector faster than any person is a fan or a ghost), the range gate (beyond the zone the path guards, or inside a
module's near field, where its own leakage shows); then points
inside the arm's capsules inflated by a margin are the arm's own reflections; the rest are clustered (points within
`cluster_radius_m` of each other chain into one object) and clusters smaller than `min_points` are clutter. The
clusters left are joined where they overlap seen from above (the same radius on the floor plane: one body's feet
and torso), and each of those is a person: its separation is its nearest point's distance to the nearest capsule
surface, and its approach speed the fastest approach among its points, measured as the radar measures it: along
the line of sight from the module that saw the point, with the ring's own motion removed (`PointCloud.radial_mps`,
+ away), so a point approaching the module has a positive approach speed and a receding one counts as 0. Each
person also carries one Doppler look per module that saw it (`DopplerLook`): the mean line of sight and mean radial
speed of that module's points of the body, a swinging limb's points left out, which the tracker takes as a
measurement of the body's velocity along that line. The work is numpy and scipy over all points at once; Python
loops only over the few clusters that survive.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace

import numpy as np
from scipy.spatial import cKDTree

from hil.safety.config import PersonConfig, RadarConfig
from hil.safety.separation import ArmPose
from hil.safety.stitch import PointCloud

#: A module's points of a body count toward its Doppler look when their radial speed lies within this of the
#: median of those points: the torso and the thighs move with the body, a swinging forearm or shank at +-1-3 m/s
#: does not (the real sensor's spread inside a walking person is 0.13-0.14 m/s from p10 to p90).
DOPPLER_INLIER_MPS = 0.5
#: A look from fewer points than this is not taken (a stray's or a limb's).
DOPPLER_LOOK_POINTS = 3


@dataclass(frozen=True)
class DopplerLook:
    """What one module's Doppler says of a body: its speed along that module's (mean) line of sight."""

    slot: int
    los_xy: np.ndarray            # (2,) the mean line of sight's floor-plane part (module to body, base frame)
    radial_mps: float             # the mean radial speed of the inlying points, + away from the module
    points: int


def doppler_looks(slot: np.ndarray, los: np.ndarray, radial: np.ndarray) -> tuple[DopplerLook, ...]:
    """One look per module among one body's points (their slots, lines of sight (N, 3), radial speeds)."""
    looks = []
    for s in np.unique(slot):
        mine = slot == s
        r = radial[mine]
        inlying = np.abs(r - np.median(r)) <= DOPPLER_INLIER_MPS
        if int(inlying.sum()) < DOPPLER_LOOK_POINTS:
            continue
        looks.append(DopplerLook(int(s), los[mine][inlying, :2].mean(axis=0), float(r[inlying].mean()),
                                 int(inlying.sum())))
    return tuple(looks)


@dataclass(frozen=True)
class Person:
    """One cluster judged to be a person."""

    separation_m: float           # its nearest point to the nearest capsule surface
    closest_point: np.ndarray     # (3,) that point, base frame
    closest_range_m: float        # that point's distance from the module that saw it (for Z_d)
    closest_slot: int
    nearest_link: str             # the capsule it is nearest to
    approach_speed_mps: float     # fastest approach among its points (0 when all recede)
    points: int
    centroid: np.ndarray          # (3,)
    xyz: np.ndarray               # (points, 3) the cluster, base frame
    unseen_s: float = 0.0         # > 0: not seen for this long, kept where it was last seen (`PersonMemory`)
    median_approach_mps: float = 0.0   # the median approach among its points (0 when most recede): the body's
    held: bool = False            # held by the restart interlock (`hil.safety.interlock`): lost, not cleared
    # (slot, points) for each slot whose points make it up (which frames saw it: `PersonMemory`'s confirmation)
    slot_points: tuple[tuple[int, int], ...] = ()
    doppler: tuple[DopplerLook, ...] = ()   # one per module that saw the body (`doppler_looks`)

    def summary(self) -> dict[str, object]:
        out: dict[str, object] = {
            "separation_m": round(self.separation_m, 4), "closest_point": np.round(self.closest_point, 4).tolist(),
            "closest_range_m": round(self.closest_range_m, 4), "slot": self.closest_slot, "link": self.nearest_link,
            "approach_mps": round(self.approach_speed_mps, 4), "points": self.points,
        }
        if self.unseen_s:
            out["unseen_s"] = round(self.unseen_s, 4)
        if self.held:
            out["held"] = True
        return out


@dataclass(frozen=True)
class Detection:
    """The persons found and what each stage removed."""

    persons: tuple[Person, ...]
    points_in: int = 0
    gated_snr: int = 0
    gated_speed: int = 0
    gated_range: int = 0
    arm_points: int = 0
    clutter_points: int = 0

    def counts(self) -> dict[str, int]:
        return {"in": self.points_in, "snr": self.gated_snr, "speed": self.gated_speed, "range": self.gated_range,
                "arm": self.arm_points, "clutter": self.clutter_points, "persons": len(self.persons)}


class PersonDetector:
    """Finds persons with the thresholds of the safety config's `[person]` and `[radar]` sections."""

    def __init__(self, person: PersonConfig, radar: RadarConfig) -> None:
        self.person = person
        self.radar = radar

    def detect(self, cloud: PointCloud, pose: ArmPose) -> Detection:
        n = len(cloud)
        if n == 0:
            return Detection((), 0)
        weak = cloud.snr_db < self.radar.min_snr_db          # NaN (no side info) compares False: kept
        fast = ~weak & (np.abs(cloud.radial_mps) > self.radar.max_point_speed_mps)
        far = ~weak & ~fast & ((cloud.range_m > self.radar.max_range_m) | in_near_field(cloud, self.radar.near_field_m))
        keep = ~(weak | fast | far)
        idx = np.flatnonzero(keep)
        dist, link = pose.distances(cloud.xyz[idx])
        on_arm = dist <= self.person.self_margin_m
        idx, dist, link = idx[~on_arm], dist[~on_arm], link[~on_arm]
        counts = dict(points_in=n, gated_snr=int(weak.sum()), gated_speed=int(fast.sum()),
                      gated_range=int(far.sum()), arm_points=int(on_arm.sum()))
        if not len(idx):
            return Detection((), **counts)
        labels = cluster_labels(cloud.xyz[idx], self.person.cluster_radius_m)
        sizes = np.bincount(labels)
        big = sizes[labels] >= self.person.min_points
        counts["clutter_points"] = int((~big).sum())
        idx, dist, link, labels = idx[big], dist[big], link[big], labels[big]
        if not len(idx):
            return Detection((), **counts)
        # One body stands on the floor: clusters that pass as persons and overlap seen from above (a walker's feet
        # and shins apart from the torso, the points between too sparse to chain in 3D) are one person, not a
        # second one whose few-point centroid jumps and gives its track a walking speed it does not have.
        if labels.max() != labels.min():
            labels = cluster_labels(cloud.xyz[idx, :2], self.person.cluster_radius_m)
        # Nearest point of each cluster: sort by (cluster, distance), take each cluster's first row.
        order = np.lexsort((dist, labels))
        sorted_labels = labels[order]
        firsts = order[np.flatnonzero(np.r_[True, sorted_labels[1:] != sorted_labels[:-1]])]
        clusters = labels[firsts]
        approach = np.zeros(labels.max() + 1)
        np.maximum.at(approach, labels, -cloud.radial_mps[idx])
        members = np.bincount(labels, minlength=labels.max() + 1)
        sums = np.stack([np.bincount(labels, weights=cloud.xyz[idx, k], minlength=len(members)) for k in range(3)],
                        axis=1)
        members_xyz = np.split(cloud.xyz[idx[np.argsort(labels, kind="stable")]], np.cumsum(members)[:-1])
        persons = []
        by_label = np.argsort(labels, kind="stable")
        closing = np.split(-cloud.radial_mps[idx[by_label]], np.cumsum(members)[:-1])
        seen_by = np.split(cloud.slot[idx[by_label]], np.cumsum(members)[:-1])
        sight = np.split(cloud.los[idx[by_label]], np.cumsum(members)[:-1])
        for row, c in zip(firsts, clusters, strict=True):
            point = idx[row]
            persons.append(Person(
                separation_m=float(dist[row]),
                closest_point=cloud.xyz[point].copy(),
                closest_range_m=float(cloud.range_m[point]),
                closest_slot=int(cloud.slot[point]),
                nearest_link=pose.names[link[row]],
                approach_speed_mps=float(max(0.0, approach[c])),
                points=int(members[c]),
                centroid=sums[c] / members[c],
                xyz=members_xyz[c],
                median_approach_mps=float(max(0.0, np.median(closing[c]))),
                slot_points=tuple((int(v), int(n)) for v, n in zip(*np.unique(seen_by[c], return_counts=True),
                                                                  strict=True)),
                doppler=doppler_looks(seen_by[c], sight[c], -closing[c]),
            ))
        persons.sort(key=lambda p: p.separation_m)
        return Detection(tuple(persons), **counts)


@dataclass(frozen=True)
class Sighting:
    """A person as last seen: when, and whether nobody else was seen or remembered beside them then (`alone`: a
    cluster split off another person's body is not a person of its own when it drops out)."""

    t: float
    person: Person
    alone: bool


@dataclass(frozen=True)
class _Candidate:
    """A cluster seen in one measurement, not yet confirmed (`frames`: each slot that showed it, with its frame's
    arrival)."""

    t: float
    person: Person
    frames: frozenset[tuple[int, float | int | None]]


class PersonMemory:
    """Keeps a person who vanishes where they were last seen, for `hold_s`.

    A person standing still gives a radar with clutterRemoval little to see (their sway and breathing, frame by
    frame), and one turning away or hidden behind another gives nothing for a while. Without a memory, the zone looks
    clear the moment they drop out of every frame. So each person found is remembered with its points. A remembered
    person still counts, re-judged against the arm as it is now, until it is seen again (a person found within
    `cluster_radius_m` plus `speed_mps` times the time unseen of where it was; each person found accounts for one
    remembered person, the nearest first, so a walker seen all along never stands for someone else; a cluster last
    seen beside another, or one within two cluster radii of a person found now on the floor, is one body's and found
    again with it) or `hold_s` has
    passed since it was last seen. Someone seen walking out was last seen outside the zone, so remembering them
    costs nothing. A remembered person's approach speed is 0 (one the radars cannot see is standing still), so the
    distance formula's walking-speed floor applies to them.

    Time is not evidence that a person has gone: the persons forgotten at an update are `expired` (as last seen),
    for the restart interlock (`hil.safety.interlock`) to hold, and the persons found that account for nobody
    remembered are `new`.

    With `confirm_within_s` > 0, a cluster that accounts for nobody remembered is a person only once a second
    measurement shows it: a cluster again where it could be by then (the same reach as above), within
    `confirm_within_s`, with at least `confirm_points` of its points from frames its first sighting did not hold
    (`measurement`: which frame of each slot the fused cloud holds; one module's frame stays in it until its next,
    so the old points alone never confirm). Until then it is a `candidate`: not present, not remembered, never
    held. Each module's CFAR lets weak detections through at random cells, and now and then four of them chain into a
    one-frame "person" beside the arm (three from one module and one from its neighbour, SNR 16-17 dB, at rest:
    seen in the empty cell of the scenario world); a person is there in the next frame too. What waiting costs is one more
    frame of the slowest module before a person first seen counts (`hil.safety.assessment`'s sensing ceiling
    counts it), and nothing for a person already known: a remembered one found again counts at once."""

    def __init__(self, hold_s: float, cluster_radius_m: float, speed_mps: float, *,
                 confirm_within_s: float = 0.0, confirm_points: int = 1) -> None:
        self.hold_s = hold_s
        self.cluster_radius_m = cluster_radius_m
        self.speed_mps = speed_mps
        self.confirm_within_s = confirm_within_s
        self.confirm_points = confirm_points
        self._kept: list[Sighting] = []
        self._candidates: list[_Candidate] = []
        self._updated_at: float | None = None
        self._updates = 0
        self.expired: tuple[Sighting, ...] = ()      # forgotten at the last update, as last seen
        self.new: tuple[Person, ...] = ()            # found at the last update, accounting for nobody remembered
        self.candidates: tuple[Person, ...] = ()     # found at the last update, not yet confirmed

    def update(self, now: float, seen: tuple[Person, ...], pose: ArmPose,
               measurement: Mapping[int, float | None] | None = None) -> tuple[Person, ...]:
        """The persons `seen` now (less the candidates not yet confirmed), followed by the remembered ones not seen
        again, re-judged against `pose`. `measurement` names the frame of each slot in the cloud `seen` came from (its
        arrival time; None: every update is a new measurement)."""
        self._updates += 1
        expired: list[Sighting] = []
        live: list[Sighting] = []
        for k in self._kept:
            (expired if max(now - k.t, 0.0) >= self.hold_s else live).append(k)
        # a tick may carry a `now` a little older than the frame that saw them: ages are never negative
        pairs = sorted(
            (d, i, j) for i, k in enumerate(live) for j, p in enumerate(seen)
            if (d := float(np.linalg.norm(p.centroid - k.person.centroid)))
            <= self.cluster_radius_m + self.speed_mps * max(now - k.t, 0.0))
        found_again: set[int] = set()
        accounted: set[int] = set()
        for _, i, j in pairs:
            if i not in found_again and j not in accounted:
                found_again.add(i)
                accounted.add(j)
        # a cluster split off another person's body (not alone when last seen), or any remembered one beside a person
        # found now on the floor (a head or a few points of a leg, whose centroid lies far above or below the
        # body's), is that body found again
        near = 2 * self.cluster_radius_m
        found_again.update(i for _, i, _ in pairs if not live[i].alone)
        found_again.update(i for i, k in enumerate(live)
                           if any(_floor_distance(p, k.person) <= near for p in seen))
        remembered = [(k, self._rejudged(k.person, max(now - k.t, 1e-6), pose))      # unseen_s > 0: remembered
                      for i, k in enumerate(live) if i not in found_again]
        if self.confirm_within_s > 0:
            beside = {j for j, p in enumerate(seen) for k in live if _floor_distance(p, k.person) <= near}
            unknown = [j for j in range(len(seen)) if j not in accounted and j not in beside]
            confirmed = self._confirm(now, [seen[j] for j in unknown], measurement)
            waiting = {j for j, ok in zip(unknown, confirmed, strict=True) if not ok}
            self.candidates = tuple(seen[j] for j in sorted(waiting))
            seen = tuple(p for j, p in enumerate(seen) if j not in waiting)
            accounted = {j - sum(1 for w in waiting if w < j) for j in accounted}
        around = seen + tuple(r for _, r in remembered)
        self._kept = [k for k, _ in remembered] + [Sighting(now, p, self._alone(p, around)) for p in seen]
        self._updated_at = now
        self.expired = tuple(expired)
        self.new = tuple(p for j, p in enumerate(seen) if j not in accounted)
        return seen + tuple(sorted((r for _, r in remembered), key=lambda p: p.separation_m))

    def _confirm(self, now: float, unknown: list[Person],
                 measurement: Mapping[int, float | None] | None) -> list[bool]:
        """Which of the clusters that account for nobody known a second measurement confirms; the others become
        (or stay) candidates, each first sighting kept until `confirm_within_s` has passed."""
        self._candidates = [c for c in self._candidates if now - c.t <= self.confirm_within_s]
        out = []
        for p in unknown:
            frames = {s: (s, measurement.get(s) if measurement is not None else -self._updates)
                      for s, _ in p.slot_points}
            near = [c for c in self._candidates if float(np.linalg.norm(p.centroid - c.person.centroid))
                    <= self.cluster_radius_m + self.speed_mps * max(now - c.t, 0.0)]
            match = next((c for c in near
                          if sum(n for s, n in p.slot_points if frames[s] not in c.frames) >= self.confirm_points),
                         None)
            out.append(match is not None)
            if match is not None:
                self._candidates.remove(match)
            elif not near:
                self._candidates.append(_Candidate(now, p, frozenset(frames.values())))
        return out

    def next_expiry(self) -> float | None:
        """When the first person remembered but not seen at the last update is forgotten."""
        times = [k.t + self.hold_s for k in self._kept if k.t != self._updated_at]
        return min(times) if times else None

    def _alone(self, person: Person, around: tuple[Person, ...]) -> bool:
        """No other person found or remembered within two cluster radii of this one on the floor (one body split in
        two: a few points off a body the frame barely showed)."""
        return not any(p is not person and _floor_distance(p, person) <= 2 * self.cluster_radius_m for p in around)

    @staticmethod
    def _rejudged(person: Person, unseen_s: float, pose: ArmPose) -> Person:
        return rejudged(person, unseen_s, pose)


def _floor_distance(a: Person, b: Person) -> float:
    return float(np.hypot(*(a.centroid - b.centroid)[:2]))


def rejudged(person: Person, unseen_s: float, pose: ArmPose, *, held: bool = False) -> Person:
    """A person unseen for `unseen_s` where last seen (`person`, with its points), judged against the arm as `pose`
    has it: standing still (approach 0)."""
    dist, link = pose.distances(person.xyz)
    row = int(np.argmin(dist))
    return replace(person, separation_m=float(max(dist[row], 0.0)), closest_point=person.xyz[row].copy(),
                   nearest_link=pose.names[link[row]], approach_speed_mps=0.0, median_approach_mps=0.0,
                   unseen_s=unseen_s, held=held)


def in_near_field(cloud: PointCloud, near_field_m: float) -> np.ndarray:
    """Which points lie closer than `near_field_m` to the module that saw them: the antenna's leakage, not a person
    (`[radar] near_field_m` says why that is safe)."""
    return cloud.range_m < near_field_m


def cluster_labels(xyz: np.ndarray, radius_m: float) -> np.ndarray:
    """Connected components of the graph joining points closer than `radius_m` (single linkage); (N,) labels
    0..k-1. Union-find over the k-d tree's pairs, vectorised: each round hooks every pair's higher root under the
    lower one, then compresses paths; parents only ever decrease, so it ends with one root per component."""
    n = len(xyz)
    parent = np.arange(n)
    pairs = cKDTree(xyz).query_pairs(radius_m, output_type="ndarray") if n > 1 else np.empty((0, 2), int)
    a, b = pairs[:, 0], pairs[:, 1]
    while len(a):
        ra, rb = parent[a], parent[b]
        differ = ra != rb
        if not differ.any():
            break
        np.minimum.at(parent, np.maximum(ra, rb)[differ], np.minimum(ra, rb)[differ])
        while True:
            grand = parent[parent]
            if np.array_equal(grand, parent):
                break
            parent = grand
    return np.unique(parent, return_inverse=True)[1]
