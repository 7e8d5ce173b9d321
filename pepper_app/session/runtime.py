"""The tick loop: robot events -> bus -> perception -> tree -> rerun and the store.

Each tick, on one thread:
  1. `robot.poll_events()` and publish each event on the bus (so remote
     perception nodes and tools see the same stream);
  2. drain the bus (waiting, on a virtual clock, for the events just
     published, so a seeded run is deterministic) into the `Perception` on the
     blackboard;
  3. tick the tree once;
  4. fan the leaves' notes out to their sinks (`pepper_app.record.sink`), in
     the order store -> rerun -> terminal: each finished turn to the store
     (committed before the next tick, hence before the next turn begins), affect
     and reward traces to rerun, the transcript to the terminal, which prints a
     note only once the store took it;
  5. sleep one tick period on the session clock (the simulator steps its
     physics in that sleep).
The session ends when the tree's root finishes, or at `max_session_s`.
"""

from __future__ import annotations

import json
import logging
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from operator import attrgetter
from pathlib import Path
from statistics import fmean
from typing import Any

import py_trees
from py_trees.common import Access, Status

from behaviours.services import Services
from hardware.robot import Robot
from hardware.world_snapshot import WorldSnapshot
from pepper_app.bt.loader import LoadedTree
from pepper_app.core.clock import Clock, VirtualClock
from pepper_app.core.conversation import (
    ANONYMOUS,
    Conversation,
    EndReason,
    LinkAbsence,
    Note,
    ResponseChosen,
    SelfReported,
)
from pepper_app.core.events import (
    ConnectionChanged,
    HeardPartial,
    InputFault,
    PerceptionChanged,
    PersonArrived,
    PersonLeft,
    RobotEvent,
)
from pepper_app.core.perception import PERCEPTION_KEY, Perception
from pepper_app.record.recording import RerunSink, Viz
from pepper_app.record.sink import NoteContext, NoteFanOut, NoteSink
from pepper_app.record.store import SessionStore, StoreError, TurnRecord
from pepper_app.record.store_sink import StoreSink
from pepper_app.record.transcript import TranscriptPrinter
from pepper_app.session.app_config import AppConfig
from pepper_app.session.linkwatch import LinkWatch
from pepper_app.transport.bus import Bus
from trees import TREES_DIR

log = logging.getLogger(__name__)

DRAIN_TIMEOUT_S = 1.0
WORLD_LOG_HZ = 1.0
WORLD_MOVE_M = 0.05
WORLD_MOOD_DELTA = 0.1

LINK_CLOSING_S = 15.0
"""Session seconds a session ended by a lost link has to close (its farewell) before it stops."""

EXIT_CODES: dict[str, int] = {
    "completed": 0,
    "person_left": 0,
    "nobody_came": 0,
    "robot_disconnected": 4,
    "robot_error": 4,
    "server_lost": 4,
    "peer_lost": 4,
    "timeout": 1,
    "failed": 1,
    "interrupted": 130,
    "error": 1,
}


@dataclass(frozen=True)
class SessionSummary:
    """What `pepper-app run` prints last (and as JSON with --json)."""

    session_id: int
    status: str
    end_reason: str
    turns: int
    mean_valence: float | None
    mean_reward: float | None
    record: str | None
    db: str
    tree: str
    condition: str
    backend: str
    persona: str | None
    user_id: str
    seed: int
    duration_s: float
    ticks: int
    fallbacks: int
    bus_dropped: int
    heard: int = 0
    """Turns whose answer is a transcript (the person was heard)."""
    self_report: dict[str, int] | None = None
    wall_s: float = 0.0
    # A served policy's counts (pepper_app.remote.client.RemotePolicy.remote_stats).
    remote: dict[str, int] | None = None
    input_faults: dict[str, int] = field(default_factory=dict)
    """The robot's malformed input left out, by kind (`Robot.input_faults`), e.g.
    {"bad_audio_frames": 3} on NAOqi; {} where the backend counts none."""

    @property
    def exit_code(self) -> int:
        return EXIT_CODES.get(self.status, 1)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


class _Counts(NoteSink):
    """The session's own counts for its summary (it writes nothing; first in the fan-out)."""

    def __init__(self) -> None:
        self.fallbacks = 0
        self.self_report: dict[str, int] | None = None

    def response_chosen(self, note: ResponseChosen, ctx: NoteContext) -> None:
        if note.fell_back:
            self.fallbacks += 1

    def self_reported(self, note: SelfReported, ctx: NoteContext) -> None:
        self.self_report = {"valence": note.valence, "arousal": note.arousal}


class Runtime:
    """One session: the tree ticking against one robot, recorded and stored.

    The caller builds the parts (see `pepper_app.session.assembly`) and owns closing them;
    `run()` is `start()`, `tick()` until it returns False, then `finish()`.
    """

    def __init__(
        self,
        *,
        config: AppConfig,
        tree: LoadedTree,
        robot: Robot,
        clock: Clock,
        bus: Bus,
        store: SessionStore,
        viz: Viz,
        services: Services,
        printer: TranscriptPrinter,
        persona: str | None = None,
        record: Path | None = None,
        links: Sequence[LinkWatch] = (),
    ) -> None:
        self.config = config
        self.tree = tree
        self.robot = robot
        self.clock = clock
        self.bus = bus
        self.store = store
        self.viz = viz
        self.services = services
        self.printer = printer
        self.persona = persona
        self.record = record
        self.conversation: Conversation = services.conversation
        self.perception = Perception(connected=False)
        self.session_id = 0
        self.ticks = 0
        self._counts = _Counts()
        self._store_sink = StoreSink(store)
        # Store -> rerun -> terminal: a note the store refuses is neither logged nor printed.
        self._notes = NoteFanOut([self._counts, self._store_sink, RerunSink(viz), printer])
        self._started_at = 0.0
        self._wall_started = 0.0
        self._world_every = max(1, round(config.runtime.tick_hz / WORLD_LOG_HZ))
        self._period = 1.0 / config.runtime.tick_hz
        self._blackboard = py_trees.blackboard.Client(name="runtime")
        self._blackboard.register_key(key=PERCEPTION_KEY, access=Access.WRITE)
        self._on_tick: list[Callable[[Runtime], None]] = []
        self._last_world: WorldSnapshot | None = None
        self._pending_events: list[RobotEvent] = []
        self.links = list(links)
        self._link_gone_at: float | None = None
        self._faults_said: set[tuple[str, str]] = set()

    @property
    def condition(self) -> str:
        return self.tree.name

    @property
    def turns(self) -> list[TurnRecord]:
        """The turns stored so far, in order."""
        return self._store_sink.turns

    @property
    def fallbacks(self) -> int:
        """How many responses the rule fallback (or a last-resort line) spoke."""
        return self._counts.fallbacks

    @property
    def self_report(self) -> dict[str, int] | None:
        """The last SAM rating taken, if any."""
        return self._counts.self_report

    def on_tick(self, callback: Callable[[Runtime], None]) -> None:
        """Call `callback(runtime)` after every tick (tests, benchmarks)."""
        self._on_tick.append(callback)

    def start(self) -> None:
        """Connect and set the tree up; the session record opens when someone arrives."""
        self._wall_started = time.perf_counter()
        self.robot.connect()
        self.perception.connected = self.robot.is_connected
        self._blackboard.set(PERCEPTION_KEY, self.perception)
        self._started_at = self.clock.now()
        py_trees.trees.setup(self.tree.root, services=self.services)
        self.viz.set_time(self._started_at, 0)
        self.viz.log_tree_structure(self.tree.root)
        self.printer.text(
            f"tree {self.tree.name} on {self.robot.backend}"
            + (f" (persona {self.persona})" if self.persona else "")
            + ": waiting for someone"
        )

    def _ensure_record(self) -> int:
        """Open the session in the store (once), under the person's id when one is known."""
        if self.session_id:
            return self.session_id
        rt = self.config.runtime
        self.session_id = self.store.start_session(
            robot_id=self.robot.robot_id,
            user_id=self._user_id(),
            persona=self.persona,
            tree=self.tree.name if self.tree.path.parent == TREES_DIR else str(self.tree.path),
            condition=self.condition,
            seed=rt.seed,
            config_json=json.dumps(_config_dict(self.config), default=str, sort_keys=True),
            started_at=time.time(),
        )
        pending, self._pending_events = self._pending_events, []
        self._store_events(pending)
        self._store_sink.opened(self.session_id)
        return self.session_id

    def _user_id(self) -> str:
        user = self.conversation.user_id
        return self.perception.engaged or user if user == ANONYMOUS else user

    def tick(self) -> bool:
        """One tick; False once the session is over.

        Most ticks carry an event or two and no note: the per-tick path skips
        whatever has nothing to do (sorting, storing, routing, a disabled
        recording), since it runs 10 times per session second.
        """
        events = self.robot.poll_events()
        publish = self.bus.publish
        for event in events:
            publish(event)
        drained = self.bus.drain(min_events=len(events), timeout_s=DRAIN_TIMEOUT_S)
        if drained:
            if len(drained) < len(events):
                log.warning("bus delivered %d of %d events this tick", len(drained), len(events))
            if len(drained) > 1:
                drained.sort(key=_event_time)
            self.perception.update(drained)
            if self.ticks:
                self._announce_links(drained)
            self._show_partials(drained)
            self._announce_faults(drained)
            if not self.session_id and self.perception.engaged is not None:
                self._ensure_record()
            self._store_events(drained)
        if self.links and self._link_gone_at is None:
            self._watch_links()
        if self._link_gone_at is not None and (
            self.perception.engaged is None
            or self.clock.now() - self._link_gone_at >= LINK_CLOSING_S
        ):
            return False
        root = self.tree.root
        viz = self.viz
        if viz.enabled:
            viz.set_time(self.clock.now(), self.ticks)
        root.tick_once()
        self.ticks += 1
        if viz.enabled:
            viz.log_tree_status(root)
        notes = self.conversation.drain_notes()
        if notes:
            self._route(notes)
        if (drained or notes) and self.session_id:
            # Events join an open transaction: commit them now, so the write lock is
            # never held across ticks (another process may write the same database).
            self.store.flush()
        if viz.enabled and self.ticks % self._world_every == 0:
            self._log_world()
        for callback in self._on_tick:
            callback(self)
        return root.status is Status.RUNNING or root.status is Status.INVALID

    def _watch_links(self) -> None:
        """Look at the watched links once (`pepper_app.session.linkwatch`).

        Their notes join the leaves'; a pausing link away is listed in
        `Perception.paused_by` (the `LinksUp` guard reads it this same tick).
        A link away past its limit ends the conversation with its reason and
        is named in `Perception.link_gone`: the guards fail, the tree closes
        with its farewell, and the session stops after `LINK_CLOSING_S` at the
        latest (at once when nobody was engaged: no one to say goodbye to).
        """
        wall = time.monotonic()
        t = self.clock.now()
        paused = self.perception.paused_by
        for watch in self.links:
            for note in watch.check(wall, t):
                self.conversation.note(note)
                if note.phase == "gone":
                    self.conversation.end(
                        watch.end_reason, f"{watch.name} away {note.away_s:.1f} s"
                    )
                    self.perception.link_gone = watch.name
                    paused.clear()
                    self._link_gone_at = t
                    return
            if watch.pauses:
                if watch.away:
                    paused.setdefault(watch.name, watch.lost_t)
                else:
                    paused.pop(watch.name, None)

    def sleep(self, tick_started_wall: float) -> None:
        """Wait out the tick period: all of it on a virtual clock, the rest on a real one.

        While a watched link is away, a virtual clock is paced to the wall clock
        as well: the wait for a real process is counted in wall seconds, and a
        paused tree ticks so fast that the session would otherwise reach
        `max_session_s` on its own clock before the link had a second to return.
        """
        if isinstance(self.clock, VirtualClock):
            self.clock.sleep(self._period)
            if any(watch.away for watch in self.links):
                spent = time.perf_counter() - tick_started_wall
                time.sleep(max(0.0, self._period - spent))
        else:
            spent = time.perf_counter() - tick_started_wall
            self.clock.sleep(max(0.0, self._period - spent))

    def run(self) -> SessionSummary:
        self.start()
        try:
            limit = self.config.runtime.max_session_s
            while True:
                wall = time.perf_counter()
                if not self.tick():
                    break
                if self.clock.now() - self._started_at >= limit:
                    self.conversation.end(EndReason.TIME_LIMIT, f"{limit:.0f} s")
                    break
                self.sleep(wall)
        except KeyboardInterrupt:
            self._abort(EndReason.INTERRUPTED)
            raise
        except Exception as exc:
            self._abort(EndReason.ERROR, str(exc))
            raise
        self._stop_tree()
        return self.finish()

    def _stop_tree(self) -> None:
        """Stop whatever still runs (speech, listening) and route its last notes."""
        if self.tree.root.status == Status.RUNNING:
            self.tree.root.stop(Status.INVALID)
        self._route(self.conversation.drain_notes())

    def _abort(self, reason: EndReason, detail: str = "") -> None:
        """Close the record of a session cut short, without hiding why it was."""
        self.conversation.end(reason, detail)
        status = reason.status
        try:
            self._stop_tree()
            self.finish(status)
        except StoreError as exc:
            # the store's own error already says what and where (a full disk, say): one
            # line, as the caller then prints the cause of the abort itself
            log.error("could not close the record of session %s: %s", self.session_id, exc)
        except Exception:
            log.exception("could not close the record of session %s", self.session_id)

    def finish(self, status: str | None = None) -> SessionSummary:
        """Close the session record and return its summary."""
        reason = self.conversation.end_reason or EndReason.TREE_FINISHED
        self._ensure_record()
        self._notes.close()
        if status is None:
            status = reason.status
            if reason is EndReason.TREE_FINISHED and self.tree.root.status == Status.SUCCESS:
                status = "completed"
        worker = self.services.worker
        try:
            worker.submit(self.services.policy.save_user, self.conversation.user_id).result()
        except Exception as exc:  # a policy that cannot save must not lose the session record
            log.warning("policy.save_user failed: %s", exc)
        valences = [
            float(t.user_affect["valence"])  # type: ignore[arg-type]
            for t in self.turns
            if t.user_affect is not None
        ]
        rewards = [t.reward for t in self.turns if t.reward is not None]
        summary = SessionSummary(
            session_id=self.session_id,
            status=status,
            end_reason=self.conversation.end_text,
            turns=len(self.turns),
            mean_valence=fmean(valences) if valences else None,
            mean_reward=fmean(rewards) if rewards else None,
            record=None if self.record is None else str(self.record),
            db=str(self.store.path),
            tree=self.tree.name,
            condition=self.condition,
            backend=self.robot.backend,
            persona=self.persona,
            user_id=self.conversation.user_id,
            seed=self.config.runtime.seed,
            duration_s=self.clock.now() - self._started_at,
            ticks=self.ticks,
            fallbacks=self.fallbacks,
            bus_dropped=self.bus.dropped,
            heard=sum(1 for t in self.turns if t.user_text),
            self_report=self.self_report,
            wall_s=time.perf_counter() - self._wall_started,
            remote=self._remote_stats(),
            input_faults=dict(self.robot.input_faults()),
        )
        self.store.end_session(
            self.session_id,
            ended_at=time.time(),
            status=status,
            summary=summary.to_dict(),
        )
        return summary

    def _remote_stats(self) -> dict[str, int] | None:
        stats = getattr(self.services.policy, "remote_stats", None)
        return dict(stats()) if callable(stats) else None

    def _log_world(self) -> None:
        """Log the room when someone moved or their mood changed (logging costs ~ms)."""
        snapshot = self.robot.world_snapshot()
        if snapshot is None or not _world_moved(self._last_world, snapshot):
            return
        self._last_world = snapshot
        self.viz.log_world(snapshot)

    def _announce_links(self, events: list[RobotEvent]) -> None:
        """Say on the terminal why the conversation pauses (the first connect is not news).

        The robot's people perception starting after a lost link is said too: the
        person-lost grace waits for it.
        """
        for event in events:
            if isinstance(event, ConnectionChanged):
                wait = self.config.runtime.reconnect_wait_s
                self.printer.text(
                    "robot link back: resuming"
                    if event.connected
                    else f"robot link lost ({event.reason}): waiting up to {wait:g} s"
                )
            elif isinstance(event, PerceptionChanged) and self.perception.link_losses:
                state = "running" if event.running else "starting"
                self.printer.text(f"robot's people perception {state} ({event.reason})")

    def _announce_faults(self, events: list[RobotEvent]) -> None:
        """Say malformed robot input on the terminal, once per source and fault a session.

        The count goes on (`Robot.input_faults`) and ends in the session summary.
        """
        for event in events:
            if isinstance(event, InputFault):
                key = (event.source, event.fault)
                if key in self._faults_said:
                    continue
                self._faults_said.add(key)
                detail = f" ({event.detail})" if event.detail else ""
                self.printer.text(
                    f"[{event.t:7.1f} s] robot: {event.fault} from {event.source}{detail};"
                    " counting them in the summary"
                )

    def _show_partials(self, events: list[RobotEvent]) -> None:
        """What the recogniser hears while the person still speaks, on the terminal and rerun."""
        for event in events:
            if isinstance(event, HeardPartial) and event.text:
                user = self.conversation.user_id
                self.printer.text(f"[{event.t:7.1f} s] {user} (hearing): {event.text} ...")
                self.viz.log_partial(user, event.text)

    def _store_events(self, events: list[RobotEvent]) -> None:
        for event in events:
            if isinstance(event, _STORED_EVENTS):
                if not self.session_id:
                    self._pending_events.append(event)
                    continue
                payload = {k: v for k, v in asdict(event).items() if k != "t"}
                self.store.add_event(self.session_id, event.t, type(event).__name__, payload)

    def _route(self, notes: list[Note]) -> None:
        """Fan each note out to the sinks (`pepper_app.record.sink`), store first.

        Printed once stored: the terminal is the last sink, so a printed line (a
        turn's "stored") is a promise that the store holds it; a store error stops
        the fan-out (and this tick) before anything is logged or printed.
        """
        # A link lost before anyone arrived must not open the record under no one's id.
        if any(not isinstance(note, LinkAbsence) for note in notes):
            self._ensure_record()
        ctx = NoteContext(user=self.conversation.user_id, robot=self.robot.robot_id)
        fan_out = self._notes.note
        for note in notes:
            fan_out(note, ctx)


_STORED_EVENTS = (PersonArrived, PersonLeft, ConnectionChanged, PerceptionChanged, InputFault)
_event_time = attrgetter("t")


def _world_moved(before: WorldSnapshot | None, now: WorldSnapshot) -> bool:
    if before is None or len(before.people) != len(now.people):
        return True
    if math.hypot(now.robot_x - before.robot_x, now.robot_y - before.robot_y) > WORLD_MOVE_M:
        return True
    for a, b in zip(before.people, now.people, strict=True):
        if a.person_id != b.person_id or a.perceived != b.perceived:
            return True
        if math.hypot(a.x - b.x, a.y - b.y) > WORLD_MOVE_M:
            return True
        if max(abs(a.valence - b.valence), abs(a.arousal - b.arousal)) > WORLD_MOOD_DELTA:
            return True
    return False


def _config_dict(config: AppConfig) -> dict[str, Any]:
    data = asdict(config)
    data["source"] = None if config.source is None else str(config.source)
    return data
