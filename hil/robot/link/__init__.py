"""The link to the UR controller: ur_rtde's receive, IO, control and dashboard clients in a child process.

ur_rtde keeps the Python GIL during its blocking calls (a constructor waiting 5 s for the control script, a reconnect
waiting for data), so it never runs in the caller's process. The caller's side, `RobotLink` (`parent.py`), only
reads shared memory and puts commands on a queue: nothing it offers blocks, except `close()` and the explicit
`wait_for_state()`. Commands go on an unbounded queue that the parent never blocks on and that never drops one,
because a ur_rtde reconnect can hold the child for seconds, and a command lost meanwhile (a slider write) would
never be sent again. The child (`child.py`) owns the ur_rtde objects, publishes each new state and runs the
commands; `protocol.py` is what crosses between the two (the snapshot's layout, the command and event records).
"""

from hil.robot.link.parent import DASHBOARD_PORT, RobotLink
from hil.robot.link.protocol import LinkEvent, RobotState

__all__ = ["DASHBOARD_PORT", "LinkEvent", "RobotLink", "RobotState"]
