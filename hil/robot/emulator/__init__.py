"""The UR controller emulator: what the real ur_rtde client (and any RTDE, dashboard or script client) talks to in CI.

It always runs in its own process (`python -m hil.robot.emulator`, or `hil emulate ur`): ur_rtde keeps the Python
GIL during its blocking calls, so an emulator thread in the client's process would deadlock. `process.py` starts it
as a subprocess and waits until it listens; `serve.py` builds the controller from its `config.py` and serves its
control channel; `controller.py` is the controller (clock, programs, faults), `rtde_server.py`, `dashboard.py` and
`script.py` the three interfaces, `safety_io.py` the safety inputs, `arm.py` the simulated arm, `log.py` the
JSON-lines log that tests judge the arm's real motion and the stop latency by. The servers and the safety inputs
each declare, as a Protocol, what they need of the controller, and only `serve.py` builds one.
"""
