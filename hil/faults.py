"""The one fault-injection protocol every emulator offers: named faults in a registry, `inject(name, **params)`
returning a record of what was started, and `clear()`, which lifts every fault the emulator holds.

An emulator keeps a `FaultRegistry` of handlers, one per fault name, each taking the fault's parameters as keywords
and returning what it did (a dict, possibly empty). `FaultRegistry.inject` refuses an unknown name or a parameter
the handler does not take with one `InputError` that names the emulator, the fault and the faults it knows, so a
scenario's typo fails at once instead of injecting nothing. Devices with several units (six radar modules, the
sequencer's channels) take the unit as a parameter (`slot=`, `channel=`), so every caller uses the same call.
"""

from __future__ import annotations

import inspect
import time
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol

from hil.errors import InputError

Handler = Callable[..., "Mapping[str, Any] | None"]


@dataclass(frozen=True)
class Injected:
    """A fault that took effect: its name and parameters, where, when (`time.monotonic()`, comparable across the
    processes of one host) and what the emulator reports of it (`detail`)."""

    name: str
    where: str
    params: Mapping[str, Any] = field(default_factory=dict)
    t: float = 0.0
    detail: Mapping[str, Any] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        """The record as JSON-ready data (what crosses a process or network boundary)."""
        return {"name": self.name, "where": self.where, "params": dict(self.params), "t": self.t,
                "detail": dict(self.detail)}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Injected:
        return cls(str(data["name"]), str(data["where"]), dict(data.get("params", {})), float(data.get("t", 0.0)),
                   dict(data.get("detail", {})))


class FaultInjector(Protocol):
    """What the scenarios and the tests inject faults through, whichever emulator is behind it."""

    def inject(self, name: str, /, **params: Any) -> Injected: ...

    def clear(self) -> None: ...


class FaultRegistry:
    """The named faults of one emulator (`where` names it in records and errors)."""

    def __init__(self, where: str, handlers: Mapping[str, Handler] | None = None) -> None:
        self.where = where
        self._handlers: dict[str, Handler] = dict(handlers or {})

    def register(self, name: str, handler: Handler) -> None:
        if name in self._handlers:
            raise ValueError(f"{self.where}: fault {name!r} registered twice")
        self._handlers[name] = handler

    def __contains__(self, name: object) -> bool:
        return name in self._handlers

    def __iter__(self) -> Iterator[str]:
        return iter(self._handlers)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(self._handlers)

    def check(self, name: str, params: Mapping[str, Any]) -> Handler:
        """The handler for `name`, once `params` fit its signature; an `InputError` saying why not otherwise."""
        handler = self._handlers.get(name)
        if handler is None:
            raise InputError(f"unknown fault {name!r}; known: {', '.join(self._handlers) or 'none'}",
                             path=self.where)
        taken = {p.name: p for p in inspect.signature(handler).parameters.values()
                 if p.kind in (p.KEYWORD_ONLY, p.POSITIONAL_OR_KEYWORD)}
        extra = sorted(set(params) - set(taken))
        if extra:
            raise InputError(f"fault {name!r} takes no parameter {', '.join(extra)} "
                             f"(parameters: {', '.join(taken) or 'none'})", path=self.where)
        missing = [n for n, p in taken.items() if p.default is p.empty and n not in params]
        if missing:
            raise InputError(f"fault {name!r} needs {', '.join(missing)}", path=self.where)
        return handler

    def inject(self, name: str, /, **params: Any) -> Injected:
        handler = self.check(name, params)
        t = time.monotonic()
        detail = handler(**params) or {}
        return Injected(name, self.where, dict(params), t, dict(detail))
