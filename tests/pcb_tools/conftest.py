"""Board-file variants for the board tests: the shipped ring6.toml with a few lines changed."""

from pathlib import Path

import pytest

from hil.board import DEFAULT_BOARD, Board, load_board


@pytest.fixture
def board_variant(tmp_path: Path):
    """`board_variant({"old line": "new line", ...})` -> the default board with those exact lines replaced."""
    def make(edits: dict[str, str], name: str = "variant.toml") -> Board:
        text = DEFAULT_BOARD.read_text()
        for old, new in edits.items():
            assert old in text, f"the default board has no line {old!r}"
            text = text.replace(old, new)
        path = tmp_path / name
        path.write_text(text)
        return load_board(path)
    return make
