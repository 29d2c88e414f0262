"""What `--rig` accepts for a labgrid place, beside a rig file's path.

    labgrid://HOST[:PORT]/PLACE[?wait=SECONDS]    a place on the coordinator at HOST:PORT (port 20408 by default)
    place:NAME[?wait=SECONDS]                     a place on the coordinator that LG_COORDINATOR names
    place:                                        the place LG_PLACE names, on LG_COORDINATOR
    place:+TOKEN   place:+                        the place a reservation allocated (its token, or LG_TOKEN)

The coordinator defaults to 127.0.0.1:20408, as labgrid's own tools do. `wait` is how long to wait for a place
someone else holds (0, the default: fail at once, naming the holder). This module only reads the text: it imports
no labgrid, so `hil --help` and a rig file's path stay cheap.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from urllib.parse import parse_qs, urlsplit

from hil.errors import InputError

DEFAULT_COORDINATOR = "127.0.0.1:20408"
DEFAULT_PORT = 20408
PREFIXES = ("labgrid://", "place:")
_NAME = re.compile(r"^\+?[A-Za-z0-9_.:-]*$")
FORMS = "labgrid://HOST[:PORT]/PLACE, place:NAME, place:+TOKEN (each with an optional ?wait=SECONDS)"


@dataclass(frozen=True)
class PlaceSpec:
    coordinator: str        # HOST:PORT
    place: str              # a place name, or "+TOKEN" for the place a reservation allocated
    wait_s: float = 0.0
    text: str = ""

    def __str__(self) -> str:
        return f"place {self.place} on {self.coordinator}"


def is_place(text: str | os.PathLike[str] | None) -> bool:
    return isinstance(text, str) and text.startswith(PREFIXES)


def parse_place(text: str) -> PlaceSpec:
    """Read a place spec; a malformed one raises `InputError` naming it and the forms it may take."""
    def bad(why: str) -> InputError:
        return InputError(f"{why}; a place is one of {FORMS}", path=text)

    body, _, query = text.partition("?")
    wait_s = 0.0
    if query:
        options = parse_qs(query, keep_blank_values=True, strict_parsing=False)
        unknown = sorted(set(options) - {"wait"})
        if unknown:
            raise bad(f"unknown option {unknown[0]!r} (only wait=SECONDS)")
        try:
            wait_s = float(options["wait"][-1])
        except (KeyError, ValueError):
            raise bad("wait must be a number of seconds") from None
        if not 0 <= wait_s <= 86400:
            raise bad("wait must be 0..86400 seconds")
    if body.startswith("labgrid://"):
        parts = urlsplit(body)
        try:
            host, port = parts.hostname, parts.port or DEFAULT_PORT
        except ValueError:
            raise bad("the coordinator's port must be a number") from None
        if not host:
            raise bad("no coordinator host")
        place = parts.path.lstrip("/")
        coordinator = f"{host}:{port}"
        if not place:
            raise bad("no place name after the coordinator")
    else:
        place = body[len("place:"):]
        coordinator = os.environ.get("LG_COORDINATOR") or DEFAULT_COORDINATOR
        if place == "":
            place = os.environ.get("LG_PLACE", "")
            if not place:
                raise bad("place: without a name needs LG_PLACE")
        elif place == "+":
            token = os.environ.get("LG_TOKEN", "")
            if not token:
                raise bad("place:+ needs LG_TOKEN (the token `labgrid-client reserve` printed)")
            place = "+" + token
    if not _NAME.match(place) or place in ("", "+"):
        raise bad(f"{place!r} is not a place name (letters, digits, _ . : -) or +TOKEN")
    return PlaceSpec(coordinator, place, wait_s, text)
