"""Every path option of every `hil` command meets hostile paths: one line on stderr naming the option, the path and
the rule, exit 2, and the command never starts (the tree checks paths before it runs anything).

The tree is walked, not listed: an option whose metavar or name says it takes a path must be in
`hil.cli.PATH_OPTIONS`, so a new one cannot slip past the check.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hil.cli import COMMANDS, PATH_OPTIONS, build_tree, main
from hil.errors import InputError
from hil.paths import PathOption, PathRule, check_path, shown

#: Metavars and dests that mean "a path".
PATH_METAVARS = {"FILE", "PATH", "DIR", "OUT", "RIG", "PATH|PLACE"}
PATH_DESTS = {"file", "files", "out", "output", "rig", "board", "log", "replay", "safety", "world"}
PATH_SUFFIXES = ("_log", "_file", "_path", "_dir", "mcap")

TREE = build_tree()


def path_actions() -> list[tuple[str, argparse.Action]]:
    """(command, action) for every option of the tree that looks like it takes a path."""
    found = []
    for command in COMMANDS:
        for action in TREE.parsers[command]._actions:
            if action.dest == "help" or action.nargs == 0:
                continue
            if (action.metavar in PATH_METAVARS or action.dest in PATH_DESTS
                    or action.dest.endswith(PATH_SUFFIXES)):
                found.append((command, action))
    return found


def registered() -> list[tuple[str, str, PathOption]]:
    return [(c, dest, spec) for c, options in PATH_OPTIONS.items() for dest, spec in options.items()]


def test_every_option_that_takes_a_path_is_registered_with_its_rule():
    looks = {(c, a.dest) for c, a in path_actions()}
    known = {(c, dest) for c, dest, _ in registered()}
    assert looks - known == set(), "path options without a rule in hil.cli.PATH_OPTIONS"
    dests = {(c, a.dest) for c in COMMANDS for a in TREE.parsers[c]._actions}
    assert known - dests == set(), "PATH_OPTIONS names options the commands do not have"


def _action(command: str, dest: str) -> argparse.Action:
    return next(a for a in TREE.parsers[command]._actions if a.dest == dest)


def _name(action: argparse.Action) -> str:
    return action.option_strings[-1] if action.option_strings else str(action.metavar)


def _good(spec: PathOption, base: Path) -> str:
    """A value that passes `spec`: the other path options of a command get these."""
    base.mkdir(exist_ok=True)
    if spec.rule is PathRule.PORT:
        return "/dev/null"
    if spec.rule is PathRule.DIR:
        return str(base / "out-dir")
    if spec.rule is PathRule.WRITE:
        return str(base / ("written" + (spec.suffixes[0] if spec.suffixes else ".out")))
    good = base / "readable.txt"
    good.write_text("x\n")
    return str(good)


def argv_for(command: str, dest: str, value: str, base: Path) -> list[str]:
    """The command with `value` for `dest` and a passing value for everything else it requires."""
    parser = TREE.parsers[command]
    options: list[str] = []
    positionals: list[str] = []
    required_groups = [g for g in parser._mutually_exclusive_groups if g.required]
    chosen = {g._group_actions[0].dest for g in required_groups if all(a.dest != dest for a in g._group_actions)}
    for action in parser._actions:
        if action.dest in ("help", "command_path"):
            continue
        given = action.dest == dest
        needed = action.required or action.dest in chosen or (not action.option_strings and action.nargs != "?")
        if not (given or needed):
            continue
        if action.nargs == 0:
            options.append(action.option_strings[0])
            continue
        spec = PATH_OPTIONS.get(command, {}).get(action.dest)
        assert given or spec is not None, f"{command}: no passing value for the required {action.dest}"
        text = value if given else _good(spec, base)
        (options.extend([action.option_strings[0], text]) if action.option_strings else positionals.append(text))
    return [*command.split(), *options, *positionals]


def hostile(rule: PathRule, base: Path, name: str, suffix: str = "") -> dict[str, str]:
    """The paths that break `rule`, by what is wrong with them."""
    base.mkdir(exist_ok=True)
    a_file = base / "a-file"
    a_file.write_text("x\n")
    a_dir = base / ("a-dir" + suffix)
    a_dir.mkdir(exist_ok=True)
    empty = base / "empty-dir"
    empty.mkdir(exist_ok=True)
    name = name + suffix
    cases = {
        "under a regular file": str(a_file / name),
        "a NUL byte": str(base / f"{name}\x00{name}"),
        "a name over NAME_MAX": str(base / ("n" * 300 + suffix)),
        "a path over PATH_MAX": str(base / "/".join(["d" * 200] * 25)) + suffix,
        "empty": "",
    }
    if rule is PathRule.DIR:
        cases["a file where a directory is wanted"] = str(a_file)
    else:
        cases["a directory where a file is wanted"] = str(a_dir)
        if rule is not PathRule.CREATE:                   # CREATE makes the missing parent
            cases["a missing parent"] = str(base / "no-such-dir" / name)
    if rule in (PathRule.READ, PathRule.PORT):
        cases["missing"] = str(empty / name)
    if rule is PathRule.PORT:
        cases["a regular file, not a port"] = str(a_file)
    return cases


def expect_one_line(argv: list[str], value: str, option: str, spec: PathOption, capsys) -> None:
    tree = build_tree(argv)
    args = tree.parser.parse_args(argv)
    if not spec.each:               # checked up front: the command's run is never reached
        with pytest.raises(InputError):
            tree.check_paths(args)
    capsys.readouterr()
    assert main(argv) == 2
    out, err = capsys.readouterr()
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert shown(value) in lines[0] and option in lines[0] and spec.rule.value in lines[0], lines[0]
    assert "Traceback" not in err and out == ""


CASES = [(c, dest, kind) for c, dest, spec in registered()
         for kind in hostile(spec.rule, Path("/nonexistent-base"), "x", "")]


@pytest.mark.parametrize("command, dest, kind", CASES, ids=[f"{c}:{d}:{k}" for c, d, k in CASES])
def test_each_path_option_refuses_each_hostile_path_with_one_line(command, dest, kind, tmp_path, capsys):
    spec = PATH_OPTIONS[command][dest]
    value = hostile(spec.rule, tmp_path / "h", "name", spec.suffixes[0] if spec.suffixes else "")[kind]
    argv = argv_for(command, dest, value, tmp_path / "ok")
    expect_one_line(argv, value, _name(_action(command, dest)), spec, capsys)


#: File names as users and scripts make them: any characters a name may hold (no separator, no NUL).
NAMES = st.text(st.characters(blacklist_categories=("Cs",), blacklist_characters="/\x00"), min_size=1, max_size=40)


@settings(max_examples=150, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(option=st.sampled_from(registered()), name=NAMES, data=st.data())
def test_hostile_paths_of_any_name_give_one_line_and_exit_2(option, name, data, tmp_path_factory, capsys):
    command, dest, spec = option
    base = tmp_path_factory.mktemp("p")
    cases = hostile(spec.rule, base / "h", name, spec.suffixes[0] if spec.suffixes else "")
    kind = data.draw(st.sampled_from(sorted(cases)), label="kind")
    value = cases[kind]
    argv = argv_for(command, dest, value, base / "ok")
    expect_one_line(argv, value, _name(_action(command, dest)), spec, capsys)


def test_a_writers_suffix_is_required_where_the_suffix_chooses_the_format(tmp_path, capsys):
    value = str(tmp_path / "bus.candump")
    expect_one_line(["emulate", "ur", "--can", "--can-log", value], value, "--can-log", PATH_OPTIONS["emulate ur"]["can_log"],
                    capsys)


@pytest.mark.parametrize("rule", list(PathRule))
def test_a_path_that_keeps_the_rule_passes(rule, tmp_path):
    value = _good(PathOption(rule), tmp_path)
    check_path(value, "--x", rule)
    if rule is PathRule.DIR:
        assert not os.path.exists(value), "the check makes nothing: the command does"
