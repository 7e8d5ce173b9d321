"""The note sinks: one dispatch over every Note type, fanned out store -> rerun -> terminal."""

from __future__ import annotations

import io
import typing
from pathlib import Path

import pytest

from pepper_app.core.conversation import (
    LinkAbsence,
    Note,
    Said,
    SelfReported,
    TurnCompleted,
    TurnDraft,
)
from pepper_app.record.recording import RerunSink, Viz
from pepper_app.record.sink import NoteContext, NoteFanOut, NoteSink
from pepper_app.record.store import SessionStore, StoreError
from pepper_app.record.store_sink import StoreSink
from pepper_app.record.transcript import TranscriptPrinter

CTX = NoteContext(user="alice", robot="pepper")
NOTE_TYPES: tuple[type, ...] = typing.get_args(Note)
HANDLERS = tuple(name for name in vars(NoteSink) if not name.startswith("_") and name != "close")


class Spy(NoteSink):
    """Records `(sink name, method, note type)` for every call, in a shared log."""

    def __init__(self, name: str, log: list[tuple[str, str, type]], fail: bool = False) -> None:
        self.name = name
        self.log = log
        self.fail = fail
        self.closed = 0

    def close(self) -> None:
        self.closed += 1
        self.log.append((self.name, "close", type(None)))


def _record(method: str) -> typing.Callable[[Spy, object, NoteContext], None]:
    def record(self: Spy, note: object, ctx: NoteContext) -> None:
        self.log.append((self.name, method, type(note)))
        if self.fail:
            raise StoreError(f"{self.name} refused {type(note).__name__}")

    return record


for _method in HANDLERS:
    setattr(Spy, _method, _record(_method))


def _bare(cls: type) -> Note:
    """An instance of a note type without its fields: the dispatch only looks at the type."""
    return typing.cast(Note, object.__new__(cls))


def test_the_note_union_is_what_the_sinks_are_written_against() -> None:
    assert len(NOTE_TYPES) == len(HANDLERS) == 9


@pytest.mark.parametrize("cls", NOTE_TYPES, ids=lambda c: c.__name__)
def test_every_note_type_has_one_handler_that_a_session_sink_implements(cls: type) -> None:
    log: list[tuple[str, str, type]] = []
    NoteFanOut([Spy("spy", log)]).note(_bare(cls), CTX)
    assert len(log) == 1, f"{cls.__name__} dispatched to {log}"
    (_, method, seen) = log[0]
    assert seen is cls
    # the type's own method (said for Said, turn_completed for TurnCompleted, ...)
    snake = "".join(f"_{c.lower()}" if c.isupper() else c for c in cls.__name__).lstrip("_")
    assert method == snake
    # ... and some sink of a session does something with it (not only the no-op default)
    sinks = (StoreSink, RerunSink, TranscriptPrinter)
    assert any(getattr(s, method) is not getattr(NoteSink, method) for s in sinks), (
        f"no sink handles {cls.__name__}"
    )


def test_the_handlers_are_one_per_type() -> None:
    log: list[tuple[str, str, type]] = []
    fan_out = NoteFanOut([Spy("spy", log)])
    for cls in NOTE_TYPES:
        fan_out.note(_bare(cls), CTX)
    assert sorted(method for _, method, _ in log) == sorted(HANDLERS)


def test_something_that_is_not_a_note_is_refused() -> None:
    with pytest.raises(AssertionError):
        NoteFanOut([]).note(typing.cast(Note, "hello"), CTX)


def test_notes_go_to_the_sinks_in_order() -> None:
    log: list[tuple[str, str, type]] = []
    fan_out = NoteFanOut([Spy("store", log), Spy("rerun", log), Spy("terminal", log)])
    fan_out.note(Said(1.0, "robot", "hi"), CTX)
    fan_out.note(SelfReported(2.0, 7, 3), CTX)
    assert log == [
        ("store", "said", Said),
        ("rerun", "said", Said),
        ("terminal", "said", Said),
        ("store", "self_reported", SelfReported),
        ("rerun", "self_reported", SelfReported),
        ("terminal", "self_reported", SelfReported),
    ]


def test_a_sink_that_fails_stops_the_later_ones() -> None:
    log: list[tuple[str, str, type]] = []
    fan_out = NoteFanOut([Spy("store", log, fail=True), Spy("rerun", log), Spy("terminal", log)])
    with pytest.raises(StoreError, match="store refused Said"):
        fan_out.note(Said(1.0, "user", "hi"), CTX)
    assert log == [("store", "said", Said)]


def test_close_closes_each_sink_once_in_order_and_refuses_later_notes() -> None:
    log: list[tuple[str, str, type]] = []
    sinks = [Spy("store", log), Spy("rerun", log), Spy("terminal", log)]
    fan_out = NoteFanOut(sinks)
    fan_out.close()
    fan_out.close()
    assert [name for name, _, _ in log] == ["store", "rerun", "terminal"]
    assert [s.closed for s in sinks] == [1, 1, 1]
    with pytest.raises(RuntimeError, match="after the sinks were closed"):
        fan_out.note(Said(1.0, "user", "late"), CTX)


def _turn(index: int) -> TurnCompleted:
    draft = TurnDraft(index=index, started_at=float(index), topic="weather", reward=0.5)
    draft.ended_at = index + 0.5
    return TurnCompleted(index + 0.5, draft)


def test_the_terminal_prints_only_what_the_store_took(tmp_path: Path) -> None:
    out = io.StringIO()
    with SessionStore(tmp_path / "s.sqlite") as store:
        sid = store.start_session(
            robot_id="pepper",
            user_id="alice",
            persona=None,
            tree="session",
            condition="session",
            seed=0,
            config_json="{}",
            started_at=0.0,
        )
        store_sink = StoreSink(store)
        store_sink.opened(sid)
        fan_out = NoteFanOut(
            [store_sink, RerunSink(Viz(None, recording_id="t")), TranscriptPrinter(out)]
        )
        fan_out.note(_turn(0), CTX)
        with pytest.raises(StoreError):
            fan_out.note(_turn(0), CTX)  # the same turn index again: the store refuses it
        fan_out.note(_turn(1), CTX)
        stored = [t.index for t in store.turns(sid)]
    printed = [line for line in out.getvalue().splitlines() if "stored" in line]
    assert stored == [0, 1] == [t.index for t in store_sink.turns]
    assert printed == [
        f"{'':11}-- turn 1 (weather) stored, reward +0.50",
        f"{'':11}-- turn 2 (weather) stored, reward +0.50",
    ]


def test_a_link_lost_before_the_record_opens_is_stored_when_it_does(tmp_path: Path) -> None:
    with SessionStore(tmp_path / "s.sqlite") as store:
        sink = StoreSink(store)
        fan_out = NoteFanOut([sink])
        fan_out.note(LinkAbsence(1.0, "policy server", "lost", 0.0, 30.0, "pausing"), CTX)
        sid = store.start_session(
            robot_id="pepper",
            user_id="alice",
            persona=None,
            tree="session",
            condition="session",
            seed=0,
            config_json="{}",
            started_at=0.0,
        )
        assert store.events(sid) == []
        sink.opened(sid)
        assert store.events(sid) == [(1.0, "policy_server_lost", {"away_s": 0.0, "limit_s": 30.0})]
