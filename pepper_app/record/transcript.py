"""The conversation as it streams to the terminal: who said what, how they felt, the reward."""

from __future__ import annotations

from typing import TextIO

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


class TranscriptPrinter:
    """Formats notes as lines like `[  12.3 s] pepper: Hello!`; silent without a stream."""

    def __init__(self, out: TextIO | None, *, robot_name: str = "pepper") -> None:
        self.out = out
        self.robot_name = robot_name

    def _line(self, text: str) -> None:
        if self.out is not None:
            self.out.write(text + "\n")
            self.out.flush()

    def note(self, note: Note, user: str) -> None:
        if isinstance(note, Said):
            who = self.robot_name if note.speaker == "robot" else user
            self._line(f"[{note.t:7.1f} s] {who}: {note.text}")
        elif isinstance(note, AffectEstimated):
            a = note.affect.fused
            used = "+".join(sorted(note.affect.per_modality)) or "no modality"
            self._line(
                f"{'':11}affect: {a.emotion} (valence {a.valence:+.2f}, arousal {a.arousal:+.2f},"
                f" confidence {a.confidence:.2f}; {used}) reward {note.reward:+.2f}"
            )
        elif isinstance(note, ResponseChosen):
            if note.rejected:
                self._line(f"{'':11}response: {note.response.source}")
        elif isinstance(note, Learned):
            stats = note.stats
            state = (
                f"updated (kl {stats.kl:.3f}, beta {stats.beta:.3f})"
                if stats.updated
                else f"buffered {stats.buffer_size}"
            )
            self._line(f"{'':11}learn: score {note.score:+.2f}, {state}")
        elif isinstance(note, SelfReported):
            self._line(
                f"[{note.t:7.1f} s] {user} (SAM): "
                f"valence {note.valence}/9, arousal {note.arousal}/9"
            )
        elif isinstance(note, PersonAbsence):
            who = note.person or user
            self._line(
                f"[{note.t:7.1f} s] {who} unseen: pausing"
                if note.phase == "lost"
                else f"[{note.t:7.1f} s] {who} seen again after {note.unseen_s:.1f} s: resuming"
                if note.phase == "back"
                else f"[{note.t:7.1f} s] {who} unseen for {note.unseen_s:.1f} s: the person left"
            )
        elif isinstance(note, TabletOutage):
            self._line(
                f"[{note.t:7.1f} s] tablet ({note.questionnaire}): {note.reason}: waiting"
                if note.phase == "lost"
                else f"[{note.t:7.1f} s] tablet ({note.questionnaire}) back after "
                f"{note.down_s:.1f} s: showing the page again"
                if note.phase == "back"
                else f"[{note.t:7.1f} s] tablet ({note.questionnaire}) recorded as missing: "
                f"{note.reason}"
            )
        elif isinstance(note, LinkAbsence):
            self._line(
                f"[{note.t:7.1f} s] {note.link} away: {note.meanwhile}"
                f" (waiting up to {note.limit_s:g} s)"
                if note.phase == "lost"
                else f"[{note.t:7.1f} s] {note.link} back after {note.away_s:.1f} s: resuming"
                if note.phase == "back"
                else f"[{note.t:7.1f} s] {note.link} away for {note.away_s:.1f} s"
                f" (limit {note.limit_s:g} s): ending the session"
            )
        elif isinstance(note, TurnCompleted):
            turn = note.turn
            reward = "n/a" if turn.reward is None else f"{turn.reward:+.2f}"
            self._line(f"{'':11}-- turn {turn.index + 1} ({turn.topic}) stored, reward {reward}")

    def text(self, line: str) -> None:
        self._line(line)
