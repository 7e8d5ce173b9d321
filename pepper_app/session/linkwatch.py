"""The links a session needs beside the robot's: watched each tick, waited for, bounded.

The robot link has its guard in the tree (`behaviours.guards.RobotConnected`).
A session can need more: a served policy or affect model
(`[policy]`/`[affect] remote`) and other buses of the robot (`[bus]
require_peers`: a perception node, a bridge). Each is a `LinkWatch`: the
runtime calls `check` once per tick, on the tick thread, and the watch says
when its link was lost, when it came back and when it stayed away too long,
as `LinkAbsence` notes (the store, the recording and the transcript show
each). While a link is away the session does what the watch's `meanwhile`
says: a served model's callers fall back on their own (the rule policy
speaks, the estimator leaves the text out); a watch that `pauses` is listed
in `Perception.paused_by`, and the `LinksUp` guard holds the tree until it is
back. Past `limit_s` the runtime ends the session with the watch's
`end_reason`, so a tree without the guard still ends in time.

Away time is wall-clock time (`time.monotonic`), whatever clock the session
runs on: the other side is a real process, and a restart of it takes real
seconds even while a simulated session runs many times faster. A link not up
when the session starts counts as lost from its first check.

`server_watches` makes the watches of a session's served models, each bounded by
`[remote] away_limit_s`: while a served model is away its callers fall back by
themselves (`pepper_app.remote.client`), and the watch notes each loss and return
and ends the session past the bound.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal

from pepper_app.core.conversation import EndReason, LinkAbsence
from pepper_app.remote.client import RemoteLink, RemotePolicy, RemoteTextModel
from pepper_app.remote.config import RemoteConfig
from pepper_app.transport.bus import Bus, BusConfig

Phase = Literal["lost", "back", "gone"]


@dataclass
class LinkWatch:
    """One link's state across the ticks of one session (tick thread only).

    Attributes:
        name: what the transcript calls it ("policy server", "bus peer").
        is_up: whether it is up now; called once per tick, so it must be cheap
            and must not block (a flag read under a lock).
        limit_s: how long it may stay away (wall-clock seconds) before the
            session ends; 0 ends it at the first loss.
        end_reason: the session's end reason past the limit.
        meanwhile: what the session does while the link is away.
        pauses: whether the conversation pauses (`LinksUp`) while it is away.
        losses: how many times it was lost this session.
    """

    name: str
    is_up: Callable[[], bool]
    limit_s: float
    end_reason: EndReason
    meanwhile: str
    pauses: bool = False
    losses: int = 0
    _lost_at: float | None = field(default=None, repr=False)
    _lost_t: float = field(default=0.0, repr=False)

    @property
    def key(self) -> str:
        """The name as an identifier: store event types are `<key>_lost|back|gone`."""
        return self.name.replace(" ", "_")

    @property
    def away(self) -> bool:
        """Whether the link was away at the last `check`."""
        return self._lost_at is not None

    @property
    def lost_t(self) -> float:
        """The session time the link was last lost (meaningful while `away`)."""
        return self._lost_t

    def check(self, wall: float, t: float) -> list[LinkAbsence]:
        """Look at the link once; the notes of what changed since the last look.

        Args:
            wall: now, on `time.monotonic`.
            t: now, on the session clock (the notes' time stamp).

        Returns:
            "lost" when it went away, "back" when it returned, "gone" (after a
            "lost" in the same call when `limit_s` is 0) when it has been away
            for `limit_s`; nothing otherwise. After "gone" the session is over:
            the caller ends it and checks no more.
        """
        if self.is_up():
            if self._lost_at is None:
                return []
            away_s = wall - self._lost_at
            self._lost_at = None
            return [self._note(t, "back", away_s)]
        notes: list[LinkAbsence] = []
        if self._lost_at is None:
            self._lost_at = wall
            self._lost_t = t
            self.losses += 1
            notes.append(self._note(t, "lost", 0.0))
        away_s = wall - self._lost_at
        if away_s >= self.limit_s:
            notes.append(self._note(t, "gone", away_s))
        return notes

    def _note(self, t: float, phase: Phase, away_s: float) -> LinkAbsence:
        return LinkAbsence(t, self.name, phase, away_s, self.limit_s, self.meanwhile)


def bus_peer_watch(bus: Bus, config: BusConfig) -> LinkWatch | None:
    """The watch on `[bus] require_peers` other buses of the robot; None when none are required.

    A lost peer pauses the conversation (what the robot perceives may come
    through it) and ends the session as "bus peer lost" past `[bus] peer_wait_s`.
    """
    required = config.require_peers
    if required <= 0:
        return None
    return LinkWatch(
        name="bus peer" if required == 1 else "bus peers",
        is_up=lambda: bus.peer_count() >= required,
        limit_s=config.peer_wait_s,
        end_reason=EndReason.PEER_LOST,
        meanwhile="pausing",
        pauses=True,
    )


MEANWHILE = {
    "policy": "speaking rule fallbacks",
    "affect": "estimating affect without the text",
}


def server_watch(link: RemoteLink, config: RemoteConfig) -> LinkWatch:
    """The watch on one served model's link (its liveliness tokens)."""
    return LinkWatch(
        name=f"{link.service} server",
        is_up=lambda: link.available,
        limit_s=config.away_limit_s,
        end_reason=EndReason.SERVER_LOST,
        meanwhile=MEANWHILE[link.service],
    )


def server_watches(policy: Any, estimator: Any, config: RemoteConfig) -> list[LinkWatch]:
    """A watch for each served model the session uses: the policy's, the estimator's text model.

    Args:
        policy: the session's policy (watched when it is a `RemotePolicy`).
        estimator: the session's affect estimator (watched when its
            `text_model` is a `RemoteTextModel`; its served fusion shares that link).
        config: `[remote]`, for the bound.
    """
    links: list[RemoteLink] = []
    if isinstance(policy, RemotePolicy):
        links.append(policy.link)
    text_model = getattr(estimator, "text_model", None)
    if isinstance(text_model, RemoteTextModel) and all(text_model.link is not x for x in links):
        links.append(text_model.link)
    return [server_watch(link, config) for link in links]
