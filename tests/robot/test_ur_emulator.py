"""The emulator's RTDE, dashboard and script servers at the protocol level, with plain sockets."""

import socket
import struct
import time

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fixtures.waits import wait_for
from hil.logfiles import LogLimits, log_parts
from hil.robot import rtde
from hil.robot.emulator.config import EmulatorConfig
from hil.robot.emulator.controller import Controller
from hil.robot.emulator.dashboard import answer
from hil.robot.emulator.log import EventLog, read_events
from hil.robot.emulator.process import free_loopback_host
from hil.robot.modes import SafetyMode
from hil.robot.subscriber import RtdeSubscriber

P = rtde.PackageType


class RawClient:
    """A bare RTDE client: send packages, read replies."""

    def __init__(self, host, port=30004):
        self.sock = socket.create_connection((host, port), timeout=5.0)
        self.reader = rtde.PackageReader()
        self.backlog = []

    def request(self, package, reply_kind):
        self.sock.sendall(package)
        return self.read(reply_kind)

    def read(self, kind, timeout_s=5.0):
        deadline = time.monotonic() + timeout_s
        while True:
            for i, (k, payload) in enumerate(self.backlog):
                if k == kind:
                    del self.backlog[:i + 1]
                    return payload
            self.backlog.clear()
            if time.monotonic() > deadline:
                raise AssertionError(f"no package {chr(kind)!r} within {timeout_s} s")
            data = self.sock.recv(65536)
            if not data:
                raise ConnectionError("closed by the server")
            self.backlog.extend(self.reader.feed(data))

    def closed_by_server(self, timeout_s=5.0):
        self.sock.settimeout(timeout_s)
        try:
            while self.sock.recv(65536):
                pass
        except ConnectionResetError:
            pass
        return True

    def close(self):
        self.sock.close()


@pytest.fixture(scope="module")
def controller(tmp_path_factory):
    """An emulated controller in this process: only plain sockets talk to it here, never ur_rtde."""
    log = tmp_path_factory.mktemp("ur") / "controller.jsonl"
    c = Controller(EmulatorConfig(host=free_loopback_host(), log_path=str(log), log_decimation=50))
    c.start()
    c.log_path = log
    yield c
    c.close()


def connect(controller, protocol=2):
    client = RawClient(controller.config.host)
    assert rtde.decode_success(client.request(rtde.encode_protocol_request(protocol), P.REQUEST_PROTOCOL_VERSION))
    return client


def test_protocol_versions_1_and_2_are_accepted_and_3_is_not(controller):
    client = RawClient(controller.config.host)
    assert not rtde.decode_success(client.request(rtde.encode_protocol_request(3), P.REQUEST_PROTOCOL_VERSION))
    assert rtde.decode_success(client.request(rtde.encode_protocol_request(1), P.REQUEST_PROTOCOL_VERSION))
    assert rtde.decode_version(client.request(rtde.encode(P.GET_URCONTROL_VERSION), P.GET_URCONTROL_VERSION)) \
        == (5, 11, 1, 108318)
    client.close()


def test_unknown_outputs_come_back_not_found_without_a_recipe(controller):
    client = connect(controller)
    reply = client.request(rtde.encode_setup_outputs(["timestamp", "no_such_variable", ""], 10.0),
                           P.CONTROL_PACKAGE_SETUP_OUTPUTS)
    assert rtde.decode_setup_reply(reply) == (0, ("DOUBLE", "NOT_FOUND"))
    client.close()


def test_streams_at_the_requested_frequency_in_whole_controller_periods(controller):
    client = connect(controller)
    reply = client.request(rtde.encode_setup_outputs(["timestamp", "actual_q"], 125.0),
                           P.CONTROL_PACKAGE_SETUP_OUTPUTS)
    recipe_id, types = rtde.decode_setup_reply(reply)
    recipe = rtde.Recipe(recipe_id, ("timestamp", "actual_q"), types)
    assert rtde.decode_success(client.request(rtde.encode(P.CONTROL_PACKAGE_START), P.CONTROL_PACKAGE_START))
    stamps = [rtde.decode_data(client.read(P.DATA_PACKAGE), {recipe_id: recipe})[1]["timestamp"]
              for _ in range(20)]
    steps = [round((b - a) / 0.002) for a, b in zip(stamps, stamps[1:], strict=False)]
    # every 4th period: one the busy host sent late is skipped to the next on the grid, never sent off it or twice
    assert all(step > 0 and step % 4 == 0 for step in steps), steps
    assert steps.count(4) >= len(steps) // 2
    assert rtde.decode_success(client.request(rtde.encode(P.CONTROL_PACKAGE_PAUSE), P.CONTROL_PACKAGE_PAUSE))
    client.close()


def test_protocol_1_has_no_output_recipe_id(controller):
    client = connect(controller, protocol=1)
    reply = client.request(rtde.encode_setup_outputs(["timestamp"], None, protocol=1), P.CONTROL_PACKAGE_SETUP_OUTPUTS)
    assert rtde.decode_setup_reply(reply, with_recipe_id=False) == (None, ("DOUBLE",))
    client.request(rtde.encode(P.CONTROL_PACKAGE_START), P.CONTROL_PACKAGE_START)
    (stamp,) = struct.unpack(">d", client.read(P.DATA_PACKAGE))
    assert stamp > 0
    client.close()


def test_inputs_are_in_use_across_connections_only_and_freed_on_disconnect(controller):
    first, second = connect(controller), connect(controller)
    names = ["input_int_register_30", "input_double_register_30"]
    assert rtde.decode_setup_reply(first.request(rtde.encode_setup_inputs(names), P.CONTROL_PACKAGE_SETUP_INPUTS)) \
        == (1, ("INT32", "DOUBLE"))
    again = first.request(rtde.encode_setup_inputs(names[:1]), P.CONTROL_PACKAGE_SETUP_INPUTS)
    assert rtde.decode_setup_reply(again) == (2, ("INT32",))
    other = second.request(rtde.encode_setup_inputs(["input_int_register_30", "input_int_register_31"]),
                           P.CONTROL_PACKAGE_SETUP_INPUTS)
    assert rtde.decode_setup_reply(other) == (0, ("IN_USE", "INT32"))
    first.close()
    wait_for(lambda: rtde.decode_setup_reply(second.request(rtde.encode_setup_inputs(names[:1]),
                                                            P.CONTROL_PACKAGE_SETUP_INPUTS))[0] != 0,
             5.0, "the register to be released")
    second.close()


def test_input_data_is_taken_before_start_and_the_slider_is_target_speed_fraction(controller):
    client = connect(controller)
    names = ("speed_slider_mask", "speed_slider_fraction")
    recipe_id, types = rtde.decode_setup_reply(client.request(rtde.encode_setup_inputs(names),
                                                              P.CONTROL_PACKAGE_SETUP_INPUTS))
    recipe = rtde.Recipe(recipe_id, names, types)
    client.sock.sendall(rtde.encode_data(recipe, {"speed_slider_mask": 1, "speed_slider_fraction": 0.3}))
    with RtdeSubscriber(controller.config.host, fields=("target_speed_fraction", "speed_scaling")) as observer:
        wait_for(lambda: observer.latest() and observer.latest().values["target_speed_fraction"] == 0.3, 5.0,
                 "the slider to show")
        assert observer.latest().values["speed_scaling"] == 1.0
    client.sock.sendall(rtde.encode_data(recipe, {"speed_slider_mask": 1, "speed_slider_fraction": 1.0}))
    client.close()


@settings(max_examples=40, suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(st.binary(min_size=1, max_size=200))
def test_malformed_packages_close_only_their_connection(controller, garbage):
    bystander = connect(controller)
    victim = connect(controller)
    # zeros complete whatever package the garbage declared, then read as a header of size 0: the framing is lost
    victim.sock.sendall(garbage + bytes(65540))
    assert victim.closed_by_server()
    victim.close()
    assert rtde.decode_version(bystander.request(rtde.encode(P.GET_URCONTROL_VERSION), P.GET_URCONTROL_VERSION))
    bystander.close()


def test_malformed_packages_are_logged_and_the_server_keeps_serving(controller):
    client = connect(controller)
    client.sock.sendall(rtde.encode(P.CONTROL_PACKAGE_SETUP_OUTPUTS, b"\x01\x02"))
    assert client.closed_by_server()
    wait_for(lambda: any("frequency" in e["message"] for e in
                         read_events(controller.log_path, "protocol_error")), 5.0, "the log line")
    fresh = connect(controller)
    fresh.close()


def test_several_clients_stream_at_once(controller):
    observers = [RtdeSubscriber(controller.config.host).start() for _ in range(4)]
    try:
        for o in observers:
            o.wait_for_sample(5.0)
        wait_for(lambda: all(o.samples_received > 20 for o in observers), 5.0,
                 lambda: f"20 samples on each of four streams; got {[o.samples_received for o in observers]}")
    finally:
        for o in observers:
            o.close()


def test_dashboard_answers_in_urs_words(controller):
    assert answer(controller, "robotmode") == ("Robotmode: RUNNING", False)
    assert answer(controller, "  SafetyStatus ") == ("Safetystatus: NORMAL", False)
    assert answer(controller, "is in remote control") == ("true", False)
    assert answer(controller, "get loaded program") == ("No program loaded", False)
    assert answer(controller, "play") == ("Failed to execute: play", False)
    assert answer(controller, "load nothing.txt") == ("File not found: nothing.txt", False)
    assert answer(controller, "frobnicate") == ("could not understand: 'frobnicate'", False)
    assert answer(controller, "quit") == ("Disconnected", True)


def test_dashboard_refuses_an_early_unlock_in_urs_words(controller):
    with controller.lock:
        controller.arm.protective_stop()
    reply, _ = answer(controller, "unlock protective stop")
    assert reply.startswith("Cannot unlock protective stop until 5s after occurrence")
    with controller.lock:
        controller.arm.protective_stop_at -= 5.0
    assert answer(controller, "unlock protective stop") == ("Protective stop releasing", False)
    assert controller.arm.safety_mode == SafetyMode.NORMAL


def test_dashboard_over_tcp_sends_the_banner_and_survives_a_long_line(controller):
    with socket.create_connection((controller.config.host, 29999), timeout=5.0) as s:
        f = s.makefile("rwb")
        assert f.readline() == b"Connected: Universal Robots Dashboard Server\n"
        f.write(b"robotmode\n")
        f.flush()
        assert f.readline() == b"Robotmode: RUNNING\n"
        f.write(b"x" * 10000)
        f.flush()
        assert f.readline() == b""                   # closed: no newline in 4 KB
    with socket.create_connection((controller.config.host, 29999), timeout=5.0) as s:
        assert s.makefile("rb").readline().startswith(b"Connected")


def test_a_plain_urscript_program_moves_the_arm(controller):
    target = [0.2, -1.5, 1.5, -1.5, -1.5, 0.0]
    with socket.create_connection((controller.config.host, 30003), timeout=5.0) as s:
        s.sendall(b"def move():\n  movej([0.2, -1.5, 1.5, -1.5, -1.5, 0.0], a=2.0, v=1.0)\nend\n")
        wait_for(lambda: controller.snapshot()["q"] == pytest.approx(target, abs=1e-6), 10.0, "the move")
        wait_for(lambda: not controller.program_running, 5.0, "the program to finish")
        s.sendall(b"frobnicate(3)\n")
        wait_for(lambda: any("frobnicate" in str(e.get("reason")) for e in
                             read_events(controller.log_path, "program", action="stopped")), 5.0,
                 "the runtime error")


@pytest.mark.parametrize("series", ["e", "cb3"])
def test_every_output_the_controller_has_is_filled_with_its_type(series):
    c = Controller(EmulatorConfig(series=series))
    values = c._values()
    for name, kind in rtde.OUTPUT_TYPES.items():
        if rtde.available(name, c.version):
            rtde.Recipe(1, (name,), (kind,)).pack({name: values[name]})
    for name in ("output_int_register_5", "output_double_register_40", "input_int_register_23",
                 "input_bit_register_70", "output_bit_register_64"):
        rtde.Recipe(1, (name,), (rtde.output_type(name),)).pack({name: values[name]})


def test_fields_newer_than_the_controller_are_not_found():
    assert rtde.output_type("ft_raw_wrench", (5, 11, 1, 0)) == "VECTOR6D"
    assert rtde.output_type("ft_raw_wrench", (3, 15, 7, 0)) is None
    assert rtde.output_type("actual_current_as_torque", (5, 11, 1, 0)) is None
    assert rtde.output_type("safety_status", (3, 9, 0, 0)) is None


def test_a_frequency_above_the_controllers_is_streamed_at_its_rate_with_a_warning(controller):
    client = connect(controller)
    client.sock.sendall(rtde.encode_setup_outputs(["timestamp"], 1000.0))
    text, source, level = rtde.decode_text_message(client.read(P.TEXT_MESSAGE))
    assert level == rtde.MessageLevel.WARNING and "500 Hz" in text
    assert rtde.decode_setup_reply(client.read(P.CONTROL_PACKAGE_SETUP_OUTPUTS))[0] == 1
    bad = client.request(rtde.encode_setup_outputs(["timestamp"], -1.0), P.CONTROL_PACKAGE_SETUP_OUTPUTS)
    assert rtde.decode_setup_reply(bad)[0] == 0
    client.close()


def test_the_event_log_rotates_at_its_size_and_reads_back_across_the_parts(tmp_path):
    path = tmp_path / "ur.jsonl"
    log = EventLog(path, LogLimits(max_bytes=2000, keep=100))
    for i in range(200):
        log.write("command", t=float(i), source="rtde", name="speedJ", args={"i": i})
    log.close()
    assert len(log_parts(path)) > 5 and all(p.stat().st_size <= 2000 for p in log_parts(path))
    assert [e["args"]["i"] for e in read_events(path, "command")] == list(range(200))
