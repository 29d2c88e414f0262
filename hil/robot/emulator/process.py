"""Start and stop the UR controller emulator as a subprocess, wait until it listens, and drive its control channel.

The emulator is `python -m hil.robot.emulator --control ...`: it prints a `listening` JSON line once every port is
bound, answers JSON requests on stdin, and exits when stdin closes, so it never outlives this process. ur_rtde's
ports are fixed (30004, 29999, 30003), so parallel emulators differ by loopback address: `host=None` picks a free
one in 127.64.0.0/10 and retries if another process takes it first.
"""

from __future__ import annotations

import itertools
import json
import os
import queue
import random
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from hil.errors import BringUpError, DeviceError, DeviceTimeout
from hil.faults import Injected
from hil.logfiles import LogLimits
from hil.robot.emulator.config import EmulatorConfig

START_TIMEOUT_S = 20.0
REQUEST_TIMEOUT_S = 10.0
_ATTEMPTS = 8


def free_loopback_host(ports: tuple[int, ...] = (30004, 29999, 30003, 30002), rng: random.Random | None = None) -> str:
    """A loopback address on which every port in `ports` is free right now."""
    rng = rng or random.Random(os.getpid() ^ time.monotonic_ns())
    for _ in range(200):
        host = f"127.{rng.randrange(64, 128)}.{rng.randrange(0, 256)}.{rng.randrange(1, 255)}"
        if all(_port_free(host, p) for p in ports):
            return host
    raise BringUpError("no loopback address with the UR ports free (tried 200)")


def _port_free(host: str, port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((host, port))
        except OSError:
            return False
    return True


class EmulatorProcess:
    """One emulated controller in a child process."""

    def __init__(self, host: str | None = None, *, series: str = "e", log_path: str | Path | None = None,
                 log_decimation: int = 1, local_control: bool = False, unlock_after_s: float | None = None,
                 config: EmulatorConfig | None = None, can: bool = False, can_log: str | Path | None = None,
                 safeguard_reset: str | None = None, can_timing: tuple[int, int] | None = None,
                 realtime: str = "normal", log_limits: LogLimits | None = None) -> None:
        base = config or EmulatorConfig()
        self.can = can
        self.can_log = can_log
        self.can_channel: str | None = None         # the emulated slcan adapter's pty (with can=True)
        self.can_timing = can_timing                 # (SCT ms, SRVT ms) of the emulated module; None: the defaults
        self.safeguard_reset = safeguard_reset or base.safety_inputs.reset
        self._fixed_host = host
        self.host = host or base.host
        self.series = series
        self.log_path = Path(log_path) if log_path else None
        self.log_decimation = log_decimation
        self.log_limits = log_limits or base.log_limits
        self.local_control = local_control
        self.unlock_after_s = base.unlock_after_s if unlock_after_s is None else unlock_after_s
        self.realtime = realtime             # every emulator thread's scheduling (`hil.realtime`)
        self.ports = {"rtde": base.rtde_port, "dashboard": base.dashboard_port, "script": base.script_port,
                      "secondary": base.secondary_port}
        self._proc: subprocess.Popen[str] | None = None
        self._replies: dict[int, queue.Queue[dict[str, Any]]] = {}
        self._ids = itertools.count(1)
        self._lock = threading.Lock()
        self._listening: queue.Queue[dict[str, Any]] = queue.Queue()
        self._stderr_tail: list[str] = []

    # ---- life cycle ------------------------------------------------------------------------------------------

    def start(self) -> EmulatorProcess:
        """Start the emulator and return once it listens; BringUpError with its stderr if it cannot."""
        for _ in range(_ATTEMPTS):
            if self._fixed_host is None:
                self.host = free_loopback_host(tuple(p for p in self.ports.values() if p))
            if self._launch():
                return self
            if self._fixed_host is not None or "in use" not in self._stderr():
                break
        raise BringUpError(f"the UR emulator did not start: {self._stderr() or 'no output'}", where=self.host)

    def _launch(self) -> bool:
        cmd = [sys.executable, "-m", "hil.robot.emulator", "--control", "--host", self.host, "--series", self.series,
               "--rtde-port", str(self.ports["rtde"]), "--dashboard-port", str(self.ports["dashboard"]),
               "--script-port", str(self.ports["script"]), "--secondary-port", str(self.ports["secondary"]),
               "--log-decimation", str(self.log_decimation), "--unlock-after-s", str(self.unlock_after_s)]
        if self.log_path is not None:
            cmd += ["--log", str(self.log_path), *self.log_limits.args()]
        if self.local_control:
            cmd.append("--local-control")
        if self.realtime != "normal":
            cmd += ["--realtime", self.realtime]
        cmd += ["--safeguard-reset", self.safeguard_reset]
        if self.can:
            cmd.append("--can")
            if self.can_log is not None:
                cmd += ["--can-log", str(self.can_log)]
            if self.can_timing is not None:
                cmd += ["--can-sct-ms", str(self.can_timing[0]), "--can-srvt-ms", str(self.can_timing[1])]
        self._stderr_tail = []
        self._listening = queue.Queue()
        self._proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                      text=True, bufsize=1)
        threading.Thread(target=self._read_stdout, args=(self._proc,), daemon=True).start()
        stderr = threading.Thread(target=self._read_stderr, args=(self._proc,), daemon=True)
        stderr.start()
        try:
            listening = self._listening.get(timeout=START_TIMEOUT_S)
            if listening:
                self.can_channel = listening.get("can_channel")
                return True
        except queue.Empty:
            pass
        self._kill()
        stderr.join(timeout=2.0)
        return False

    def _read_stdout(self, proc: subprocess.Popen[str]) -> None:
        assert proc.stdout is not None
        for line in proc.stdout:
            try:
                item = json.loads(line)
            except json.JSONDecodeError:
                continue
            if item.get("event") == "listening":
                self._listening.put(item)
            elif "id" in item:
                with self._lock:
                    waiting = self._replies.get(item["id"])
                if waiting is not None:
                    waiting.put(item)
        self._listening.put({})           # the process ended: wake a waiting start()

    def _read_stderr(self, proc: subprocess.Popen[str]) -> None:
        assert proc.stderr is not None
        for line in proc.stderr:
            self._stderr_tail = (self._stderr_tail + [line.rstrip()])[-20:]

    def _stderr(self) -> str:
        return " | ".join(self._stderr_tail)

    @property
    def running(self) -> bool:
        return self._proc is not None and self._proc.poll() is None

    @property
    def pid(self) -> int | None:
        return None if self._proc is None else self._proc.pid

    def stop(self, timeout_s: float = 5.0) -> None:
        """Ask the emulator to quit (closing its stdin); kill it if it does not."""
        proc, self._proc = self._proc, None
        if proc is None:
            return
        try:
            if proc.stdin is not None:
                proc.stdin.close()
        except OSError:
            pass
        try:
            proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=timeout_s)

    def _kill(self) -> None:
        proc, self._proc = self._proc, None
        if proc is not None and proc.poll() is None:
            proc.kill()
            proc.wait(timeout=5.0)

    def __enter__(self) -> EmulatorProcess:
        return self.start() if not self.running else self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # ---- control channel -------------------------------------------------------------------------------------

    def request(self, op: str, timeout_s: float = REQUEST_TIMEOUT_S, **args: Any) -> dict[str, Any]:
        """Send one control request and return its result; DeviceError if the emulator refuses it."""
        proc = self._proc
        if proc is None or proc.stdin is None or proc.poll() is not None:
            raise DeviceError(f"the emulator is not running (op {op!r}); stderr: {self._stderr()}", where=self.host)
        ident = next(self._ids)
        box: queue.Queue[dict[str, Any]] = queue.Queue()
        with self._lock:
            self._replies[ident] = box
        try:
            proc.stdin.write(json.dumps({"id": ident, "op": op, **args}) + "\n")
            proc.stdin.flush()
            reply = box.get(timeout=timeout_s)
        except queue.Empty:
            raise DeviceTimeout(f"no reply to {op!r} within {timeout_s} s", where=self.host) from None
        finally:
            with self._lock:
                self._replies.pop(ident, None)
        if not reply.get("ok"):
            raise DeviceError(reply.get("error", "refused"), where=self.host)
        return reply.get("result", {})

    def inject(self, name: str, /, **params: Any) -> Injected:
        """Start one of the controller's faults (`hil.robot.emulator.controller`): `stall` (seconds: no RTDE data
        packages, the controller keeps running), `drop` (servers: close the connections of "rtde", "dashboard",
        "script"; all by default), `refuse_script` / `accept_script`, `protective_stop`, `emergency_stop`
        (system: bool). DeviceError if the emulator refuses it (an unknown fault or parameter)."""
        return Injected.from_dict(self.request("inject", name=name, params=params))

    def clear(self) -> None:
        """End a stall and open the script ports again; stops stay until they are unlocked or released."""
        self.request("clear")

    def release_emergency_stop(self) -> bool:
        return self.request("release_emergency_stop")["released"]

    def set_q(self, q: Sequence[float]) -> None:
        self.request("set_q", q=list(q))

    def state(self) -> dict[str, Any]:
        return self.request("state")

    def safety_inputs(self, **levels: bool) -> dict[str, Any]:
        """Drive the safety input lines by hand (safeguard_a/b, reduced_a/b, reset); returns their state."""
        return self.request("safety_inputs", **levels)

    def safety_state(self) -> dict[str, Any]:
        return self.request("safety_state")

    def can_fault(self, name: str, /, **params: Any) -> Injected:
        """Start a fault in the emulated CAN network (`hil.can.emulator.faults`); needs can=True."""
        return Injected.from_dict(self.request("can_fault", name=name, params=params))

    def can_state(self) -> dict[str, Any]:
        return self.request("can_state")

    def can_clear(self) -> dict[str, Any]:
        """Lift the CAN faults (`hil.can.emulator.network.CanNetwork.clear`)."""
        return self.request("can_clear")
