"""The store's sink: each note's rows in the `SessionStore` (turns and events).

The runtime fans notes out to this sink first (`pepper_app.record.sink`), so a
`StoreError` here stops a note before rerun logs it or the terminal prints it.
"""

from __future__ import annotations

import math

from pepper_app.core.conversation import (
    LinkAbsence,
    PersonAbsence,
    ResponseChosen,
    SelfReported,
    TabletOutage,
    TurnCompleted,
    TurnDraft,
)
from pepper_app.record.sink import NoteContext, NoteSink
from pepper_app.record.store import SessionStore, TurnRecord


def turn_record(draft: TurnDraft) -> TurnRecord:
    """The store's record of a finished turn (all numbers finite)."""
    extras = {k: float(v) for k, v in draft.extras.items() if math.isfinite(v)}
    if draft.heard_confidence is not None and math.isfinite(draft.heard_confidence):
        extras["heard_confidence"] = float(draft.heard_confidence)
    return TurnRecord(
        index=draft.index,
        started_at=draft.started_at,
        ended_at=draft.ended_at,
        topic=draft.topic,
        user_text=draft.user_text,
        user_affect=None if draft.user_affect is None else _affect_dict(draft),
        robot_text=draft.robot_text,
        response_source=draft.response_source,
        reward=draft.reward,
        listen_latency_s=max(0.0, draft.listen_latency_s),
        respond_latency_s=max(0.0, draft.respond_latency_s),
        extras=extras,
    )


def _affect_dict(draft: TurnDraft) -> dict[str, object]:
    assert draft.user_affect is not None
    fused = draft.user_affect.fused.to_dict()
    fused["per_modality"] = {m: a.to_dict() for m, a in draft.user_affect.per_modality.items()}
    return fused


class StoreSink(NoteSink):
    """Writes notes into one session's record of a `SessionStore` it does not own.

    The record is opened by the runtime, under the person's id once someone is
    known; until `opened(session_id)` a link's absence is kept and written then
    (a link lost before anyone arrived must not open a record under no one's id).
    `turns` lists the turns stored so far, in order.
    """

    def __init__(self, store: SessionStore) -> None:
        self.store = store
        self.session_id = 0
        self.turns: list[TurnRecord] = []
        self._pending_absences: list[LinkAbsence] = []

    def opened(self, session_id: int) -> None:
        """The session's record is open: write the absences kept until now."""
        self.session_id = session_id
        absences, self._pending_absences = self._pending_absences, []
        for absence in absences:
            self._store_absence(absence)

    def response_chosen(self, note: ResponseChosen, ctx: NoteContext) -> None:
        if note.rejected:
            self.store.add_event(
                self.session_id,
                note.t,
                "fallback" if note.fell_back else "rejected",
                {"source": note.response.source, "rejected": list(note.rejected)},
            )

    def self_reported(self, note: SelfReported, ctx: NoteContext) -> None:
        report = {"valence": note.valence, "arousal": note.arousal}
        self.store.add_event(self.session_id, note.t, "self_report", report)

    def person_absence(self, note: PersonAbsence, ctx: NoteContext) -> None:
        payload = {"person": note.person, "unseen_s": round(note.unseen_s, 3)}
        self.store.add_event(self.session_id, note.t, f"person_{note.phase}", payload)

    def tablet_outage(self, note: TabletOutage, ctx: NoteContext) -> None:
        payload = {
            "questionnaire": note.questionnaire,
            "reason": note.reason,
            "down_s": round(note.down_s, 3),
        }
        self.store.add_event(self.session_id, note.t, f"tablet_{note.phase}", payload)

    def link_absence(self, note: LinkAbsence, ctx: NoteContext) -> None:
        self._store_absence(note)

    def _store_absence(self, note: LinkAbsence) -> None:
        """A link's loss, return or end in the store (kept until the session record opens)."""
        if not self.session_id:
            self._pending_absences.append(note)
            return
        payload = {"away_s": round(note.away_s, 3), "limit_s": note.limit_s}
        key = note.link.replace(" ", "_")
        self.store.add_event(self.session_id, note.t, f"{key}_{note.phase}", payload)

    def turn_completed(self, note: TurnCompleted, ctx: NoteContext) -> None:
        turn = note.turn
        record = turn_record(turn)
        self.store.add_turn(self.session_id, record)
        if turn.heard_confidence is not None:
            heard = {
                "turn": turn.index,
                "text": turn.user_text,
                "confidence": round(turn.heard_confidence, 4),
                "engine": turn.heard_engine,
            }
            self.store.add_event(self.session_id, note.t, "heard", heard)
        self.turns.append(record)
