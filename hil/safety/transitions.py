"""The supervisor's state machine: one transition per mode, from an assessment and the timers to the next mode.

A transition takes the assessment (`hil.safety.assessment`), the time, the timers, the configuration and the slider
as last commanded, and returns a `Transition`: the next mode, the slider, the reason and the commands that get there.
It changes nothing but the timers it is given. The rules it follows are stated in `hil.safety.supervisor`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from hil.safety.assessment import Assessment
from hil.safety.commands import Command, CommandKind, Mode, Transition
from hil.safety.config import SafetyConfig


@dataclass
class Timers:
    """What the transitions keep between decisions: when each hold, stop, unlock, reset and kick happened, and which
    stop is in force. Times are monotonic seconds, None while there is nothing to time."""

    stopped_at: float | None = None      # the last stop began (None before the first: in STOP, the start-up hold)
    stop_seen_at: float | None = None    # the robot first reported the protective stop in force
    unlock_sent_at: float | None = None  # the last unlock, until the robot reports it has left the protective stop
    reset_sent_at: float | None = None   # the last SAFETY_RESET, until the robot reports NORMAL or REDUCED
    clear_since: float | None = None     # in STOP: the zone has been clear since (the resume's hold)
    raise_since: float | None = None     # moving: a higher fraction has been allowed since (the raise hold)
    raise_held: bool = False             # the raise hold was served since the last lowering: raises follow at once
    last_kick: float | None = None       # the last watchdog kick (from `start` on)
    protective: bool = False             # a protective stop was commanded or adopted and is not unlocked yet
    slider_stopped: bool = False         # the stop in force is the slider's alone (no protective stop to unlock)
    fault_stopped: bool = True           # the stop in force was made (or held) for a fault, not only for a person

    def unlock_allowed_at(self, unlock_delay_s: float) -> float:
        """When the robot takes an unlock: `unlock_delay_s` after it reported the stop (or after the stop began)."""
        seen = self.stop_seen_at if self.stop_seen_at is not None else self.stopped_at
        return max(seen or 0.0, self.stopped_at or 0.0) + unlock_delay_s


#: A mode's transition: (assessment, now, timers, configuration, the slider as last commanded) -> the transition.
ModeTransition = Callable[[Assessment, float, Timers, SafetyConfig, float], Transition]


def from_moving(a: Assessment, now: float, t: Timers, config: SafetyConfig, slider: float) -> Transition:
    """NORMAL and REDUCED (one rule: they differ only in the slider): STOP for a reason to stop, or by the slider
    when no fraction is left; else the slider follows what the separation allows."""
    if a.stop_reason is not None:
        return _stop(a, a.stop_reason, now, t, config)
    if a.allowed < config.modes.min_speed_fraction:
        return _scale_to_zero(a, now, t, slider)
    return _follow(a, now, t, config, slider)


def from_stop(a: Assessment, now: float, t: Timers, config: SafetyConfig, slider: float) -> Transition:
    """STOP, the start-up hold included: a reason to stop makes a slider stop a protective one and restarts the
    holds; else the resume, once the zone has stayed clear for its hold and the robot takes the unlock."""
    m = config.modes
    if a.stop_reason is not None:
        return _stop(a, a.stop_reason, now, t, config) if t.slider_stopped else _hold(a, a.stop_reason, t, slider)
    holding = not t.protective and t.stopped_at is None        # the start-up hold: nothing has stopped the arm
    stopped = "held" if holding else "stopped"
    if a.allowed_up < m.min_speed_fraction:
        t.clear_since = None
        return Transition(Mode.STOP, slider,
                          f"{stopped}; zone not clear: " + (a.limiting or "the minimum speed is not allowed"))
    if t.clear_since is None:
        t.clear_since = now
    hold_s = m.clear_hold_s if t.fault_stopped and not t.slider_stopped else m.raise_hold_s
    if now - t.clear_since < hold_s:
        return Transition(Mode.STOP, slider, f"{stopped}; waiting for the zone to stay clear")
    if t.protective and now < t.unlock_allowed_at(m.unlock_delay_s):
        return Transition(Mode.STOP, slider, f"{stopped}; waiting for the robot's unlock delay")
    why = ("start: every radar and the robot report, zone clear" if holding
           else f"resume: zone clear for {hold_s:g} s")
    return _resume(a, now, why + _why(a), t, config)


#: Each mode's transition.
TRANSITIONS: dict[Mode, ModeTransition] = {Mode.NORMAL: from_moving, Mode.REDUCED: from_moving, Mode.STOP: from_stop}


def _stop(a: Assessment, reason: str, now: float, t: Timers, config: SafetyConfig) -> Transition:
    """Stop: a protective stop on RTDE and the slider to 0; the stop's timers start afresh."""
    rtde = config.stop.rtde
    t.clear_since = t.raise_since = None
    t.raise_held = False
    t.protective, t.slider_stopped, t.fault_stopped = rtde, False, a.fault
    t.stopped_at, t.stop_seen_at, t.unlock_sent_at = now, None, None
    commands = (Command(CommandKind.PROTECTIVE_STOP),) if rtde else ()
    return Transition(Mode.STOP, 0.0, reason, (*commands, Command(CommandKind.SET_SPEED_FRACTION, 0.0)))


def _hold(a: Assessment, reason: str, t: Timers, slider: float) -> Transition:
    """A reason to stop while a stop that needs nothing more is in force: its holds restart, a fault is noted."""
    t.clear_since = t.raise_since = None
    t.raise_held = False
    t.fault_stopped = t.fault_stopped or a.fault
    return Transition(Mode.STOP, slider, reason)


def _scale_to_zero(a: Assessment, now: float, t: Timers, slider: float) -> Transition:
    """No fraction is left but the slider's ramp to 0 keeps S_p: STOP by the slider, no protective stop."""
    t.slider_stopped, t.stopped_at = True, now
    t.clear_since = t.raise_since = None
    t.raise_held = False
    return Transition(Mode.STOP, 0.0, f"speed scaled to 0: {a.limiting}", _slider(0.0, slider))


def _follow(a: Assessment, now: float, t: Timers, config: SafetyConfig, slider: float) -> Transition:
    """The slider follows the separation under the faults' cap: down at once, up after the raise hold."""
    m = config.modes
    target = max(min(a.allowed, a.cap), m.min_speed_fraction)
    target_up = min(a.allowed_up, a.cap)
    fraction = slider
    if target < fraction:
        fraction, t.raise_since, t.raise_held = target, None, False
    elif target_up > fraction:
        if _raise_due(now, t, m.raise_hold_s):
            fraction, t.raise_since, t.raise_held = target_up, None, True
    else:
        t.raise_since = None
    mode = Mode.NORMAL if fraction >= 1.0 else Mode.REDUCED
    if mode is Mode.NORMAL:
        reason = "clear"
    elif a.cap < 1.0 and a.cap <= a.allowed:
        reason = a.cap_reason or "capped"
    elif t.raise_since is not None:
        reason = f"separation allows {target_up:g}; holding {m.raise_hold_s:g} s before raising"
    else:
        reason = a.limiting or "reduced"
    return Transition(mode, fraction, reason, _slider(fraction, slider))


def _raise_due(now: float, t: Timers, raise_hold_s: float) -> bool:
    """Whether a higher fraction may be taken now: at once after a served hold, else once it has been allowed
    for `raise_hold_s` (the hold starts now if it is not running)."""
    if t.raise_held:
        return True
    if t.raise_since is None:
        t.raise_since = now
    return now - t.raise_since >= raise_hold_s


def _resume(a: Assessment, now: float, reason: str, t: Timers, config: SafetyConfig) -> Transition:
    """Leave STOP at the fastest fraction allowed (the minimum at least): the module's reset on CAN, the slider,
    then the unlock; the resume's own hold was the raise hold."""
    fraction = max(min(a.allowed, a.cap), config.modes.min_speed_fraction)
    commands = []
    if config.stop.can:            # before RUN is demanded: the pair that carries RUN has it
        commands.append(Command(CommandKind.SAFETY_RESET))
        t.reset_sent_at = now
    commands.append(Command(CommandKind.SET_SPEED_FRACTION, fraction))
    if t.protective:
        commands.append(Command(CommandKind.UNLOCK_PROTECTIVE_STOP))
        t.unlock_sent_at = now
    t.protective, t.slider_stopped, t.clear_since, t.raise_held = False, False, None, True
    return Transition(Mode.NORMAL if fraction >= 1.0 else Mode.REDUCED, fraction, reason, tuple(commands))


def _slider(fraction: float, slider: float) -> tuple[Command, ...]:
    """The slider command to reach `fraction` from `slider`: none when it is there already."""
    return () if fraction == slider else (Command(CommandKind.SET_SPEED_FRACTION, fraction),)


def _why(a: Assessment) -> str:
    if a.cap < 1.0 and a.cap <= a.allowed:
        return f" ({a.cap_reason})"
    return f" ({a.limiting})" if a.limiting else ""
