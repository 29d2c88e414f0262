"""MkDocs hook: the command reference written from the commands' own argparse parsers.

A page line `<!-- argparse: hil cfg check -->` becomes that command's usage and a table of every argument (names,
metavar, choices, default, help) as `hil.cli.build_tree()` / `pcb_tools.cli.build_tree()` build them, so an option
added to a parser is in the docs at the next build. After the pages are read, a command of either tree that no page
names fails the build (an error, so `mkdocs build --strict` and plain builds alike stop), as does a marker that
names no command.

No plugin does this for argparse as it is used here (a lazily built tree of subparsers): mkdocs-click reads Click,
and the argparse ones on the registry are single-release projects that import a parser by a module attribute.
"""

from __future__ import annotations

import argparse
import re
from typing import Any

from mkdocs.exceptions import PluginError

MARKER = re.compile(r"^<!-- argparse: (?P<path>[a-z0-9 -]+?) -->$", re.MULTILINE)

_rendered: set[str] = set()


def _trees() -> dict[str, argparse.ArgumentParser]:
    from hil.cli import build_tree as hil_tree
    from pcb_tools.cli import build_tree as pcb_tree

    return {"hil": hil_tree().parser, "pcb-tools": pcb_tree().parser}


def _subparsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return dict(action.choices)
    return {}


def commands() -> dict[str, argparse.ArgumentParser]:
    """Every leaf command of both trees by its full path ("hil cfg check", "pcb-tools check")."""
    found: dict[str, argparse.ArgumentParser] = {}

    def walk(path: str, parser: argparse.ArgumentParser) -> None:
        children = _subparsers(parser)
        if not children:
            found[path] = parser
        for name, child in children.items():
            walk(f"{path} {name}", child)

    for prog, parser in _trees().items():
        walk(prog, parser)
    return found


def _cell(text: str) -> str:
    return " ".join(text.split()).replace("|", "\\|")


def _names(action: argparse.Action) -> str:
    if not action.option_strings:
        metavar = action.metavar or action.dest
        suffix = " ..." if action.nargs in ("+", "*") else ""
        return f"`{metavar}{suffix}`"
    takes_value = action.nargs != 0
    metavar = action.metavar or (action.dest.upper() if takes_value else "")
    if isinstance(metavar, tuple):
        metavar = " ".join(metavar)
    return ", ".join(f"`{o} {metavar}`" if takes_value and metavar else f"`{o}`" for o in action.option_strings)


def _default(action: argparse.Action) -> str:
    if not action.option_strings or action.nargs == 0 or action.default in (None, argparse.SUPPRESS):
        return ""
    return f"`{action.default}`"


def render(path: str, parser: argparse.ArgumentParser) -> str:
    """The markdown for one command: its description, its usage and its arguments."""
    usage = parser.format_usage().removeprefix("usage: ").strip()
    rows = ["| argument | default | meaning |", "| --- | --- | --- |"]
    for action in parser._actions:
        if isinstance(action, argparse._HelpAction) or action.help == argparse.SUPPRESS:
            continue
        meaning = _cell(action.help or "")
        if "%(" in meaning:
            meaning = meaning % {"default": action.default, "prog": path}
        if action.choices is not None and not isinstance(action, argparse._SubParsersAction):
            meaning += f" (one of: {', '.join(f'`{c}`' for c in action.choices)})"
        rows.append(f"| {_names(action)} | {_default(action)} | {meaning} |")
    description = _cell(parser.description or "")
    return "\n".join([description, "", "```text", " ".join(usage.split()), "```", "", *rows, ""])


def on_page_markdown(markdown: str, page: Any, config: Any, files: Any) -> str:
    known = commands()

    def replace(match: re.Match[str]) -> str:
        path = match.group("path")
        if path not in known:
            raise PluginError(f"{page.file.src_path}: '{match.group(0)}' names no command (known: {sorted(known)})")
        _rendered.add(path)
        return render(path, known[path])

    return MARKER.sub(replace, markdown)


def on_env(env: Any, config: Any, files: Any) -> Any:
    missing = sorted(set(commands()) - _rendered)
    if missing:
        raise PluginError(f"commands without a reference page (add '<!-- argparse: PATH -->'): {missing}")
    return env
