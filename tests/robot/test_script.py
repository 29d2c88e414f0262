import pytest

from hil.robot.emulator.arm import Arm
from hil.robot.emulator.script import (
    DONE,
    READY,
    RegisterProtocol,
    Registers,
    ScriptAssembler,
    StatementProgram,
    command_args,
    is_register_protocol,
    register_offset,
)
from hil.robot.kinematics import UR10E


def test_programs_are_cut_at_their_closing_end_whatever_the_chunks():
    text = b"def a():\n  movej([0,0,0,0,0,0])\n  if x:\n    y()\n  end\nend\nstopj(2)\nsec b():\n  z()\nend\n"
    for cut in range(1, len(text)):
        assembler = ScriptAssembler()
        programs = assembler.feed(text[:cut]) + assembler.feed(text[cut:])
        assert [p.splitlines()[0] for p in programs] == ["def a():", "stopj(2)", "sec b():"]
        assert programs[0].endswith("  end\nend\n")


def test_the_register_offset_is_read_from_the_uploaded_script():
    assert register_offset("def rtde_control():\n    global reg_offset_int = # int register offset\n24\n") == 24
    assert register_offset("def p():\n  textmsg(1)\nend\n") == 0


def test_only_the_register_protocol_is_recognised_as_ur_rtdes_script():
    assert is_register_protocol("def signal_ready():\n write_output_integer_reg(0, 1)\nread_input_integer_reg(0)")
    assert not is_register_protocol("def p():\n  movej([0,0,0,0,0,0])\nend\n")


def protocol():
    registers = Registers()
    stops = []
    return RegisterProtocol(Arm(UR10E, 0.002), registers, on_stop=stops.append), registers, stops


def test_the_script_signals_ready_runs_a_command_once_and_waits_for_the_clear():
    script, regs, _ = protocol()
    assert regs.output_int[0] == READY
    regs.input_int[0] = 17                      # setPayload: runs once, then done until the client clears
    regs.input_double[0] = 2.5
    script.tick(0.0)
    assert regs.output_int[0] == DONE and script.arm.payload_kg == 2.5
    script.arm.payload_kg = 0.0
    script.tick(0.0)
    assert script.arm.payload_kg == 0.0         # not run again
    regs.input_int[0] = 0
    script.tick(0.0)
    assert regs.output_int[0] == READY


def test_realtime_commands_are_applied_every_period_and_answer_ready():
    script, regs, _ = protocol()
    regs.input_int[0] = 9                       # speedJ
    regs.input_double[0:8] = [0.1, 0, 0, 0, 0, 0, 1.0, 0.0]
    script.tick(0.0)
    assert regs.output_int[0] == READY and script.arm.motion.kind == "speedj"
    regs.input_double[0] = 0.2
    script.tick(0.0)
    assert script.arm.motion.target[0] == 0.2


def test_the_watchdog_stops_the_script_when_its_register_goes_unwritten():
    script, regs, stops = protocol()
    regs.input_int[0] = 35
    regs.input_double[0] = 10.0
    script.tick(0.0)
    regs.input_int[0] = 0
    script.note_write({"input_int_register_0"}, 0.05)
    script.tick(0.12)
    assert script.running
    script.tick(0.16)
    assert not script.running and stops == ["watchdog"]


def test_a_bad_argument_is_a_runtime_error_that_ends_the_script():
    script, regs, stops = protocol()
    regs.input_int[0] = 9
    regs.input_double[0] = float("nan")
    script.tick(0.0)
    assert not script.running and "runtime error: speedJ" in stops[0]


def test_command_arguments_are_named_for_the_log():
    fields = {"input_int_register_0": 34, "input_double_register_0": 2.0, "input_int_register_1": 1}
    assert command_args(34, fields) == {"deceleration": 2.0, "asynchronous": True}


def test_statement_programs_run_their_calls_in_order():
    arm = Arm(UR10E, 0.002)
    stops = []
    program = StatementProgram.parse(arm, "def p():\n  movej([0.1, -1.5, 1.5, -1.5, -1.5, 0], a=3, v=2)\n"
                                          "  sleep(0.1)\n  textmsg(\"done\")\nend\n", stops.append)
    for _ in range(3000):
        program.tick(0.0)
        arm.step()
        if not program.running:
            break
    assert stops == ["finished"]
    assert arm.q[0] == pytest.approx(0.1)


@pytest.mark.parametrize("line, error", [("frobnicate(1)", "frobnicate() is not emulated"),
                                         ("movej(q)", "literal"), ("x = 3", "not a function call")])
def test_statements_the_emulator_cannot_run_stop_the_program(line, error):
    stops = []
    program = StatementProgram.parse(Arm(UR10E, 0.002), line + "\n", stops.append)
    program.tick(0.0)
    assert not program.running and error in stops[0]
