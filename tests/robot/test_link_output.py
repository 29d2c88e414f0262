"""OutputCapture: ur_rtde's lines on a descriptor counted (not shown unless verbose), every other line passed on."""

from __future__ import annotations

import os
import threading

from hil.robot.link.output import OutputCapture, summary

WARNING = b"RTDEControlInterface: RTDE control script is not running!\n"


def _captured(lines: list[bytes], verbose: bool = False, writers: int = 1) -> tuple[bytes, dict[str, int]]:
    """Write `lines` to a descriptor under capture from `writers` threads at once (as ur_rtde's threads do); what
    reached the original descriptor, and the counts."""
    read, original = os.pipe()
    capture = OutputCapture((original,), verbose=verbose).start()

    def write() -> None:
        for line in lines:
            os.write(original, line)            # straight to the descriptor, as C++ code does

    threads = [threading.Thread(target=write) for _ in range(writers)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    counts = capture.stop()
    os.close(original)
    for fd in capture.original_fds:
        os.close(fd)
    passed = b""
    while chunk := os.read(read, 65536):
        passed += chunk
    os.close(read)
    return passed, counts


def test_ur_rtdes_lines_are_counted_and_kept_back():
    passed, counts = _captured([WARNING] * 100 + [b"RTDEIOInterface: Lost connection to robot...\n"])
    assert passed == b""
    assert counts == {WARNING.decode().strip(): 100, "RTDEIOInterface: Lost connection to robot...": 1}


def test_every_other_line_passes_on_unchanged_even_without_its_newline():
    lines = [b"Traceback (most recent call last):\n", WARNING, b"  RTDEControlInterface: indented, not ur_rtde's\n",
             b"\xff\xfe binary\n", b"the last, unterminated"]
    passed, counts = _captured(lines)
    assert passed == b"".join(line for line in lines if line != WARNING)
    assert counts == {WARNING.decode().strip(): 1}


def test_verbose_passes_ur_rtdes_lines_on_and_still_counts_them():
    passed, counts = _captured([WARNING, b"other\n"] * 3, verbose=True)
    assert passed == (WARNING + b"other\n") * 3
    assert counts == {WARNING.decode().strip(): 3}


def test_more_than_a_pipe_holds_from_several_threads_is_all_counted():
    _, counts = _captured([WARNING] * 2000, writers=4)        # 460 kB: the filter drains while they write
    assert counts == {WARNING.decode().strip(): 8000}


def test_the_summary_is_one_line_most_frequent_first():
    assert summary({}) is None
    line = summary({"RTDEControlInterface: RTDE control script is not running!": 98, "RTDEIOInterface: b": 1,
                    "RTDEIOInterface: c": 1, "RTDEIOInterface: d": 1})
    assert line == ("ur_rtde printed 101 lines: 98 x 'RTDEControlInterface: RTDE control script is not running!'; "
                    "1 x 'RTDEIOInterface: b'; 1 x 'RTDEIOInterface: c'; 1 other messages")
