"""Design checks of a board description: power budget, boot inrush, hub ports, port power, USB ids, crystal, coverage.

Each check reads only the board file and returns a `Check`: a name, a status (pass, warn, fail), a one-line detail
that gives the numbers behind the verdict, and the figures themselves for `--json`. Fail means the board as described
breaks a limit; warn means it holds with less than `HEADROOM` to spare or rests on an unverified figure.

The power model: the 5 V supply feeds the radar modules through the sequencer's switches; the hub and the
sequencer also hang on the ring's one USB-C cable, which carries everything.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from hil.board import Board
from hil.coverage import azimuth_coverage, ring_plane_points, seen_by

STATUSES = ("pass", "warn", "fail")
HEADROOM = 0.05                  # a load within 5 % of its limit passes only with a warning
USB_FULL_SPEED_PPM = 2500.0      # USB 2.0 full speed: 12 Mb/s +-0.25 %
PULL_WARN_FRACTION = 0.1         # a pull beyond a tenth of the USB tolerance deserves a look
FAR_FIELD_M = 1000.0             # where the modules' 50 mm offsets from the ring centre no longer matter
COVERAGE_STEP_DEG = 0.5


@dataclass(frozen=True)
class Check:
    name: str
    status: str                  # "pass", "warn" or "fail"
    detail: str
    data: dict[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        return {"name": self.name, "status": self.status, "detail": self.detail, **self.data}


def _against(load_a: float, limit_a: float) -> str:
    if load_a > limit_a:
        return "fail"
    return "warn" if load_a > limit_a * (1 - HEADROOM) else "pass"


def _worst(*statuses: str) -> str:
    return max(statuses, key=STATUSES.index)


def power_budget(board: Board) -> Check:
    """All modules at their peak draw against the supply, and everything on the cable against the cable."""
    p, n = board.power, len(board.slots)
    modules_a = n * p.module_peak_a
    cable_a = modules_a + p.hub_a + p.sequencer_a
    status = _worst(_against(modules_a, p.supply_limit_a), _against(cable_a, p.cable_limit_a))
    detail = (
        f"{n} modules at peak {p.module_peak_a:.2f} A = {modules_a:.2f} A of the {p.supply_limit_a:.2f} A supply"
        f" ({_margin(modules_a, p.supply_limit_a)}); with hub and sequencer {cable_a:.2f} A of the"
        f" {p.cable_limit_a:.2f} A cable ({_margin(cable_a, p.cable_limit_a)}); typical"
        f" {n * p.module_typical_a:.2f} A, {n * p.module_peak_a * p.input_v:.1f} W at peak"
    )
    return Check("power budget", status, detail, {
        "modules_peak_a": round(modules_a, 4), "supply_limit_a": p.supply_limit_a,
        "cable_a": round(cable_a, 4), "cable_limit_a": p.cable_limit_a,
        "modules_typical_a": round(n * p.module_typical_a, 4),
    })


def boot_inrush(board: Board) -> Check:
    """One module booting at a time: the booted ones idle at typical draw while the next is in its transient.

    Also says what booting all at once would draw, and what recovering one module while the others stream at peak
    draws; and that the settle time between two power-ons outlasts one transient.
    """
    p, t, n = board.power, board.timing, len(board.slots)
    sequenced_a = (n - 1) * p.module_typical_a + p.module_inrush_a
    all_at_once_a = n * p.module_inrush_a
    recovery_a = (n - 1) * p.module_peak_a + p.module_inrush_a
    status = _against(sequenced_a, p.supply_limit_a)
    notes = [
        f"one at a time: at most {sequenced_a:.2f} A ({n - 1} booted at {p.module_typical_a:.2f} A + one inrush"
        f" {p.module_inrush_a:.2f} A) of the {p.supply_limit_a:.2f} A supply ({_margin(sequenced_a, p.supply_limit_a)})",
        f"all at once would be {all_at_once_a:.2f} A",
    ]
    if recovery_a > p.supply_limit_a:
        status = _worst(status, "warn")
        notes.append(
            f"recovering one module while {n - 1} stream at peak needs {recovery_a:.2f} A, over the supply:"
            " stop streaming before power-cycling a module"
        )
    if t.dwell_s < p.module_inrush_s:
        status = "fail"
        notes.append(
            f"the settle time {t.dwell_s:.3f} s is shorter than a boot transient ({p.module_inrush_s:.3f} s):"
            " two modules would be in their transient at once"
        )
    else:
        notes.append(f"settle time {t.dwell_s:.3f} s outlasts a transient of {p.module_inrush_s:.3f} s")
    return Check("boot inrush", status, "; ".join(notes), {
        "sequenced_peak_a": round(sequenced_a, 4), "all_at_once_a": round(all_at_once_a, 4),
        "recovery_a": round(recovery_a, 4), "supply_limit_a": p.supply_limit_a,
        "dwell_s": t.dwell_s, "inrush_s": p.module_inrush_s,
    })


def hub_ports(board: Board) -> Check:
    """Every slot and the sequencer on a hub port of its own, no more devices than the hub has ports."""
    hub, seq = board.hub, board.sequencer
    devices = len(board.slots) + 1
    problems = []
    if devices > hub.ports:
        problems.append(f"{devices} devices ({len(board.slots)} modules + sequencer) on a {hub.ports}-port hub")
    by_port: dict[int, list[str]] = {}
    for s in board.slots:
        by_port.setdefault(s.hub_port, []).append(f"slot {s.index}")
    by_port.setdefault(seq.hub_port, []).append("the sequencer")
    for port, users in sorted(by_port.items()):
        if len(users) > 1:
            problems.append(f"port {port} is given to {' and '.join(users)}")
    mapping = ", ".join(f"slot {s.index} -> port {s.hub_port}" for s in board.slots)
    if problems:
        return Check("hub ports", "fail", "; ".join(problems), {"ports_used": devices, "ports": hub.ports})
    return Check(
        "hub ports", "pass",
        f"{devices} of {hub.ports} ports used: {mapping}, sequencer -> port {seq.hub_port}",
        {"ports_used": devices, "ports": hub.ports},
    )


def port_power(board: Board) -> Check:
    """Can hub port power reset one module (the fallback when the sequencer cannot)?"""
    hub = board.hub
    data = {"power_switching": hub.power_switching, "package": hub.package}
    if hub.power_switching == "per-port" and hub.package != "LQFP-64":
        return Check("port power", "fail", (
            f"the board says per-port power switching, but the {hub.model}'s individual power enables exist on the"
            f" LQFP-64 package only (this board: {hub.package})"), data)
    if hub.power_switching == "per-port":
        return Check("port power", "pass", (
            f"{hub.model} ({hub.package}) switches each port's power: a hung module can be reset through its hub"
            " port when the sequencer cannot"), data)
    what = "switches all ports together" if hub.power_switching == "ganged" else "cannot switch port power"
    return Check("port power", "warn", (
        f"{hub.model} ({hub.package}) {what}: only the sequencer can reset one module"), data)


def usb_identities(board: Board) -> Check:
    """Distinct VID:PIDs for the hub, the modules' bridge and the sequencer; unverified ones flagged."""
    ids = {"hub": board.hub.id, "radar": board.radar_usb.id, "sequencer": board.sequencer.id}
    text = {k: f"{v.vid:04x}:{v.pid:04x}" for k, v in ids.items()}
    data = {f"{k}_id": v for k, v in text.items()} | {"hub_pid_verified": board.hub.pid_verified}
    seen: dict[str, str] = {}
    for k, v in text.items():
        if v in seen:
            return Check("usb identities", "fail", f"the {k} and the {seen[v]} share {v}: discovery cannot tell them apart", data)
        seen[v] = k
    summary = f"hub {text['hub']}, {board.radar_usb.bridge} {text['radar']}, sequencer {text['sequencer']}"
    if not board.hub.pid_verified:
        return Check("usb identities", "warn", (
            f"{summary}; the hub's PID is an unverified placeholder: read it with `lsusb -d {board.hub.id.vid:04x}:`"
            " and set pid_verified"), data)
    return Check("usb identities", "pass", summary, data)


def crystal(board: Board) -> Check:
    """The sequencer crystal's load (C1*C2/(C1+C2) + stray) against its rated CL, and the pull against USB FS."""
    c = board.crystal
    load_pf = c.c1_pf * c.c2_pf / (c.c1_pf + c.c2_pf) + c.stray_pf
    delta_pf = load_pf - c.load_pf
    pull_ppm = -c.pullability_ppm_per_pf * delta_pf        # more load capacitance, lower frequency
    ideal_cap_pf = 2 * (c.load_pf - c.stray_pf)
    if abs(pull_ppm) > USB_FULL_SPEED_PPM:
        status = "fail"
    elif abs(pull_ppm) > PULL_WARN_FRACTION * USB_FULL_SPEED_PPM:
        status = "warn"
    else:
        status = "pass"
    detail = (
        f"{c.frequency_mhz:g} MHz crystal rated {c.load_pf:g} pF sees {load_pf:.1f} pF ({c.c1_pf:g} pF and"
        f" {c.c2_pf:g} pF in series + {c.stray_pf:g} pF stray): pulls {pull_ppm:+.0f} ppm at"
        f" {c.pullability_ppm_per_pf:g} ppm/pF, {'within' if status != 'fail' else 'outside'} USB full speed's"
        f" +-{USB_FULL_SPEED_PPM:.0f} ppm"
    )
    if abs(delta_pf) > 0.05:
        detail += (f"; caps of {ideal_cap_pf:.0f} pF would match" if ideal_cap_pf > 0
                   else "; the stray alone exceeds the rated load")
    return Check("crystal", status, detail, {
        "load_pf": round(load_pf, 3), "rated_load_pf": c.load_pf, "pull_ppm": round(pull_ppm, 1),
        "usb_tolerance_ppm": USB_FULL_SPEED_PPM, "matching_cap_pf": round(ideal_cap_pf, 2),
    })


def coverage(board: Board, range_m: float | None = None) -> Check:
    """Is every azimuth in the ring plane seen by at least two modules (so one may fail)? Where not, say so.

    At `range_m` from the ring's centre, or far away (where the modules' offsets from the centre vanish) when None;
    the detail also says from which range on the double coverage holds near the ring.
    """
    at_m = FAR_FIELD_M if range_m is None else range_m
    az, count = azimuth_coverage(board, at_m, step_deg=COVERAGE_STEP_DEG)
    _, points = ring_plane_points(board, at_m, COVERAGE_STEP_DEG)
    seers = seen_by(board, points)
    gaps = _spans(az, count < 2, lambda i: [int(s) for s in np.flatnonzero(seers[i])])
    double_from = _onset(board, 2)
    single_from = _onset(board, 1)
    fov = board.radar.fov_azimuth_deg
    where = "far from the ring" if range_m is None else f"at {range_m:g} m"
    near = (f"double coverage from {double_from:.2f} m out, single from {single_from:.2f} m"
            if double_from is not None else "no range gives double coverage")
    data = {"range_m": range_m, "fov_azimuth_deg": fov, "min_modules": int(count.min()),
            "double_coverage_from_m": None if double_from is None else round(double_from, 3),
            "single_coverage_from_m": None if single_from is None else round(single_from, 3),
            "gaps": gaps}
    if gaps:
        listed = "; ".join(
            f"{g['from_deg']:g}..{g['to_deg']:g} deg seen by {_slots_text(g['slots'])}" for g in gaps[:8]
        )
        more = f" (and {len(gaps) - 8} more spans)" if len(gaps) > 8 else ""
        return Check("coverage", "fail",
                     f"with a {fov:g} deg field of view, {where} not every azimuth is seen twice: {listed}{more}; {near}",
                     data)
    return Check("coverage", "pass",
                 f"with a {fov:g} deg field of view, every azimuth is seen by at least 2 modules {where}"
                 f" (at least {int(count.min())}); {near}", data)


def _spans(az: np.ndarray, bad: np.ndarray, who: Callable[[int], list[int]]) -> list[dict[str, Any]]:
    """Contiguous azimuth spans where `bad` holds (wrapping through 360), with the slots that see their middle."""
    if not bad.any():
        return []
    if bad.all():
        return [{"from_deg": 0.0, "to_deg": float(az[-1]), "width_deg": 360.0, "slots": who(0)}]
    n = len(az)
    start = int(np.flatnonzero(~bad)[0])          # begin at a good azimuth so no span is cut by the wrap
    spans, i = [], 0
    while i < n:
        k = (start + i) % n
        if bad[k]:
            j = i
            while j + 1 < n and bad[(start + j + 1) % n]:
                j += 1
            first, last = k, (start + j) % n
            middle = (start + (i + j) // 2) % n
            width = (j - i + 1) * float(az[1] - az[0])
            spans.append({"from_deg": float(az[first]), "to_deg": float(az[last]), "width_deg": width,
                          "slots": who(middle)})
            i = j + 1
        else:
            i += 1
    return sorted(spans, key=lambda s: s["from_deg"])


def _onset(board: Board, modules: int) -> float | None:
    """The smallest range from the centre beyond which every azimuth is seen by `modules` modules (bisection)."""
    def ok(r: float) -> bool:
        return bool(azimuth_coverage(board, r, step_deg=COVERAGE_STEP_DEG)[1].min() >= modules)

    lo, hi = board.ring.radius_m * 1.001, FAR_FIELD_M
    if not ok(hi):
        return None
    if ok(lo):
        return lo
    for _ in range(40):
        mid = (lo * hi) ** 0.5
        lo, hi = (lo, mid) if ok(mid) else (mid, hi)
        if hi - lo < 1e-3:
            break
    return hi


def _slots_text(slots: list[int]) -> str:
    if not slots:
        return "no module"
    return ("slot " if len(slots) == 1 else "slots ") + ", ".join(str(s) for s in slots) + " only"


def _margin(load: float, limit: float) -> str:
    if load > limit:
        return f"{load - limit:.2f} A over"
    return f"{(limit - load) / limit:.0%} headroom"


CHECKS: tuple[Callable[[Board], Check], ...] = (
    power_budget, boot_inrush, hub_ports, port_power, usb_identities, crystal, coverage,
)


def run_checks(board: Board, *, coverage_range_m: float | None = None) -> list[Check]:
    """Every check, in a fixed order."""
    return [coverage(board, coverage_range_m) if c is coverage else c(board) for c in CHECKS]
