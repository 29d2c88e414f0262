"""A labgrid lab on loopback, once per module: a coordinator, an emulated bench host and its exporter, one place.

The bench host is `hil lab serve rigs/lab-emulated.toml --world DIR` (a UR emulator, the six modules riding its arm,
the emulated rig, each slot's ports over RFC 2217 from pyserial's PortManager, the sequencer over hidtcp, the
emulation service); its exporter configuration is `hil lab export`'s, and the place is made with the
`labgrid-client` lines that export prints. Every process is started on free ports and stopped at the end.
"""

from __future__ import annotations

import json
import os
import random
import shlex
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

from fixtures.waits import machine_load
from hil.lab.layout import Layout
from hil.lab.place import TIMEOUT_VARIABLE

REPO = Path(__file__).resolve().parents[2]
BIN = Path(sys.executable).parent
RIG = "rigs/lab-emulated.toml"
PLACE = "lab"
START_TIMEOUT_S = 60.0
LAB_COORDINATOR_TIMEOUT_S = 60.0


@dataclass
class Lab:
    coordinator: str            # HOST:PORT
    place: str
    base_port: int
    robot_host: str
    env: dict[str, str]
    out: Path

    @property
    def url(self) -> str:
        return f"labgrid://{self.coordinator}/{self.place}"

    def client(self, *args: str, check: bool = True, **env: str) -> subprocess.CompletedProcess[str]:
        done = subprocess.run([str(BIN / "labgrid-client"), *args], env={**self.env, **env}, cwd=self.out,
                              capture_output=True, text=True, timeout=30)
        if check and done.returncode:           # what labgrid-client said, which CalledProcessError would not show
            pytest.fail(f"labgrid-client {' '.join(args)} exited {done.returncode} "
                        f"({machine_load()}):\n{done.stdout}{done.stderr}")
        return done

    def hil(self, *args: str, **env: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run([str(BIN / "hil"), *args], env={**self.env, **env}, cwd=REPO,
                              capture_output=True, text=True, timeout=120)


def _free(port: int) -> bool:
    with socket.socket() as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def free_block(size: int, rng: random.Random) -> int:
    """`size` consecutive free ports on loopback, below the kernel's ephemeral range: a port in that range can be
    taken between this check and the bind by any client socket's local end (seen once: the bench host's bind
    refused, EADDRINUSE)."""
    try:
        ephemeral = int(Path("/proc/sys/net/ipv4/ip_local_port_range").read_text().split()[0])
    except (OSError, ValueError, IndexError):
        ephemeral = 32768                  # Linux's default
    for _ in range(200):
        base = rng.randrange(10000, ephemeral - size)
        if all(_free(base + i) for i in range(size)):
            return base
    raise RuntimeError("no block of free ports on loopback")


def _wait_port(port: int, proc: subprocess.Popen, what: str, timeout_s: float = START_TIMEOUT_S) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"{what} exited with {proc.returncode}")
        try:
            socket.create_connection(("127.0.0.1", port), timeout=0.5).close()
            return
        except OSError:
            time.sleep(0.05)
    raise RuntimeError(f"{what} did not listen on {port} within {timeout_s:g} s")


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)


def _first_line(proc: subprocess.Popen, timeout_s: float, log: Path) -> str:
    got: list[str] = []
    reader = threading.Thread(target=lambda: got.append(proc.stdout.readline()), daemon=True)
    reader.start()
    reader.join(timeout_s)
    if not got or not got[0]:
        said = log.read_text(errors="replace").strip().splitlines()[-1:] if log.exists() else []
        when = f"exited with {proc.poll()}" if proc.poll() is not None else f"said nothing within {timeout_s:g} s"
        raise RuntimeError(f"the bench host {when}; its log ({log}) ends: {said[0] if said else '(empty)'}")
    return got[0]


@pytest.fixture(scope="module")
def lab(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Lab]:
    out = tmp_path_factory.mktemp("lab")
    rng = random.Random()
    coordinator_port = free_block(1, rng)
    base = free_block(Layout(30000, 6).size, rng)
    coordinator = f"127.0.0.1:{coordinator_port}"
    # the coordinator is a normal-priority process here, beside the world's real-time emulators on two cores: it gets
    # the time a loaded host leaves it (a lab's coordinator has a host of its own), in this process too (`holder`)
    patch = pytest.MonkeyPatch()
    patch.setenv(TIMEOUT_VARIABLE, str(LAB_COORDINATOR_TIMEOUT_S))
    env = {**os.environ, "LG_COORDINATOR": coordinator, "PATH": f"{BIN}:{os.environ.get('PATH', '')}"}
    for key in ("LG_PLACE", "LG_TOKEN"):
        env.pop(key, None)
    procs: list[subprocess.Popen] = []

    def start(args: list[str], log: str, **kw) -> subprocess.Popen:
        proc = subprocess.Popen(args, env=env, stdin=subprocess.DEVNULL, **kw)
        procs.append(proc)
        return proc

    try:
        bench = start([str(BIN / "hil"), "lab", "serve", RIG, "--base-port", str(base), "--world", str(out / "bench")],
                      "bench", cwd=REPO, stdout=subprocess.PIPE, stderr=open(out / "bench.log", "w"), text=True)
        serving = json.loads(_first_line(bench, START_TIMEOUT_S, out / "bench.log"))
        export = subprocess.run([str(BIN / "hil"), "lab", "export", RIG, "--base-port", str(base), "--place", PLACE,
                                 "--robot-host", serving["robot"], "--coordinator", coordinator,
                                 "-o", str(out / "exporter.yaml")], env=env, cwd=REPO, capture_output=True,
                                text=True, check=True)
        assert export.returncode == 0, export.stderr
        coord = start([str(BIN / "labgrid-coordinator"), "-l", coordinator], "coordinator", cwd=out,
                      stdout=open(out / "coordinator.log", "w"), stderr=subprocess.STDOUT)
        _wait_port(coordinator_port, coord, "labgrid-coordinator")
        start([str(BIN / "labgrid-exporter"), "-c", coordinator, "-n", "benchhost", str(out / "exporter.yaml")],
              "exporter", cwd=out, stdout=open(out / "exporter.log", "w"), stderr=subprocess.STDOUT)
        lab = Lab(coordinator, PLACE, base, serving["robot"], env, out)
        # the place, made as the exporter configuration's header says
        header = [line[line.index("labgrid-client"):] for line in (out / "exporter.yaml").read_text().splitlines()
                  if line.startswith("##") and "labgrid-client" in line]
        assert len(header) == 3, header
        for line in header:
            words = shlex.split(line)
            lab.client(*words[1:])
        deadline = time.monotonic() + START_TIMEOUT_S
        while f"benchhost/{PLACE}/NetworkService" not in lab.client("resources", check=False).stdout:
            if time.monotonic() > deadline:
                raise RuntimeError("the exporter's resources never reached the coordinator: "
                                   + (out / "exporter.log").read_text()[-2000:])
            time.sleep(0.1)
        yield lab
    finally:
        for proc in reversed(procs):
            _stop(proc)
        patch.undo()
