"""The conversation as it streams to the terminal: who said what, how they felt, the reward."""

from __future__ import annotations

from typing import TextIO

from pepper_app.core.conversation import (
    AffectEstimated,
    Learned,
    LinkAbsence,
    PersonAbsence,
    ResponseChosen,
    Said,
    SelfReported,
    TabletOutage,
    TurnCompleted,
)
from pepper_app.record.sink import NoteContext, NoteSink


class TranscriptPrinter(NoteSink):
    """The terminal's sink: notes as lines like `[  12.3 s] pepper: Hello!`.

    Silent without a stream.

    The runtime fans notes out to it last (`pepper_app.record.sink`), so a line it
    prints is about a note the store already holds.
    """

    def __init__(self, out: TextIO | None, *, robot_name: str = "pepper") -> None:
        self.out = out
        self.robot_name = robot_name

    def _line(self, text: str) -> None:
        if self.out is not None:
            self.out.write(text + "\n")
            self.out.flush()

    def said(self, note: Said, ctx: NoteContext) -> None:
        who = self.robot_name if note.speaker == "robot" else ctx.user
        self._line(f"[{note.t:7.1f} s] {who}: {note.text}")

    def affect_estimated(self, note: AffectEstimated, ctx: NoteContext) -> None:
        a = note.affect.fused
        used = "+".join(sorted(note.affect.per_modality)) or "no modality"
        self._line(
            f"{'':11}affect: {a.emotion} (valence {a.valence:+.2f}, arousal {a.arousal:+.2f},"
            f" confidence {a.confidence:.2f}; {used}) reward {note.reward:+.2f}"
        )

    def response_chosen(self, note: ResponseChosen, ctx: NoteContext) -> None:
        if note.rejected:
            self._line(f"{'':11}response: {note.response.source}")

    def learned(self, note: Learned, ctx: NoteContext) -> None:
        stats = note.stats
        state = (
            f"updated (kl {stats.kl:.3f}, beta {stats.beta:.3f})"
            if stats.updated
            else f"buffered {stats.buffer_size}"
        )
        self._line(f"{'':11}learn: score {note.score:+.2f}, {state}")

    def self_reported(self, note: SelfReported, ctx: NoteContext) -> None:
        self._line(
            f"[{note.t:7.1f} s] {ctx.user} (SAM): "
            f"valence {note.valence}/9, arousal {note.arousal}/9"
        )

    def person_absence(self, note: PersonAbsence, ctx: NoteContext) -> None:
        who = note.person or ctx.user
        self._line(
            f"[{note.t:7.1f} s] {who} unseen: pausing"
            if note.phase == "lost"
            else f"[{note.t:7.1f} s] {who} seen again after {note.unseen_s:.1f} s: resuming"
            if note.phase == "back"
            else f"[{note.t:7.1f} s] {who} unseen for {note.unseen_s:.1f} s: the person left"
        )

    def tablet_outage(self, note: TabletOutage, ctx: NoteContext) -> None:
        self._line(
            f"[{note.t:7.1f} s] tablet ({note.questionnaire}): {note.reason}: waiting"
            if note.phase == "lost"
            else f"[{note.t:7.1f} s] tablet ({note.questionnaire}) back after "
            f"{note.down_s:.1f} s: showing the page again"
            if note.phase == "back"
            else f"[{note.t:7.1f} s] tablet ({note.questionnaire}) recorded as missing: "
            f"{note.reason}"
        )

    def link_absence(self, note: LinkAbsence, ctx: NoteContext) -> None:
        self._line(
            f"[{note.t:7.1f} s] {note.link} away: {note.meanwhile}"
            f" (waiting up to {note.limit_s:g} s)"
            if note.phase == "lost"
            else f"[{note.t:7.1f} s] {note.link} back after {note.away_s:.1f} s: resuming"
            if note.phase == "back"
            else f"[{note.t:7.1f} s] {note.link} away for {note.away_s:.1f} s"
            f" (limit {note.limit_s:g} s): ending the session"
        )

    def turn_completed(self, note: TurnCompleted, ctx: NoteContext) -> None:
        turn = note.turn
        reward = "n/a" if turn.reward is None else f"{turn.reward:+.2f}"
        self._line(f"{'':11}-- turn {turn.index + 1} ({turn.topic}) stored, reward {reward}")

    def text(self, line: str) -> None:
        self._line(line)
