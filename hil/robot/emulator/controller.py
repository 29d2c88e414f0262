"""The emulated UR controller: the arm, its registers and I/O, the running program, the servers and the clock.

One clock thread steps everything once per controller period (2 ms for an e-Series at 500 Hz, 8 ms for a CB3 at
125 Hz): the program's main loop, then the arm, then the data stream and the log. If the process falls behind it
catches up (a few periods at most) so controller time keeps pace with the host's. Servers: RTDE (30004),
dashboard (29999), the script ports (30003 primary, 30002 secondary). All state is guarded by one lock.

Programs: a program sent to a script port replaces the running one; ur_rtde's control script runs as the
`RegisterProtocol`, anything else as a `StatementProgram`; a program loaded on the dashboard plays as an idle
program. A protective stop, an emergency stop or a power-off stops the running program (the client uploads it
again after the unlock, as ur_rtde's `reuploadScript` does), and so do stopScript, the RTDE watchdog and the
dashboard's `stop`. A program refused (the arm cannot move) is logged and not started.

Faults, for tests (`inject(name, **params)` and `clear()`, the `hil.faults` protocol; also the control channel of
`hil emulate ur --control`): `stall` (seconds: no data packages), `drop` (servers: close their connections),
`refuse_script` / `accept_script` (the script ports stop / start listening), `protective_stop`, `emergency_stop`
(system: bool). `clear()` ends a stall and opens the script ports again; a protective or emergency stop stays until
it is unlocked or released, as on a real controller. Operations that are no faults: `snapshot()` (the state),
`set_q(q)` (place the arm at standstill), `release_emergency_stop()`.
"""

from __future__ import annotations

import math
import socket
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from hil.faults import FaultRegistry, Injected
from hil.robot import rtde
from hil.robot.emulator.arm import Arm
from hil.robot.emulator.config import EmulatorConfig
from hil.robot.emulator.dashboard import DashboardService
from hil.robot.emulator.log import EventLog
from hil.robot.emulator.rtde_server import RtdeService
from hil.robot.emulator.safety_io import SafetyInputs
from hil.robot.emulator.script import (
    COMMANDS,
    RegisterProtocol,
    Registers,
    ScriptAssembler,
    StatementProgram,
    command_args,
    is_register_protocol,
    register_offset,
)
from hil.robot.emulator.tcp import TcpServer
from hil.robot.kinematics import ArmModel, arm_for_series
from hil.robot.modes import (
    RobotMode,
    RobotStatusBits,
    RuntimeState,
    SafetyMode,
    safety_status_bits,
)

MAX_CATCH_UP_PERIODS = 25


@dataclass(frozen=True)
class Series:
    """What differs between controller generations."""

    name: str
    arm: ArmModel
    frequency_hz: float
    version: tuple[int, int, int, int]
    polyscope_version: str


SERIES = {
    "e": Series("e", arm_for_series("e"), 500.0, (5, 11, 1, 108318), "URSoftware 5.11.1.108318 (Jun 21 2021)"),
    "cb3": Series("cb3", arm_for_series("cb3"), 125.0, (3, 15, 7, 106331), "URSoftware 3.15.7.106331 (Sep 13 2021)"),
}


@dataclass
class IdleProgram:
    """A program loaded and played on the dashboard: it runs and commands nothing."""

    running: bool = True
    on_stop: Callable[[str], None] = field(default=lambda reason: None, repr=False)

    def tick(self, now_s: float) -> None:
        pass

    def stop(self, reason: str) -> None:
        if self.running:
            self.running = False
            self.on_stop(reason)


class Controller:
    """The emulated controller of one UR arm."""

    def __init__(self, config: EmulatorConfig) -> None:
        if config.series not in SERIES:
            raise ValueError(f"unknown series {config.series!r}: expected one of {sorted(SERIES)}")
        self.config = config
        self.series = SERIES[config.series]
        self.version = self.series.version
        self.polyscope_version = self.series.polyscope_version
        self.frequency_hz = self.series.frequency_hz
        self.period_s = 1.0 / self.frequency_hz
        self.remote_control = config.remote_control
        self.serial_number = config.serial_number
        self.lock = threading.RLock()
        self.log = EventLog(config.log_path, config.log_limits)
        self.arm = Arm(self.series.arm, self.period_s, config.q, config.unlock_after_s)
        self.registers = Registers()
        self.safety_inputs = SafetyInputs(self, config.safety_inputs)
        self.digital_outputs = 0              # standard 0-7, configurable 8-15, tool 16-17
        self.analog_outputs = [0.0, 0.0]
        self.input_bits = 0                   # input_bit_registers 0..63
        self.program: RegisterProtocol | StatementProgram | IdleProgram | None = None
        self.paused = False
        self.loaded_program: str | None = None
        self.tick = 0
        self._command_offset = 0
        self._stall_until = 0.0
        self._modes = (self.arm.safety_mode, self.arm.robot_mode)
        self._stopping = threading.Event()
        self._clock: threading.Thread | None = None
        host = config.host
        self.rtde = RtdeService(self, host, config.rtde_port, self.log)
        self.dashboard = DashboardService(self, host, config.dashboard_port, self.log)
        self.script_servers = [TcpServer("script", host, port, self._serve_script, self.log)
                               for port in (config.script_port, config.secondary_port) if port]
        self.faults = FaultRegistry("UR emulator", {
            "stall": self._stall, "drop": self._drop, "refuse_script": self._refuse_script,
            "accept_script": self._accept_script, "protective_stop": self._protective_stop,
            "emergency_stop": self._emergency_stop})

    # ---- life cycle ------------------------------------------------------------------------------------------

    @property
    def servers(self) -> list[TcpServer]:
        return [self.rtde.server, self.dashboard.server, *self.script_servers]

    def start(self) -> None:
        """Listen on every port (OSError if one is taken: nothing is left listening) and start the clock."""
        started = []
        try:
            for server in self.servers:
                server.start()
                started.append(server)
        except OSError:
            for server in started:
                server.close()
            raise
        self._clock = threading.Thread(target=self._run_clock, name="controller-clock", daemon=True)
        self._clock.start()
        c = self.config
        self.log.write("listening", host=c.host, series=c.series, frequency_hz=self.frequency_hz,
                       ports={"rtde": c.rtde_port, "dashboard": c.dashboard_port, "script": c.script_port,
                              "secondary": c.secondary_port})

    def close(self) -> None:
        self._stopping.set()
        for server in self.servers:
            server.close()
        if self._clock is not None:
            self._clock.join(timeout=2.0)
        self.log.close()

    # ---- the clock -------------------------------------------------------------------------------------------

    def _run_clock(self) -> None:
        period = self.period_s
        deadline = time.monotonic()
        while not self._stopping.is_set():
            deadline += period
            delay = deadline - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            late = int((time.monotonic() - deadline) / period)
            if late > MAX_CATCH_UP_PERIODS:          # hopelessly behind (a suspended process): drop the backlog
                deadline += late * period
                late = 0
            steps = 1 + max(0, late)
            deadline += (steps - 1) * period
            try:
                with self.lock:
                    for _ in range(steps):
                        self._step()
                    stalled = time.monotonic() < self._stall_until
                    log_due = self._log_due(steps)
                    wanted = not stalled and self.rtde.wants_data(self.tick)
                    values = self._values() if (wanted or log_due) else None
                    snapshot = self._state_fields(values) if log_due and values is not None else None
                if wanted and values is not None:
                    self.rtde.publish(self.tick, values)
                if snapshot is not None:
                    self.log.write("state", **snapshot)
            except Exception as err:  # the clock must outlive any fault; the log says what happened
                self.log.write("error", where="clock", message=repr(err))

    def _log_due(self, steps: int) -> bool:
        d = max(1, self.config.log_decimation)
        return self.log.enabled and (self.tick // d) != ((self.tick - steps) // d)

    def _step(self) -> None:
        self.tick += 1
        now = time.monotonic()
        self.safety_inputs.step(now)
        program = self.program
        if program is not None and program.running and not self.paused:
            program.tick(now)
        self.arm.step()
        arm = self.arm
        if (program is not None and program.running and not self._arm_ready()
                and not (arm.safety_mode == SafetyMode.SAFEGUARD_STOP and self.paused)):
            program.stop(f"{SafetyMode(arm.safety_mode).name.lower()} / {RobotMode(arm.robot_mode).name.lower()}")
        modes = (arm.safety_mode, arm.robot_mode)
        if modes != self._modes:
            self._modes = modes
            self.log.write("safety", safety_mode=int(modes[0]), robot_mode=int(modes[1]),
                           safety_name=SafetyMode(modes[0]).name, robot_name=RobotMode(modes[1]).name)

    def _arm_ready(self) -> bool:
        arm = self.arm
        return arm.robot_mode == RobotMode.RUNNING and arm.safety_mode in (SafetyMode.NORMAL, SafetyMode.REDUCED)

    # ---- what RTDE sees ----------------------------------------------------------------------------------------

    @property
    def program_running(self) -> bool:
        return self.program is not None and self.program.running

    @property
    def runtime_state(self) -> RuntimeState:
        if not self.program_running:
            return RuntimeState.STOPPED
        return RuntimeState.PAUSED if self.paused else RuntimeState.PLAYING

    def _values(self) -> dict[str, object]:
        arm = self.arm
        zeros6 = (0.0,) * 6
        q, qd = tuple(arm.q.tolist()), tuple(arm.qd.tolist())
        tcp, tcp_speed = tuple(arm.tcp_pose.tolist()), tuple(arm.tcp_speed.tolist())
        powered = arm.powered
        status = RobotStatusBits(0)
        if powered:
            status |= RobotStatusBits.POWER_ON
        if self.runtime_state == RuntimeState.PLAYING:
            status |= RobotStatusBits.PROGRAM_RUNNING
        regs = self.registers
        voltage = 48.0 if powered else 0.0
        values = _Values(regs, self.input_bits, {
            "timestamp": self.tick * self.period_s,
            "target_q": q, "target_qd": qd, "target_qdd": zeros6, "target_current": zeros6,
            "target_moment": zeros6, "actual_q": q, "actual_qd": qd, "actual_current": zeros6,
            "actual_current_window": zeros6, "joint_control_output": zeros6, "actual_TCP_pose": tcp,
            "actual_TCP_speed": tcp_speed, "actual_TCP_force": zeros6, "target_TCP_pose": tcp,
            "target_TCP_speed": tcp_speed, "actual_digital_input_bits": 0, "joint_temperatures": (30.0,) * 6,
            "actual_execution_time": 0.1, "robot_mode": int(arm.robot_mode), "joint_mode": arm.joint_mode,
            "safety_mode": int(arm.safety_mode), "safety_status": int(arm.safety_mode),
            "actual_tool_accelerometer": (0.0, 0.0, 9.81), "speed_scaling": arm.speed_scaling,
            "target_speed_fraction": arm.speed_fraction, "actual_momentum": 0.0,
            "actual_main_voltage": voltage, "actual_robot_voltage": voltage,
            "actual_robot_current": 0.8 if powered else 0.0, "actual_joint_voltage": (voltage,) * 6,
            "actual_digital_output_bits": self.digital_outputs, "runtime_state": int(self.runtime_state),
            "elbow_position": tuple(arm.elbow_position.tolist()),
            "elbow_velocity": tuple(arm.elbow_velocity.tolist()),
            "robot_status_bits": int(status), "safety_status_bits": int(safety_status_bits(arm.safety_mode)),
            "analog_io_types": 0, "standard_analog_input0": 0.0, "standard_analog_input1": 0.0,
            "standard_analog_output0": self.analog_outputs[0], "standard_analog_output1": self.analog_outputs[1],
            "io_current": 0.0, "euromap67_input_bits": 0, "euromap67_output_bits": 0,
            "euromap67_24V_voltage": 0.0, "euromap67_24V_current": 0.0, "tool_mode": 0,
            "tool_analog_input_types": 0, "tool_analog_input0": 0.0, "tool_analog_input1": 0.0,
            "tool_output_voltage": 0, "tool_output_current": 0.0, "tool_temperature": 30.0, "tcp_force_scalar": 0.0,
            "output_bit_registers0_to_31": 0, "output_bit_registers32_to_63": 0,
            "input_bit_registers0_to_31": self.input_bits & 0xFFFFFFFF,
            "input_bit_registers32_to_63": (self.input_bits >> 32) & 0xFFFFFFFF,
            "tool_output_mode": 0, "tool_digital_output0_mode": 0, "tool_digital_output1_mode": 0,
            "payload": arm.payload_kg, "payload_cog": (0.0, 0.0, 0.0), "payload_inertia": zeros6,
            "script_control_line": 0, "ft_raw_wrench": zeros6, "joint_position_deviation_ratio": 0.0,
            "collision_detection_ratio": 0.0, "time_scale_source": 0, "actual_current_as_torque": zeros6,
        })
        return values

    def _state_fields(self, values: Mapping[str, object]) -> dict[str, Any]:
        return {"timestamp": values["timestamp"], "q": values["actual_q"], "qd": values["actual_qd"],
                "tcp": values["actual_TCP_pose"], "tcp_speed": values["actual_TCP_speed"],
                "safety_mode": values["safety_mode"], "robot_mode": values["robot_mode"],
                "runtime_state": values["runtime_state"], "speed_fraction": values["target_speed_fraction"],
                "speed_scaling": values["speed_scaling"]}

    def apply_inputs(self, fields: dict[str, object], arrived: float, connection: int) -> None:
        """An input data package from RTDE connection `connection`, received at host time `arrived`."""
        with self.lock:
            regs = self.registers
            for name, value in fields.items():
                if name.startswith("input_int_register_"):
                    regs.input_int[int(name.rsplit("_", 1)[1])] = _int(value)
                elif name.startswith("input_double_register_"):
                    regs.input_double[int(name.rsplit("_", 1)[1])] = _float(value)
                elif name.startswith("input_bit_register_"):
                    bit = 1 << int(name.rsplit("_", 1)[1])
                    self.input_bits = (self.input_bits | bit) if value else (self.input_bits & ~bit)
                elif name == "input_bit_registers0_to_31":
                    self.input_bits = (self.input_bits & ~0xFFFFFFFF) | _int(value)
                elif name == "input_bit_registers32_to_63":
                    self.input_bits = (self.input_bits & 0xFFFFFFFF) | (_int(value) << 32)
            name, args = self._input_command(fields)
            program = self.program
            if isinstance(program, RegisterProtocol) and program.running:
                program.note_write(fields.keys(), arrived)
            applied = self.tick * self.period_s
        # `timestamp`: the controller time it was applied at; the next period is the first to see it
        self.log.write("command", t=arrived, source="rtde", name=name, args=args, connection=connection,
                       timestamp=applied)

    def _input_command(self, fields: dict[str, object]) -> tuple[str, dict[str, object]]:
        """Apply the I/O fields of a package (masks with their values); name the command for the log."""
        arm = self.arm
        command_register = f"input_int_register_{self._command_offset}"
        if command_register in fields:
            cmd = _int(fields[command_register])
            return COMMANDS.get(cmd, f"command {cmd}"), command_args(cmd, fields, self._command_offset)
        if _int(fields.get("speed_slider_mask", 0)) & 1:
            fraction = _float(fields.get("speed_slider_fraction", math.nan))
            if math.isfinite(fraction):
                arm.speed_fraction = min(1.0, max(0.0, fraction))
            return "speed_slider", {"fraction": fraction}
        for prefix, shift, width in (("standard", 0, 8), ("configurable", 8, 8), ("tool", 16, 2)):
            mask = _int(fields.get(f"{prefix}_digital_output_mask", 0)) & ((1 << width) - 1)
            if mask:
                value = _int(fields.get(f"{prefix}_digital_output", 0))
                self.digital_outputs = (self.digital_outputs & ~(mask << shift)) | ((value & mask) << shift)
                return f"{prefix}_digital_output", {"mask": mask, "value": value & mask}
        analog_mask = _int(fields.get("standard_analog_output_mask", 0))
        if analog_mask & 3:
            for k in (0, 1):
                analog = _float(fields.get(f"standard_analog_output_{k}", 0.0))
                if analog_mask & (1 << k) and math.isfinite(analog):
                    self.analog_outputs[k] = analog
            return "standard_analog_output", {"mask": analog_mask, "values": list(self.analog_outputs)}
        return "input_registers", {k: v for k, v in fields.items()}

    # ---- programs ----------------------------------------------------------------------------------------------

    def _serve_script(self, sock: socket.socket, peer: str, number: int) -> None:
        assembler = ScriptAssembler()
        while True:
            data = sock.recv(65536)
            if not data:
                return
            for program in assembler.feed(data):
                self.run_program(program)

    def run_program(self, text: str) -> bool:
        """Start a program sent to a script port, replacing the running one; False if the arm cannot run it."""
        kind = "rtde_control" if is_register_protocol(text) else "statements"
        with self.lock:
            if self.program is not None and self.program.running:
                self.program.stop("replaced by a new program")
            if not self._arm_ready():
                self.log.write("program", action="refused", kind=kind, bytes=len(text),
                               reason=f"robot mode {RobotMode(self.arm.robot_mode).name}, "
                                      f"safety mode {SafetyMode(self.arm.safety_mode).name}")
                return False
            if kind == "rtde_control":
                self._command_offset = register_offset(text)
                self.program = RegisterProtocol(self.arm, self.registers, self._command_offset, self.period_s,
                                                on_stop=self._program_stopped)
            else:
                self.program = StatementProgram.parse(self.arm, text, self._program_stopped)
            self.paused = False
        self.log.write("program", action="started", kind=kind, bytes=len(text))
        return True

    def _program_stopped(self, reason: str) -> None:
        self.arm.halt()
        self.paused = False
        self.log.write("program", action="stopped", reason=reason)

    def play(self) -> bool:
        with self.lock:
            if self.program_running and self.paused:
                self.paused = False
                return True
            if self.loaded_program is None or not self._arm_ready():
                return False
            program = self.program
            if program is not None and program.running:
                program.stop("replaced by a new program")
            self.program = IdleProgram(on_stop=self._program_stopped)
            self.paused = False
        self.log.write("program", action="started", kind="loaded", name=self.loaded_program)
        return True

    def pause(self) -> bool:
        with self.lock:
            if not self.program_running or self.paused:
                return False
            self.paused = True
            self.arm.halt("pause")
            return True

    def stop_program(self, reason: str) -> bool:
        with self.lock:
            program = self.program
            if program is None or not program.running:
                return False
            program.stop(reason)
            return True

    def unlock_protective_stop(self) -> bool:
        with self.lock:
            return self.arm.unlock_protective_stop()

    def restart_safety(self) -> None:
        with self.lock:
            if self.arm.safety_mode in (SafetyMode.VIOLATION, SafetyMode.FAULT, SafetyMode.PROTECTIVE_STOP):
                self.arm.safety_mode = SafetyMode.NORMAL
                self.arm.protective_stop_at = None
                self.arm.power_off()

    def power_off(self) -> None:
        with self.lock:
            self.stop_program("power off")
            self.arm.power_off()

    # ---- faults ------------------------------------------------------------------------------------------------

    def inject(self, name: str, /, **params: Any) -> Injected:
        """Start fault `name` (see the module's contract); an `InputError` for an unknown name or parameter."""
        self.faults.check(name, params)
        self.log.write("fault", name=name, args=params)
        return self.faults.inject(name, **params)

    def clear(self) -> None:
        """Lift the faults that can be lifted: a stall ends, the script ports listen again."""
        self.log.write("fault", name="clear", args={})
        with self.lock:
            self._stall_until = 0.0
        self._accept_script()

    def _stall(self, seconds: float = 1.0) -> dict[str, Any]:
        with self.lock:
            self._stall_until = time.monotonic() + float(seconds)
            return {"until": self._stall_until}

    def _drop(self, servers: Sequence[str] = ("rtde", "dashboard", "script")) -> dict[str, Any]:
        wanted = set(servers)
        return {"dropped": sum(s.drop_connections() for s in self.servers if s.source in wanted)}

    def _refuse_script(self) -> None:
        for server in self.script_servers:
            server.refuse()

    def _accept_script(self) -> None:
        for server in self.script_servers:
            server.accept()

    def _protective_stop(self) -> None:
        with self.lock:
            self.arm.protective_stop()

    def _emergency_stop(self, system: bool = False) -> None:
        with self.lock:
            self.arm.emergency_stop(system=bool(system))

    # ---- operations of the control channel that are no faults -----------------------------------------------------

    def set_q(self, q: Sequence[float]) -> None:
        """Place the arm (at standstill only)."""
        self.log.write("operation", name="set_q", args={"q": list(q)})
        with self.lock:
            self.arm.set_q(q)

    def release_emergency_stop(self) -> bool:
        self.log.write("operation", name="release_emergency_stop", args={})
        with self.lock:
            return self.arm.release_emergency_stop()

    def snapshot(self) -> dict[str, Any]:
        with self.lock:
            arm = self.arm
            return {"timestamp": self.tick * self.period_s, "q": arm.q.tolist(), "qd": arm.qd.tolist(),
                    "tcp": arm.tcp_pose.tolist(), "tcp_speed": arm.tcp_speed.tolist(),
                    "safety_mode": int(arm.safety_mode), "robot_mode": int(arm.robot_mode),
                    "runtime_state": int(self.runtime_state), "speed_fraction": arm.speed_fraction,
                    "speed_scaling": arm.speed_scaling, "program": type(self.program).__name__ if self.program
                    else None, "digital_outputs": self.digital_outputs,
                    "seconds_until_unlock": arm.seconds_until_unlock(),
                    "watchdog_hz": (self.program.watchdog.min_frequency_hz
                                    if isinstance(self.program, RegisterProtocol) and self.program.watchdog
                                    else None)}


def _int(value: object) -> int:
    """An RTDE input field's integer (an int, a uint32 or a bool: what `rtde.decode_data` gives)."""
    if isinstance(value, int | float):
        return int(value)
    raise TypeError(f"an RTDE input field holds {value!r}, not a number")


def _float(value: object) -> float:
    """An RTDE input field's double."""
    if isinstance(value, int | float):
        return float(value)
    raise TypeError(f"an RTDE input field holds {value!r}, not a number")


class _Values(dict):
    """The output fields of one period; registers are looked up only when a recipe asks for them."""

    def __init__(self, registers: Registers, input_bits: int, fields: dict[str, object]) -> None:
        super().__init__(fields)
        self._registers = registers
        self._input_bits = input_bits

    def __missing__(self, name: str) -> object:
        found = rtde.parse_register(name)
        if found is None:
            raise KeyError(name)
        direction, kind, number = found
        regs = self._registers
        if kind == "int":
            return (regs.input_int if direction == "input" else regs.output_int)[number]
        if kind == "double":
            return (regs.input_double if direction == "input" else regs.output_double)[number]
        return bool(self._input_bits >> number & 1) if direction == "input" else False
