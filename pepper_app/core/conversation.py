"""The state of one conversation that outlives single leaves: turns, history, notes.

Ports carry the data of one turn from leaf to leaf; this object keeps what the
whole session needs (the dialogue history for the policy, the draft record of
the turn in progress, the reason the conversation ended). Leaves append
`Note`s; the runtime drains them each tick and routes them to the terminal,
rerun and the store, so no leaf knows about any of those.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum
from typing import Literal

from pepper_app.core.affect_types import FusedAffect
from pepper_app.core.dialogue import DialogueTurn, LearnStats, PolicyResponse


@dataclass
class TurnDraft:
    """The record of the turn in progress, filled in by the leaves as they run."""

    index: int
    started_at: float
    topic: str = ""
    user_text: str = ""
    user_affect: FusedAffect | None = None
    robot_text: str = ""
    response_source: str = ""
    reward: float | None = None
    listen_latency_s: float = 0.0
    respond_latency_s: float = 0.0
    ended_at: float = 0.0
    # What the recogniser reported for `user_text`: mean confidence and engine
    # ("" for word spotting or the simulator).
    heard_confidence: float | None = None
    heard_engine: str = ""
    extras: dict[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class Said:
    """Note: someone said `text` at session time `t`."""

    t: float
    speaker: Literal["user", "robot"]
    text: str


@dataclass(frozen=True)
class AffectEstimated:
    """Note: the person's affect was estimated, with its circumplex reward."""

    t: float
    affect: FusedAffect
    reward: float


@dataclass(frozen=True)
class Learned:
    """Note: the policy learnt from a reaction scored `score`; what the update did."""

    t: float
    score: float
    stats: LearnStats


@dataclass(frozen=True)
class ResponseChosen:
    """Note: the response the robot will say, and the candidates the safety filter rejected."""

    t: float
    response: PolicyResponse
    rejected: tuple[str, ...] = ()
    fell_back: bool = False
    """The rule-based fallback (or a last-resort safe line) spoke instead of the policy.

    A safety rejection answered by the policy's own next candidate is not one.
    """


@dataclass(frozen=True)
class SelfReported:
    """Note: a SAM rating was taken (valence and arousal on 1..9)."""

    t: float
    valence: int
    arousal: int


@dataclass(frozen=True)
class TurnCompleted:
    """Note: a turn closed; `turn` is its final record, ready to be stored."""

    t: float
    turn: TurnDraft


@dataclass(frozen=True)
class PersonAbsence:
    """Note: the engaged person went unseen, came back, or stayed unseen too long.

    `phase` is "lost", "back" (perceived again, as `person`) or "gone" (unseen past
    the grace); `unseen_s` is how long they have been unseen so far.
    """

    t: float
    phase: Literal["lost", "back", "gone"]
    person: str
    unseen_s: float


@dataclass(frozen=True)
class TabletOutage:
    """Note: a tablet form could not be answered, could again, or was given up.

    `phase` is "lost" (the study's tablet server stopped answering, or the
    tablet did not load the page), "back" (answerable again, `down_s` after it
    was lost) or "missing" (given up: the form is recorded as missing, `reason`
    says why); `questionnaire` is the form's questionnaire id.
    """

    t: float
    phase: Literal["lost", "back", "missing"]
    questionnaire: str
    reason: str
    down_s: float


@dataclass(frozen=True)
class LinkAbsence:
    """Note: a link the session needs beside the robot's went away, came back, or stayed away.

    `link` names it ("policy server", "affect server", "bus peer"); `phase` is
    "lost", "back" or "gone" (away for `limit_s`: the session ends); `away_s` is
    how long it has been away, in wall-clock seconds (the other side is a real
    process, whatever clock the session runs on); `meanwhile` says what the
    session does while it waits ("speaking rule fallbacks", "pausing").
    """

    t: float
    link: str
    phase: Literal["lost", "back", "gone"]
    away_s: float
    limit_s: float
    meanwhile: str = ""


Note = (
    Said
    | AffectEstimated
    | Learned
    | ResponseChosen
    | SelfReported
    | TurnCompleted
    | PersonAbsence
    | TabletOutage
    | LinkAbsence
)


class EndReason(StrEnum):
    """Why a conversation ended. The first reason given wins; each maps to a status.

    A `StrEnum`, so the stored and printed reason is its plain text; a detail (the
    robot error's message, the time limit) is kept beside it, not inside it.
    """

    TURN_BUDGET = "turn budget reached"
    COMPLETE = "conversation complete"
    PERSON_LEFT = "person left"
    """The engaged person stayed unseen past `person_lost_grace_s`."""
    NOBODY_CAME = "nobody came"
    ROBOT_DISCONNECTED = "robot disconnected"
    """A lost link was waited for in vain (later leaves then fail at once)."""
    SERVER_LOST = "model server lost"
    """A served model (`[policy]`/`[affect] remote`) stayed away past `[remote] away_limit_s`."""
    PEER_LOST = "bus peer lost"
    """Fewer than `[bus] require_peers` peers were on the bus for `[bus] peer_wait_s`."""
    ROBOT_ERROR = "robot error"
    TIME_LIMIT = "session time limit"
    INTERRUPTED = "interrupted"
    ERROR = "error"
    TREE_FINISHED = "tree finished"
    """The tree returned without any leaf saying why."""

    @property
    def status(self) -> str:
        """The session status this reason gives (`runner.EXIT_CODES` maps it to an exit code)."""
        return _STATUS[self]


_STATUS: dict[EndReason, str] = {
    EndReason.TURN_BUDGET: "completed",
    EndReason.COMPLETE: "completed",
    EndReason.PERSON_LEFT: "person_left",
    EndReason.NOBODY_CAME: "nobody_came",
    EndReason.ROBOT_DISCONNECTED: "robot_disconnected",
    EndReason.SERVER_LOST: "server_lost",
    EndReason.PEER_LOST: "peer_lost",
    EndReason.ROBOT_ERROR: "robot_error",
    EndReason.TIME_LIMIT: "timeout",
    EndReason.INTERRUPTED: "interrupted",
    EndReason.ERROR: "error",
    EndReason.TREE_FINISHED: "failed",
}

ANONYMOUS = "anonymous"
"""The user id until someone is identified: then the perceived person's id is used."""


class Conversation:
    """One session's conversation: what the leaves hand each other beyond their ports.

    The runtime injects one per session (`Services.conversation`); only the tick
    thread touches it. Leaves write what later leaves and the runtime read:

    Attributes:
        budget: the turn budget.
        user_id: whom the policy personalises for: the configured id, or, when
            that is ANONYMOUS, the id of the person the robot perceives.
        completed: turns closed so far.
        draft: the record of the turn in progress (None between turns).
        history: what was said, in order (the policy's context).
        topic_rewards: the scores each topic earned (PromptTopic's choice reads them).
        topics_used: the topics introduced so far, in order.
        end_reason / end_detail: why it ended (`end`); None while it goes on.
        affect_mark: EstimateAffect's perception mark (observations after it are new).
        learnt: the response Learn last scored (it is not scored twice).
        reaction_affect / reaction_value: the last affect Learn saw and its
            `policy.reaction.reaction_value`: what the next reaction is measured
            against (shared by the turn's and the final Learn).

    Notes (`note`, `say`, `end_turn`) queue for the runtime, which drains them each
    tick into the transcript, the recording and the store.
    """

    def __init__(self, *, budget: int, user_id: str = ANONYMOUS) -> None:
        self.budget = budget
        self.user_id = user_id
        self.completed = 0
        self.draft: TurnDraft | None = None
        self.history: list[DialogueTurn] = []
        self.topic_rewards: dict[str, list[float]] = {}
        self.topics_used: list[str] = []
        self.end_reason: EndReason | None = None
        self.end_detail = ""
        self.affect_mark = 0
        self.learnt: PolicyResponse | None = None
        self.reaction_affect: FusedAffect | None = None
        self.reaction_value: float | None = None
        self._notes: list[Note] = []

    @property
    def turns_left(self) -> int:
        return self.budget - self.completed

    def begin_turn(self, t: float) -> TurnDraft:
        """Start the next turn's record (a pre-empted draft is discarded)."""
        self.draft = TurnDraft(index=self.completed, started_at=t)
        return self.draft

    def current(self, t: float) -> TurnDraft:
        """The draft in progress, started on demand (a tree may omit PromptTopic)."""
        return self.draft if self.draft is not None else self.begin_turn(t)

    def end_turn(self, t: float) -> TurnDraft | None:
        """Close the draft and hand it to the runtime to commit; None when none was open."""
        draft = self.draft
        if draft is None:
            return None
        draft.ended_at = t
        self.completed += 1
        self.draft = None
        self._notes.append(TurnCompleted(t, draft))
        return draft

    def say(self, t: float, speaker: Literal["user", "robot"], text: str) -> None:
        self.history.append(DialogueTurn(speaker, text))
        self._notes.append(Said(t, speaker, text))

    def note(self, note: Note) -> None:
        self._notes.append(note)

    def end(self, reason: EndReason, detail: str = "") -> None:
        """Remember why the conversation ended (the first reason wins).

        Args:
            reason: why it ended.
            detail: what a person reading the summary needs beside the reason
                (the robot error's message, the limit that was reached).
        """
        if self.end_reason is None:
            self.end_reason = reason
            self.end_detail = detail

    @property
    def end_text(self) -> str:
        """The end reason as the summary prints it: `reason` or `reason: detail`."""
        reason = self.end_reason or EndReason.TREE_FINISHED
        return f"{reason.value}: {self.end_detail}" if self.end_detail else reason.value

    def drain_notes(self) -> list[Note]:
        notes, self._notes = self._notes, []
        return notes
