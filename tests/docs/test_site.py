"""The docs site's contracts that a build alone does not show: code cites pages and headings that exist (and no README
paragraph), every command has its reference section, and README.md stays one screen that points into the site."""

from __future__ import annotations

import importlib.util
import re
from pathlib import Path

from markdown.extensions.toc import slugify

REPO = Path(__file__).resolve().parents[2]
DOCS = REPO / "docs"
CODE = ["hil", "fixtures", "pcb_tools", "tests", "bench", "firmware", "rigs", "Makefile", "conftest.py", ".ci"]
CITATION = re.compile(r"docs/(?P<page>[\w/.-]+?\.md)(?:#(?P<anchor>[\w-]+))?")
HEADING = re.compile(r"^#{1,6} (?P<title>.+?)\s*$", re.MULTILINE)
#: how code cited the README's paragraphs: by quoted title, by section, by "the README's ..."
CITES_README = re.compile(r"README (?:\"|section)|README's|(?:in|see|listed in|compared in|and) the README\b")
FENCED = re.compile(r"^```.*?^```", re.MULTILINE | re.DOTALL)


def _code_files() -> list[Path]:
    files: list[Path] = []
    for name in CODE:
        path = REPO / name
        candidates = [path] if path.is_file() else [p for p in path.rglob("*") if p.is_file()]
        files += [p for p in candidates if p.suffix in ("", ".py", ".toml", ".c", ".h", ".md", ".cfg")
                  and "build" not in p.parts and "__pycache__" not in p.parts]
    return files


def anchors(page: Path) -> set[str]:
    """The heading ids MkDocs gives a page (its toc extension's slugs), fenced blocks left out."""
    text = FENCED.sub("", page.read_text(encoding="utf-8"))
    return {slugify(re.sub(r"[`*]", "", m.group("title")), "-") for m in HEADING.finditer(text)}


def test_anchors_are_the_slugs_mkdocs_makes() -> None:
    page = DOCS / "guides" / "can.md"
    assert {"safety-channel-on-can", "the-stop-channel", "emulated-pieces"} <= anchors(page)


def test_code_cites_docs_pages_and_headings_that_exist() -> None:
    broken = []
    cited = 0
    for path in _code_files():
        for m in CITATION.finditer(path.read_text(encoding="utf-8", errors="replace")):
            cited += 1
            page = DOCS / m.group("page")
            where = f"{path.relative_to(REPO)}: {m.group(0)}"
            if not page.is_file():
                broken.append(f"{where}: no such page")
            elif m.group("anchor") and m.group("anchor") not in anchors(page):
                broken.append(f"{where}: no such heading (has {sorted(anchors(page))})")
    assert cited >= 10, f"only {cited} citations of docs pages found: is the pattern still right?"
    assert not broken, broken


def test_no_code_cites_a_readme_paragraph() -> None:
    citing = [f"{p.relative_to(REPO)}:{n}: {line.strip()}"
              for p in _code_files() if p.name != "README.md" and p != Path(__file__)
              for n, line in enumerate(p.read_text(encoding="utf-8", errors="replace").splitlines(), 1)
              if CITES_README.search(line)]
    assert not citing, citing


def test_every_command_has_its_reference_section() -> None:
    spec = importlib.util.spec_from_file_location("argparse_reference", DOCS / "hooks" / "argparse_reference.py")
    assert spec is not None and spec.loader is not None
    hook = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(hook)
    named = {m.group("path") for page in DOCS.rglob("*.md")
             for m in hook.MARKER.finditer(page.read_text(encoding="utf-8"))}
    commands = hook.commands()
    assert {"hil cfg check", "hil emulate ur", "hil lab export", "pcb-tools check"} <= set(commands)
    assert set(commands) - named == set(), "commands without '<!-- argparse: PATH -->' on a reference page"
    assert named - set(commands) == set(), "markers naming no command"
    text = hook.render("hil emulate ur", commands["hil emulate ur"])
    for option in ("--host HOST", "--series SERIES", "--can-srvt-ms MS", "--realtime POLICY"):
        assert f"`{option}`" in text, option


def test_the_readme_is_one_screen_that_points_into_the_site() -> None:
    readme = (REPO / "README.md").read_text(encoding="utf-8")
    assert len(readme.splitlines()) <= 30
    assert "## " not in readme
    for page in re.findall(r"\]\((docs/[\w/.-]+\.md)\)", readme):
        assert (REPO / page).is_file(), page
    assert "docs/index.md" in readme
