"""Every example of README.md and of the docs site runs, as a reader would run it.

Sybil's Markdown lexers find the examples and the skip directives (`<!-- skip: next "reason" -->` before a block);
each block is one test, run in a subprocess from the repository's top with this interpreter's `bin/` first on PATH:

- ```console: `$ COMMAND` lines, each followed by the lines of its output that matter (in order; `...` stands for
  any lines, a line ending in `...` matches by its start) and `[exit N]` when it should not exit 0;
- ```sh: the block is a bash script that must exit 0;
- ```python: the block is a script of its own (`python example.py`), as a reader pastes it into a file: a block
  that needs `if __name__ == "__main__":` fails here without it.

A block that needs hardware or takes long carries a skip directive with its reason and shows as a skipped test;
a shell or Python block in any other fence language fails the build of the list, so none goes unrun unnoticed.
"""

from __future__ import annotations

import ast
import os
import re
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest
from sybil import Sybil
from sybil.parsers.markdown import CodeBlockParser, SkipParser

REPO = Path(__file__).resolve().parents[2]
PAGES = [REPO / "README.md", *sorted((REPO / "docs").rglob("*.md"))]
RUN = ("console", "sh", "python")
NOT_EXAMPLES = ("text", "toml", "")          # output shown as is, configuration files, plain listings
TIMEOUT_S = 180
FENCE = re.compile(r"^(?P<indent> *)```(?P<lang>[\w+-]*)", re.MULTILINE)

_SYBIL = Sybil(parsers=[*(CodeBlockParser(language=lang) for lang in RUN), SkipParser()])


@dataclass(frozen=True)
class Example:
    page: Path
    line: int
    language: str
    source: str

    @property
    def name(self) -> str:
        return f"{self.page.relative_to(REPO)}:{self.line}"


def collect() -> list[object]:
    """Every runnable block of every page, as pytest params; a skipped one carries its directive's reason."""
    params: list[object] = []
    for page in PAGES:
        reason: str | None = None
        for example in _SYBIL.parse(page).examples():
            parsed = example.region.parsed
            if isinstance(parsed, tuple):                       # a skip directive
                action, argument = parsed
                if action != "next" or not argument:
                    raise ValueError(f"{page}:{example.line}: write 'skip: next \"why\"' (a reason is required)")
                reason = str(ast.literal_eval(argument))
                continue
            item = Example(page, example.line, example.region.lexemes["arguments"], str(parsed))
            marks = [pytest.mark.skip(reason=f"{item.name}: {reason}")] if reason else []
            params.append(pytest.param(item, id=item.name, marks=marks))
            reason = None
    return params


def _environment() -> dict[str, str]:
    bin_dir = str(Path(sys.executable).parent)
    return {**os.environ, "PATH": f"{bin_dir}{os.pathsep}{os.environ.get('PATH', '')}", "PYTHONPATH": str(REPO)}


def _run(args: list[str], example: Example) -> subprocess.CompletedProcess[str]:
    return subprocess.run(args, cwd=REPO, env=_environment(), capture_output=True, text=True, timeout=TIMEOUT_S,
                          stdin=subprocess.DEVNULL)


def parse_console(source: str) -> list[tuple[str, list[str], int]]:
    """(command, expected output lines, expected exit code) for each `$ ` line of a console block."""
    steps: list[tuple[str, list[str], int]] = []
    for line in source.splitlines():
        if line.startswith("$ "):
            steps.append((line[2:], [], 0))
        elif not steps:
            raise ValueError(f"console block must start with '$ COMMAND', got {line!r}")
        elif m := re.fullmatch(r"\[exit (\d+)\]", line.strip()):
            command, expected, _ = steps[-1]
            steps[-1] = (command, expected, int(m.group(1)))
        else:
            steps[-1][1].append(line.rstrip())
    return steps


def missing_lines(expected: list[str], output: str) -> list[str]:
    """The expected lines not found in `output` in order (`...` matches anything; `text...` matches a prefix)."""
    actual = [line.rstrip() for line in output.splitlines()]
    at = 0
    missing: list[str] = []
    for want in expected:
        if want.strip() in ("...", ""):
            continue
        prefix = want.endswith("...")
        stem = want[:-3] if prefix else want
        for i in range(at, len(actual)):
            if (actual[i].startswith(stem) if prefix else actual[i] == want):
                at = i + 1
                break
        else:
            missing.append(want)
    return missing


@pytest.mark.parametrize("example", collect())
def test_example_runs(example: Example, tmp_path: Path) -> None:
    if example.language == "python":
        script = tmp_path / "example.py"
        script.write_text(example.source)
        done = _run([sys.executable, str(script)], example)
        assert done.returncode == 0, f"{example.name}: exit {done.returncode}\n{done.stdout}\n{done.stderr}"
    elif example.language == "sh":
        done = _run(["bash", "-euo", "pipefail", "-c", example.source], example)
        assert done.returncode == 0, f"{example.name}: exit {done.returncode}\n{done.stdout}\n{done.stderr}"
    else:
        for command, expected, code in parse_console(example.source):
            done = _run(["bash", "-o", "pipefail", "-c", command], example)
            output = done.stdout + done.stderr
            assert done.returncode == code, f"{example.name}: `{command}` exited {done.returncode}, not {code}\n{output}"
            missing = missing_lines(expected, output)
            assert not missing, f"{example.name}: `{command}` did not print {missing}\nit printed:\n{output}"


def test_every_code_block_is_an_example_or_declared_not_one() -> None:
    """A fence in a language the runner does not know (```bash, ```py) would be skipped silently: none is allowed."""
    unknown = []
    for page in PAGES:
        for m in FENCE.finditer(page.read_text(encoding="utf-8")):
            if m.group("lang") not in RUN + NOT_EXAMPLES:
                line = page.read_text(encoding="utf-8")[:m.start()].count("\n") + 1
                unknown.append(f"{page.relative_to(REPO)}:{line}: ```{m.group('lang')}")
    assert not unknown, unknown


def test_console_blocks_parse_as_expected() -> None:
    steps = parse_console("$ hil demo --list\napproach_leave ...\n...\n$ false\n[exit 1]\n")
    assert steps == [("hil demo --list", ["approach_leave ...", "..."], 0), ("false", [], 1)]
    assert missing_lines(["a", "...", "c..."], "a\nb\ncde\n") == []
    assert missing_lines(["c", "a"], "a\nb\nc\n") == ["a"]
