"""Random and hostile board files: nothing but `InputError` escapes, and its message names the file and a key."""

import json
import math
import re
import tomllib

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hil.board import DEFAULT_BOARD, load_board
from hil.errors import InputError
from pcb_tools.checks import STATUSES, run_checks

DEFAULT = tomllib.loads(DEFAULT_BOARD.read_text())
# "<key path>: <rule>", the key path as TomlTable writes it (an unknown key may be any text)
KEY_RULE = re.compile(r"^(.+?): (is required|must |is not a known key|lists )", re.S)


def toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
    if isinstance(v, str):
        return json.dumps(v)              # JSON's escapes are TOML's (lone surrogates make invalid TOML: fine too)
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{json.dumps(k)} = {toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(v)


def to_toml(doc: dict) -> str:
    return "\n".join(f"{json.dumps(k)} = {toml_value(v)}" for k, v in doc.items()) + "\n"


scalars = st.one_of(
    st.booleans(), st.integers(), st.integers(min_value=-(10**400), max_value=10**400),
    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=12),
    st.sampled_from(["", "\x00", "a" * 5000, "../../etc/passwd", "x/" * 300, "ring_ssm.cfg", "nul\x00.cfg"]),
)
values = st.recursive(scalars, lambda inner: st.one_of(
    st.lists(inner, max_size=4), st.dictionaries(st.text(max_size=6), inner, max_size=3)), max_leaves=8)


def paths(doc, prefix=()):
    """Every (path, value) in the document, tables and lists included."""
    for k, v in (doc.items() if isinstance(doc, dict) else enumerate(doc)):
        yield prefix + (k,), v
        if isinstance(v, (dict, list)):
            yield from paths(v, prefix + (k,))


ALL_PATHS = [p for p, _ in paths(DEFAULT)]


def set_path(doc, path, value):
    node = doc
    for k in path[:-1]:
        node = node[k]
    if value is DELETE:
        del node[path[-1]]
    else:
        node[path[-1]] = value


DELETE = object()


@st.composite
def mutated_boards(draw):
    doc = json.loads(json.dumps(DEFAULT))
    for _ in range(draw(st.integers(1, 4))):
        live = [p for p, _ in paths(doc)]
        if not live:
            break
        path = draw(st.sampled_from(live))
        action = draw(st.sampled_from(["replace", "delete", "unknown"]))
        try:
            if action == "replace":
                set_path(doc, path, draw(values))
            elif action == "delete":
                set_path(doc, path, DELETE)
            else:
                parent = doc
                for k in path[:-1]:
                    parent = parent[k]
                if isinstance(parent, dict):
                    parent[draw(st.text(min_size=1, max_size=8))] = draw(values)
        except (KeyError, IndexError, TypeError):
            pass
    return doc


def check_error(err: InputError, path) -> None:
    text = str(err)
    assert text.startswith(f"{path}: "), text
    rest = text[len(f"{path}: "):]
    assert rest.startswith(("not valid TOML", "not UTF-8 text", "binary data")) or KEY_RULE.match(rest), text


@settings(max_examples=150, suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(doc=mutated_boards())
def test_mutated_board_files_load_or_raise_input_error_naming_file_and_key(tmp_path, doc):
    path = tmp_path / "board.toml"
    path.write_text(to_toml(doc), encoding="utf-8", errors="surrogatepass")
    try:
        board = load_board(path)
    except InputError as err:
        check_error(err, path)
    else:
        assert len(board.slots) >= 1 and all(1 <= s.hub_port <= board.hub.ports for s in board.slots)
        assert all(c.status in STATUSES for c in run_checks(board))     # any board that loads can be checked


@settings(max_examples=100, suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(raw=st.one_of(st.binary(max_size=300), st.text(max_size=300).map(lambda t: t.encode("utf-8", "surrogatepass")),
                     st.integers(0, len(DEFAULT_BOARD.read_bytes())).map(lambda n: DEFAULT_BOARD.read_bytes()[:n])))
def test_random_bytes_and_truncated_board_files_raise_only_input_error(tmp_path, raw):
    path = tmp_path / "board.toml"
    path.write_bytes(raw)
    try:
        load_board(path)
    except InputError as err:
        check_error(err, path)


def test_the_writer_reproduces_the_default_board(tmp_path):
    path = tmp_path / "board.toml"
    path.write_text(to_toml(DEFAULT))
    board, default = load_board(path), load_board()
    assert (board.power, board.hub, board.crystal, board.timing) == (default.power, default.hub, default.crystal,
                                                                      default.timing)
    assert [(s.index, s.angle_deg, s.hub_port, s.cfg) for s in board.slots] == [
        (s.index, s.angle_deg, s.hub_port, s.cfg) for s in default.slots]


HOSTILE = [10**400, -(10**400), float("nan"), float("inf"), "\x00", "a" * 5000, "x/" * 3000, True, [], {}, [[1, 2]],
           -1, 0, 2**63 - 1]


def test_every_key_with_every_hostile_value_raises_only_input_error(tmp_path):
    path = tmp_path / "board.toml"
    leaves = [p for p, v in paths(DEFAULT) if not isinstance(v, (dict, list)) or p[-1] in ("mount", "slot")]
    for leaf in leaves:
        for value in HOSTILE:
            doc = json.loads(json.dumps(DEFAULT))
            set_path(doc, leaf, value)
            path.write_text(to_toml(doc))
            try:
                load_board(path)
            except InputError as err:
                check_error(err, path)
