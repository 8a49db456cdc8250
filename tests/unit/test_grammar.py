"""The grammar and its stored parser.

The strict checks (no LALR conflict, no two terminals that can match the same text, found by
interegular) run here, once, and not at every user's start-up: a user's process loads the parser
that the first process stored under the cache (``ELEVES_CACHE/lark``).  The stored parser must be
the same parser, and the store must never be needed: a damaged, stale or unwritable one falls
back to building.
"""

from __future__ import annotations

import os
from pathlib import Path

import lark
import pytest

from eleves_cir.language import parser as P

from ..conftest import NETLISTS


@pytest.fixture
def fresh(tmp_path, monkeypatch):
    """A cache of this test only, and no parser of the process kept across it."""
    monkeypatch.setenv("ELEVES_CACHE", str(tmp_path / "cache"))
    P._lark.cache_clear()
    yield tmp_path / "cache" / "lark" / P._CACHE_FILE
    P._lark.cache_clear()


@pytest.fixture(scope="module")
def stored_bytes(tmp_path_factory) -> bytes:
    """The store of this grammar, as the first process writes it."""
    path = tmp_path_factory.mktemp("store") / P._CACHE_FILE
    P._store_parser(path, P.parser_cache_key(P.grammar_text()), P.build_parser())
    return path.read_bytes()


def _builds(monkeypatch) -> list[int]:
    """Count the parsers built (not loaded) from now on."""
    calls: list[int] = []
    real = P.build_parser

    def counting(*a, **k):
        calls.append(1)
        return real(*a, **k)
    monkeypatch.setattr(P, "build_parser", counting)
    return calls


def _tokens(tree) -> list[tuple]:
    """Every token of a tree with its position (lark's tree equality ignores positions)."""
    return [(t.type, str(t), t.line, t.column, t.end_line, t.end_column)
            for t in tree.scan_values(lambda v: isinstance(v, lark.Token))]


_SOURCES = sorted(NETLISTS.rglob("*.cir"))


def test_the_grammar_is_strict():
    """No shift/reduce conflict and no terminal collision: strict=True raises on either."""
    import interegular  # noqa: F401 - strict mode needs it: without it lark refuses strict
    parser = P.build_parser(strict=True)
    assert parser.parse("\nR1 a b resistor R=1\n", start="start") is not None


def test_strict_mode_does_find_a_collision():
    """The check above can fail: two terminals matching the same text are refused."""
    grammar = 'start: A | B\nA: /a+/\nB: /a[ab]*/\n'
    with pytest.raises(lark.exceptions.LexError, match="[Cc]ollision"):
        lark.Lark(grammar, parser="lalr", strict=True)
    lark.Lark(grammar, parser="lalr")  # tolerated without strict


def test_the_stored_parser_is_the_strict_parser(fresh, monkeypatch):
    strict = P.build_parser(strict=True)
    P._lark()                       # builds and stores
    assert fresh.is_file()
    P._lark.cache_clear()
    builds = _builds(monkeypatch)
    stored = P._lark()              # loads
    assert builds == []
    assert _SOURCES
    for path in _SOURCES:
        text = "\n" + path.read_text(encoding="utf-8").lstrip("\ufeff")
        try:
            want = strict.parse(text, start="start")
        except lark.exceptions.UnexpectedInput as exc:
            with pytest.raises(type(exc)) as got:
                stored.parse(text, start="start")
            assert (got.value.line, got.value.column) == (exc.line, exc.column)
            continue
        got = stored.parse(text, start="start")
        assert got == want, path
        assert _tokens(got) == _tokens(want), path
    # the same errors, expecting the same terminals (the parser's messages are made of them)
    for bad in ("\nR1 a b resistor R=\n", "\n.param = 3\n", "\nR1 a b resistor R=(1\n"):
        with pytest.raises(lark.exceptions.UnexpectedInput) as e1:
            strict.parse(bad, start="start")
        with pytest.raises(lark.exceptions.UnexpectedInput) as e2:
            stored.parse(bad, start="start")
        assert (e1.value.line, e1.value.column) == (e2.value.line, e2.value.column)
        assert getattr(e1.value, "expected", None) == getattr(e2.value, "expected", None)
    assert stored.parse("2*x + 1", start="expr") == strict.parse("2*x + 1", start="expr")


def _flipped_but_loadable(data: bytes) -> bytes:
    """``data`` with one bit of its pickled tables flipped such that lark loads it without
    complaint (a different parser): only the store's checksum tells."""
    import io
    head = len(data) - len(data.split(b"\n", 3)[3])
    for k in range(head + (len(data) - head) // 2, len(data), 31):
        bad = data[:k] + bytes([data[k] ^ 0x01]) + data[k + 1:]
        try:
            lark.Lark.load(io.BytesIO(bad[head:]))
        except Exception:  # noqa: BLE001
            continue
        return bad
    raise AssertionError("no loadable one-bit change found")


@pytest.mark.parametrize("damage", ["garbage", "truncated", "flipped", "empty", "header only",
                                    "a folder"])
def test_a_damaged_store_is_rebuilt(fresh, monkeypatch, stored_bytes, damage):
    data = stored_bytes
    fresh.parent.mkdir(parents=True)
    if damage == "garbage":
        fresh.write_bytes(os.urandom(len(data)))
    elif damage == "truncated":
        fresh.write_bytes(data[: len(data) // 2])
    elif damage == "flipped":  # one bit of the tables changed, which lark itself would load
        fresh.write_bytes(_flipped_but_loadable(data))
    elif damage == "empty":
        fresh.write_bytes(b"")
    elif damage == "header only":
        fresh.write_bytes(P._CACHE_MAGIC)
    else:
        fresh.mkdir()
    P._lark.cache_clear()
    builds = _builds(monkeypatch)
    parser = P._lark()
    assert builds == [1]
    assert parser.parse("\nR1 a b resistor R=1\n", start="start") is not None
    if damage != "a folder":  # stored again, whole: the next process loads it
        P._lark.cache_clear()
        P._lark()
        assert builds == [1]


def test_a_grammar_or_option_change_invalidates_the_store(fresh, monkeypatch):
    text = P.grammar_text()
    key = P.parser_cache_key(text)
    assert P.parser_cache_key(text + "\n// a comment\n") != key
    monkeypatch.setattr(P, "_LARK_OPTIONS", {**P._LARK_OPTIONS, "maybe_placeholders": False})
    assert P.parser_cache_key(text) != key
    monkeypatch.undo()
    monkeypatch.setenv("ELEVES_CACHE", str(fresh.parent.parent))
    # a store left by another grammar (an older checkout) is not loaded, and is replaced
    other = text + "\n// another version of the grammar\n"
    fresh.parent.mkdir(parents=True)
    P._store_parser(fresh, P.parser_cache_key(other), P.build_parser(other))
    assert P._load_stored_parser(fresh, key) is None
    builds = _builds(monkeypatch)
    P._lark()
    assert builds == [1]
    assert P._load_stored_parser(fresh, key) is not None


@pytest.mark.parametrize("where", ["a file", "unwritable"])
def test_an_unusable_cache_folder_only_costs_the_build(tmp_path, monkeypatch, where):
    if where == "a file":
        (tmp_path / "f").write_text("")
        monkeypatch.setenv("ELEVES_CACHE", str(tmp_path / "f"))
    else:
        monkeypatch.setenv("ELEVES_CACHE", "/proc/eleves-cache")  # not writable, even by root
    P._lark.cache_clear()
    try:
        builds = _builds(monkeypatch)
        parser = P._lark()
        assert builds == [1]
        assert parser.parse("2*x", start="expr") is not None
    finally:
        P._lark.cache_clear()


def test_the_store_is_written_whole(fresh, monkeypatch):
    """Written through a temporary file and a rename: no temporary left, the header complete."""
    P._lark()
    assert sorted(p.name for p in fresh.parent.iterdir()) == [P._CACHE_FILE]
    data = fresh.read_bytes()
    assert data.startswith(P._CACHE_MAGIC + P.parser_cache_key(P.grammar_text()).encode() + b"\n")


# ---------------------------------------------------------------------------------------------
# the library's statements kept on disk

def _deep(x):
    """Every field of a statement tree, those left out of == included (spans, unit words)."""
    import dataclasses
    if dataclasses.is_dataclass(x) and not isinstance(x, type):
        return (type(x).__name__,) + tuple((f.name, _deep(getattr(x, f.name)))
                                           for f in dataclasses.fields(x))
    if isinstance(x, (list, tuple)):
        return tuple(_deep(v) for v in x)
    if isinstance(x, dict):
        return tuple(sorted((k, _deep(v)) for k, v in x.items()))
    return (type(x).__name__, x)


def _library_files():
    from eleves_cir.paths import library_dir
    lib = library_dir()
    return [(f"lib/{p.relative_to(lib).as_posix()}", p.read_text(encoding="utf-8"))
            for p in sorted(lib.rglob("*.cir"))]


@pytest.fixture
def no_memory(monkeypatch):
    """No statements kept in the process: each parse_text reads the disk store or parses."""
    class Forget(dict):
        def __setitem__(self, key, value):
            pass
    monkeypatch.setattr(P, "_PARSED", Forget())


def test_stored_statements_are_the_parsed_ones(fresh, monkeypatch, no_memory):
    files = _library_files()
    parsed = [P.parse_text(text, name) for name, text in files]
    store = fresh.parent.parent / "parsed"
    assert len(list(store.glob("*.pickle"))) == len(files)
    parses: list[str] = []
    real = P._parse_tree
    monkeypatch.setattr(P, "_parse_tree", lambda text, file: parses.append(file) or real(text, file))
    loaded = [P.parse_text(text, name) for name, text in files]
    assert parses == []
    for (name, _), a, b in zip(files, parsed, loaded):
        assert _deep(a) == _deep(b), name


def test_a_users_netlist_is_not_stored(fresh, tmp_path, no_memory):
    P.parse_text("R1 a b resistor R=1\n", str(tmp_path / "mine.cir"))
    assert not (fresh.parent.parent / "parsed").exists() or not any(
        (fresh.parent.parent / "parsed").iterdir())


@pytest.mark.parametrize("damage", ["garbage", "flipped", "empty", "not a list"])
def test_damaged_stored_statements_are_parsed_again(fresh, monkeypatch, no_memory, damage):
    import pickle
    name, text = _library_files()[0]
    want = _deep(P.parse_text(text, name))
    (path,) = (fresh.parent.parent / "parsed").glob("*.pickle")
    data = path.read_bytes()
    if damage == "garbage":
        path.write_bytes(os.urandom(len(data)))
    elif damage == "flipped":
        k = len(data) // 2
        path.write_bytes(data[:k] + bytes([data[k] ^ 0x01]) + data[k + 1:])
    elif damage == "empty":
        path.write_bytes(b"")
    else:  # a well-formed store of something else
        import hashlib
        payload = pickle.dumps({"not": "statements"})
        path.write_bytes(P._STORE_MAGIC + hashlib.sha256(payload).hexdigest().encode() + b"\n"
                         + payload)
    parses: list[str] = []
    real = P._parse_tree
    monkeypatch.setattr(P, "_parse_tree", lambda t, f: parses.append(f) or real(t, f))
    assert _deep(P.parse_text(text, name)) == want
    assert parses == [name]


def test_a_code_or_text_change_is_a_new_store(fresh, monkeypatch, no_memory):
    name, text = _library_files()[0]
    first = P._library_store(name, text)
    assert P._library_store(name, text + "\n* a comment\n") != first
    assert P._library_store("lib/other.cir", text) != first
    P._statements_key.cache_clear()
    real = Path.read_bytes

    def edited(self):  # as if syntax.py had changed
        data = real(self)
        return data + b"\n# changed\n" if self.name == "syntax.py" else data
    monkeypatch.setattr(Path, "read_bytes", edited)
    try:
        assert P._library_store(name, text) != first
    finally:
        monkeypatch.undo()
        P._statements_key.cache_clear()
