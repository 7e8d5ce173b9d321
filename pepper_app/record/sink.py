"""Where the conversation's notes go: one `NoteSink` protocol, one fan-out, one dispatch.

A leaf appends `Note`s to the conversation; the runtime drains them each tick
and hands each one to a `NoteFanOut`, which calls the method of that note's
type on every sink, in the order the sinks were given. The runtime gives them
as store -> rerun -> terminal (`pepper_app.record.store_sink.StoreSink`,
`pepper_app.record.recording.RerunSink`,
`pepper_app.record.transcript.TranscriptPrinter`): a sink that raises stops the
fan-out there, so a line the terminal prints (a turn's "stored") is one the
store holds.

The dispatch over the note types is `handler`'s one `match` (checked exhaustive
by mypy), done once per note whatever the number of sinks; a sink only
overrides the methods of the notes it cares about, the others are no-ops.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Protocol, assert_never

from pepper_app.core.conversation import (
    AffectEstimated,
    Learned,
    LinkAbsence,
    Note,
    PersonAbsence,
    ResponseChosen,
    Said,
    SelfReported,
    TabletOutage,
    TurnCompleted,
)


@dataclass(frozen=True)
class NoteContext:
    """What a sink needs beside the note: who the person and the robot are right now."""

    user: str
    """The conversation's user id (the speaker of a user's `Said`)."""
    robot: str
    """The robot's id (the speaker of the robot's `Said`)."""


class NoteSink(Protocol):
    """Something the notes of a session are written to, one method per note type.

    Each method has a no-op default, so a sink subclasses this protocol and
    overrides only what it records. `close()` is called once, by the fan-out's
    owner, after the session's last note: a sink flushes what it itself holds,
    but does not close what it writes to (the store, the recording, the stream
    belong to whoever opened them).
    """

    def said(self, note: Said, ctx: NoteContext) -> None:
        return None

    def affect_estimated(self, note: AffectEstimated, ctx: NoteContext) -> None:
        return None

    def learned(self, note: Learned, ctx: NoteContext) -> None:
        return None

    def response_chosen(self, note: ResponseChosen, ctx: NoteContext) -> None:
        return None

    def self_reported(self, note: SelfReported, ctx: NoteContext) -> None:
        return None

    def turn_completed(self, note: TurnCompleted, ctx: NoteContext) -> None:
        return None

    def person_absence(self, note: PersonAbsence, ctx: NoteContext) -> None:
        return None

    def tablet_outage(self, note: TabletOutage, ctx: NoteContext) -> None:
        return None

    def link_absence(self, note: LinkAbsence, ctx: NoteContext) -> None:
        return None

    def close(self) -> None:
        return None


class NoteFanOut:
    """Hands each note to its sinks in order; the first that raises stops it there."""

    def __init__(self, sinks: Sequence[NoteSink]) -> None:
        self.sinks: tuple[NoteSink, ...] = tuple(sinks)
        self.closed = False

    def note(self, note: Note, ctx: NoteContext) -> None:
        """Call `note`'s method on every sink, in order (RuntimeError once closed)."""
        if self.closed:
            raise RuntimeError(f"a {type(note).__name__} note after the sinks were closed")
        handle = handler(note, ctx)
        for sink in self.sinks:
            handle(sink)

    def close(self) -> None:
        """Close every sink, in order, once; later notes are refused."""
        if self.closed:
            return
        self.closed = True
        for sink in self.sinks:
            sink.close()


def handler(note: Note, ctx: NoteContext) -> Callable[[NoteSink], None]:
    """The call that gives `note` to a sink: the one dispatch over the note types."""
    match note:
        case Said():
            return lambda sink: sink.said(note, ctx)
        case AffectEstimated():
            return lambda sink: sink.affect_estimated(note, ctx)
        case Learned():
            return lambda sink: sink.learned(note, ctx)
        case ResponseChosen():
            return lambda sink: sink.response_chosen(note, ctx)
        case SelfReported():
            return lambda sink: sink.self_reported(note, ctx)
        case TurnCompleted():
            return lambda sink: sink.turn_completed(note, ctx)
        case PersonAbsence():
            return lambda sink: sink.person_absence(note, ctx)
        case TabletOutage():
            return lambda sink: sink.tablet_outage(note, ctx)
        case LinkAbsence():
            return lambda sink: sink.link_absence(note, ctx)
        case _:
            assert_never(note)
