"""Small cfg texts for the validator's tests: the ring's default cfg without comments, and line edits on it."""

from __future__ import annotations

from hil.board import PROFILES_DIR
from hil.radar.check import CheckResult, check_text
from hil.radar.grammar import Firmware, tokenize
from hil.radar.rules import Finding

RING_CFG = PROFILES_DIR / "ring_ssm.cfg"
BASE = [line for line in RING_CFG.read_text().splitlines() if line and not line.startswith("%")]
BASE_68XX = [*BASE[:-1], "bpmCfg -1 0 0 1", BASE[-1]]


def edit(lines: list[str], *changes: str, drop: tuple[str, ...] = ()) -> list[str]:
    """Replace the first line of each change's command (same command word; same profile, chirp or direction
    where it has one) or insert it after the last line of that command (before sensorStart if none); drop lines
    whose command is in `drop`."""
    out = [line for line in lines if tokenize(line)[0] not in drop]
    for change in changes:
        key = _key(change)
        for i, line in enumerate(out):
            if _key(line) == key:
                out[i] = change
                break
        else:
            same = [i for i, line in enumerate(out) if tokenize(line)[0] == key[0]]
            out.insert(same[-1] + 1 if same else len(out) - 1, change)
    return out


def _key(line: str) -> tuple[str, ...]:
    tokens = tokenize(line)
    if tokens[0] in ("cfarCfg", "cfarFovCfg"):
        return tuple(tokens[:3])
    if tokens[0] in ("chirpCfg", "profileCfg"):
        return tuple(tokens[:2])
    return (tokens[0],)


def line_of(lines: list[str], prefix: str) -> int:
    """1-based number of the first line starting with `prefix`."""
    return next(i for i, line in enumerate(lines, start=1) if line.startswith(prefix))


def check(lines: list[str], firmware: Firmware = Firmware.XWR64XX_AOP, **options) -> CheckResult:
    return check_text("\n".join(lines) + "\n", firmware=firmware, **options)


def errors_at(result: CheckResult, line: int) -> list[Finding]:
    return [f for f in result.errors if f.line == line]
