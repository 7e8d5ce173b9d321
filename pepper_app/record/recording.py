"""The rerun recording of one session: tree, affect, reward, transcript, world.

Entity layout (the blueprint below arranges exactly these):
  tree                       GraphNodes + GraphEdges: the behaviour tree, each node
                             coloured and labelled by its status
  tree_changes               TextLog: "node: OLD -> NEW" for every status change
  affect/<modality>/<dim>    Scalars, dim in valence, arousal, confidence; modality
                             in MODALITIES or "fused"
  reward/*, policy/*         Scalars from `log_scalar`
  transcript                 TextLog "speaker: text"
  world/walls, world/robot, world/people   the 2D room (LineStrips2D / Points2D)

Every call is stamped with two timelines, `tick` (sequence) and `sim_time`
(duration), from `set_time`; wall-clock `log_time`/`log_tick` are off so a
recording depends only on what happened. The node graph is re-logged only on a
tick where some status changed, because logging a whole tree costs about as much
as ticking it.

A `Viz` with no path and no viewer is disabled: every method returns at once.
Not thread-safe: log from the tick thread.
"""

from __future__ import annotations

import math
import shutil
import sys
from pathlib import Path
from types import TracebackType

import py_trees
import rerun as rr
import rerun.blueprint as rrb
import rerun_bindings

from hardware.world_snapshot import WorldSnapshot
from pepper_app.core.affect_types import MODALITIES, FusedAffect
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
from pepper_app.core.errors import PepperAppError
from pepper_app.record.sink import NoteContext, NoteSink

Status = py_trees.common.Status

STATUS_COLOURS: dict[Status, tuple[int, int, int]] = {
    Status.SUCCESS: (60, 180, 75),
    Status.FAILURE: (230, 25, 75),
    Status.RUNNING: (255, 200, 40),
    Status.INVALID: (150, 150, 150),
}
SPEAKER_COLOURS: dict[str, tuple[int, int, int]] = {
    "robot": (70, 140, 240),
    "user": (60, 180, 75),
}
AFFECT_SOURCES: tuple[str, ...] = ("fused", *MODALITIES)
AFFECT_DIMENSIONS: tuple[str, ...] = ("valence", "arousal", "confidence")
_NODE_SPACING = 120.0


class VizError(PepperAppError):
    """The recording could not be written, or the viewer could not start."""


def blueprint() -> rrb.Blueprint:
    """Tree graph left; affect, reward and policy traces middle; world and transcript right."""
    affect_tabs = rrb.Tabs(
        *(rrb.TimeSeriesView(origin=f"affect/{source}", name=source) for source in AFFECT_SOURCES),
        name="affect",
    )
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.GraphView(origin="tree", name="behaviour tree"),
                rrb.TextLogView(origin="tree_changes", name="status changes"),
                row_shares=[3, 1],
            ),
            rrb.Vertical(
                affect_tabs,
                rrb.TimeSeriesView(origin="reward", name="reward"),
                rrb.TimeSeriesView(origin="policy", name="policy"),
            ),
            rrb.Vertical(
                rrb.Spatial2DView(origin="world", name="room"),
                rrb.TextLogView(origin="transcript", name="transcript"),
            ),
            column_shares=[2, 2, 2],
        ),
        collapse_panels=True,
    )


def _viewer_executable() -> str | None:
    """The `rerun` viewer launcher: on PATH, or next to this interpreter (a venv)."""
    found = shutil.which("rerun")
    if found:
        return found
    beside = Path(sys.executable).with_name("rerun")
    return str(beside) if beside.is_file() else None


class Viz:
    """One session's recording, to a file (`path`), a spawned viewer, both or neither."""

    def __init__(
        self,
        path: Path | None,
        *,
        recording_id: str,
        application_id: str = "pepper-app",
        spawn: bool = False,
    ) -> None:
        self.path = None if path is None else Path(path)
        self.enabled = self.path is not None or spawn
        self._nodes: dict[str, str] = {}
        self._labels: dict[str, str] = {}
        self._node_ids: list[str] = []
        self._behaviours: list[py_trees.behaviour.Behaviour] = []
        self._positions: list[tuple[float, float]] = []
        self._last_status: dict[str, Status] = {}
        self._series_styled: set[str] = set()
        self._walls: tuple[tuple[float, float, float, float], ...] | None = None
        self._rec: rr.RecordingStream | None = None
        if not self.enabled:
            return
        rec = rr.RecordingStream(application_id, recording_id=recording_id)
        rec.set_log_time_enabled(False)
        rec.set_log_tick_enabled(False)
        sinks: list[rr.FileSink | rr.GrpcSink] = []
        if self.path is not None:
            try:
                self.path.parent.mkdir(parents=True, exist_ok=True)
                with self.path.open("ab"):
                    pass
            except OSError as exc:
                raise VizError(f"cannot write the recording {self.path}: {exc}") from exc
            sinks.append(rr.FileSink(str(self.path)))
        if spawn:
            executable = _viewer_executable()
            if executable is None:
                raise VizError(
                    "--viewer: no rerun viewer found (the `rerun` command from rerun-sdk); "
                    "install it with `pip install rerun-sdk`, or record with --record FILE.rrd "
                    "and open the file later with `rerun FILE.rrd`"
                )
            try:
                rr.spawn(connect=False, executable_path=executable, recording=rec)
            except Exception as exc:
                raise VizError(f"--viewer: cannot start the rerun viewer ({exc})") from exc
            sinks.append(rr.GrpcSink())
        rec.set_sinks(*sinks)
        _send_blueprint(rec, application_id)
        self._rec = rec

    def set_time(self, t: float, tick: int) -> None:
        """Stamp what follows with sim time `t` (seconds) and tree tick `tick`."""
        if self._rec is None:
            return
        self._rec.set_time("tick", sequence=tick)
        self._rec.set_time("sim_time", duration=t)

    def log_tree_structure(self, root: py_trees.behaviour.Behaviour) -> None:
        """Log the tree's nodes (laid out as a tidy top-down tree) and edges."""
        if self._rec is None:
            return
        self._index(root)
        edges = [
            (self._nodes[str(parent.id)], self._nodes[str(child.id)])
            for parent in self._behaviours
            for child in parent.children
        ]
        self._rec.log("tree", rr.GraphEdges(edges, graph_type="directed"))
        pairs = zip(self._node_ids, self._behaviours, strict=True)
        self._last_status = {node_id: behaviour.status for node_id, behaviour in pairs}
        self._log_nodes()

    def log_tree_status(self, root: py_trees.behaviour.Behaviour) -> None:
        """Re-log the node graph, and each change, if any status changed since the last call."""
        if self._rec is None:
            return
        if str(root.id) not in self._nodes:
            self.log_tree_structure(root)
            return
        changes: list[str] = []
        last = self._last_status
        for node_id, behaviour in zip(self._node_ids, self._behaviours, strict=True):
            status = behaviour.status
            before = last[node_id]
            if before is not status:
                last[node_id] = status
                changes.append(f"{node_id}: {before.name} -> {status.name}")
        if not changes:
            return
        self._log_nodes()
        for line in changes:
            self._rec.log("tree_changes", rr.TextLog(line, level="INFO"))

    def _log_nodes(self) -> None:
        assert self._rec is not None
        statuses = [self._last_status[n] for n in self._node_ids]
        labels = [
            f"{self._labels[n]} [{s.name}]" for n, s in zip(self._node_ids, statuses, strict=True)
        ]
        self._rec.log(
            "tree",
            rr.GraphNodes(
                self._node_ids,
                positions=self._positions,
                colors=[STATUS_COLOURS[s] for s in statuses],
                labels=labels,
            ),
        )

    def _index(self, root: py_trees.behaviour.Behaviour) -> None:
        """Stable node ids (name paths from the root) and a tidy layout."""
        self._nodes, self._labels, self._node_ids = {}, {}, []
        self._behaviours, self._positions = [], []
        next_leaf = [0.0]

        def visit(node: py_trees.behaviour.Behaviour, prefix: str, depth: int) -> float:
            base = f"{prefix}/{node.name}" if prefix else node.name
            node_id, k = base, 2
            while node_id in self._labels:
                node_id, k = f"{base}#{k}", k + 1
            self._nodes[str(node.id)] = node_id
            self._labels[node_id] = node.name
            slot = len(self._node_ids)
            self._node_ids.append(node_id)
            self._behaviours.append(node)
            self._positions.append((0.0, 0.0))
            if node.children:
                xs = [visit(child, node_id, depth + 1) for child in node.children]
                x = (xs[0] + xs[-1]) / 2
            else:
                x = next_leaf[0]
                next_leaf[0] += _NODE_SPACING
            self._positions[slot] = (x, depth * _NODE_SPACING)
            return x

        visit(root, "", 0)

    def log_affect(self, fa: FusedAffect) -> None:
        """Valence, arousal and confidence of the fusion and of each modality."""
        if self._rec is None:
            return
        self._log_affect("fused", fa.fused.valence, fa.fused.arousal, fa.fused.confidence)
        for modality, affect in fa.per_modality.items():
            self._log_affect(modality, affect.valence, affect.arousal, affect.confidence)

    def _log_affect(self, source: str, valence: float, arousal: float, confidence: float) -> None:
        for dim, value in zip(AFFECT_DIMENSIONS, (valence, arousal, confidence), strict=True):
            self.log_scalar(f"affect/{source}/{dim}", value)

    def log_scalar(self, path: str, value: float) -> None:
        """One point of the time series at entity `path` (e.g. "reward/score")."""
        if self._rec is None:
            return
        if path not in self._series_styled:
            self._series_styled.add(path)
            self._rec.log(path, rr.SeriesLines(names=path.rsplit("/", 1)[-1]), static=True)
        self._rec.log(path, rr.Scalars(float(value)))

    def log_transcript(self, speaker: str, text: str) -> None:
        """One line of the conversation, coloured by speaker."""
        if self._rec is None:
            return
        colour = SPEAKER_COLOURS.get(speaker, (200, 200, 200))
        self._rec.log("transcript", rr.TextLog(f"{speaker}: {text}", level="INFO", color=colour))

    def log_partial(self, speaker: str, text: str) -> None:
        """What the recogniser hears so far while `speaker` talks (`transcript/partial`)."""
        if self._rec is None:
            return
        self._rec.log("transcript/partial", rr.TextLog(f"{speaker}: {text} ...", level="DEBUG"))

    def log_event(self, text: str) -> None:
        """A session event (a person unseen, back, gone) on the `events` text log."""
        if self._rec is None:
            return
        self._rec.log("events", rr.TextLog(text, level="WARN"))

    def log_world(self, snapshot: WorldSnapshot) -> None:
        """The room: walls (when they change), the robot and people with headings."""
        if self._rec is None:
            return
        rec = self._rec
        if snapshot.walls != self._walls:
            self._walls = snapshot.walls
            strips = [[(x0, y0), (x1, y1)] for x0, y0, x1, y1 in snapshot.walls]
            rec.log("world/walls", rr.LineStrips2D(strips, colors=(90, 90, 90)))
        rec.log(
            "world/robot",
            rr.Points2D(
                [(snapshot.robot_x, snapshot.robot_y)],
                radii=0.25,
                colors=SPEAKER_COLOURS["robot"],
                labels="robot",
            ),
        )
        rec.log(
            "world/robot/heading",
            rr.LineStrips2D([_heading(snapshot.robot_x, snapshot.robot_y, snapshot.robot_heading)]),
        )
        people = snapshot.people
        rec.log(
            "world/people",
            rr.Points2D(
                [(p.x, p.y) for p in people],
                radii=[0.2 if p.perceived else 0.12 for p in people],
                colors=[_valence_colour(p.valence, p.perceived) for p in people],
                labels=[f"{p.person_id} v={p.valence:+.2f} a={p.arousal:+.2f}" for p in people],
            ),
        )
        rec.log(
            "world/people/heading",
            rr.LineStrips2D([_heading(p.x, p.y, p.heading) for p in people]),
        )

    def close(self) -> None:
        """Flush and close the recording and release its threads (idempotent).

        The rerun SDK keeps every stream, with its two threads, in a process-wide
        list until `rr.init` sweeps the ones nobody holds; a process that records
        session after session (`run --sessions`) never calls it, so the stream is
        dropped here and the sweep run, or each recording would leave its threads
        and buffers behind for the life of the process.

        A recording whose file can no longer be written (a full disk, a file-size
        limit) loses its tail: that is said on stderr in one line and `close` still
        returns, because the session store, not the recording, is the record of the
        session, and an error raised here would hide the store's own error about the
        same disk.
        """
        if self._rec is None:
            return
        rec, self._rec = self._rec, None
        try:
            rec.flush()
        except RuntimeError as exc:  # the SDK's file writer died (its only error type)
            print(
                f"pepper-app: warning: the recording {self.path} could not be finished "
                f"({exc}); it ends early, the session store is unaffected",
                file=sys.stderr,
            )
        rec.disconnect()
        del rec
        rerun_bindings.flush_and_cleanup_orphaned_recordings()

    def __enter__(self) -> Viz:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


class RerunSink(NoteSink):
    """The recording's sink: each note as rerun logs (transcript, scalars, events).

    It writes to a `Viz` it does not own: closing the sink leaves the recording
    open for its opener to close.
    """

    def __init__(self, viz: Viz) -> None:
        self.viz = viz

    def said(self, note: Said, ctx: NoteContext) -> None:
        self.viz.log_transcript(ctx.robot if note.speaker == "robot" else ctx.user, note.text)

    def affect_estimated(self, note: AffectEstimated, ctx: NoteContext) -> None:
        self.viz.log_affect(note.affect)
        self.viz.log_scalar("reward/affect", note.reward)

    def response_chosen(self, note: ResponseChosen, ctx: NoteContext) -> None:
        self.viz.log_scalar("policy/latency_ms", note.response.latency_s * 1000)

    def learned(self, note: Learned, ctx: NoteContext) -> None:
        viz = self.viz
        viz.log_scalar("reward/score", note.score)
        if note.stats.updated:
            viz.log_scalar("policy/kl", note.stats.kl)
            viz.log_scalar("policy/beta", note.stats.beta)
            viz.log_scalar("policy/loss", note.stats.loss)

    def self_reported(self, note: SelfReported, ctx: NoteContext) -> None:
        self.viz.log_scalar("reward/sam_valence", float(note.valence))

    def person_absence(self, note: PersonAbsence, ctx: NoteContext) -> None:
        self.viz.log_event(f"person {note.phase}: {note.person} ({note.unseen_s:.1f} s unseen)")
        self.viz.log_scalar("perception/unseen_s", note.unseen_s)

    def tablet_outage(self, note: TabletOutage, ctx: NoteContext) -> None:
        self.viz.log_event(f"tablet {note.phase}: {note.questionnaire}: {note.reason}")

    def link_absence(self, note: LinkAbsence, ctx: NoteContext) -> None:
        self.viz.log_event(f"{note.link} {note.phase}: {note.meanwhile} ({note.away_s:.1f} s away)")
        self.viz.log_scalar(f"links/{note.link.replace(' ', '_')}_away_s", note.away_s)

    def turn_completed(self, note: TurnCompleted, ctx: NoteContext) -> None:
        if note.turn.reward is not None:
            self.viz.log_scalar("reward/turn", note.turn.reward)


def _send_blueprint(rec: rr.RecordingStream, application_id: str) -> None:
    """Send `blueprint()` to `rec`, then close the stream it was built in.

    `RecordingStream.send_blueprint` builds the blueprint in a stream of its
    own (two threads) that it never closes: a process recording session after
    session (`run --sessions`) would keep two threads per recording. This does
    what rerun 0.41's `send_blueprint` does (the SDK is pinned to 0.41) and
    disconnects that stream once its storage is sent.
    """
    stream = rr.RecordingStream._from_native(
        rerun_bindings.new_blueprint(
            application_id=application_id,
            make_default=False,
            make_thread_default=False,
            default_enabled=True,
        )
    )
    stream.set_time("blueprint", sequence=0)
    blueprint()._log_to_stream(stream)
    memory = stream.memory_recording()
    rerun_bindings.send_blueprint(memory.storage, True, True, recording=rec.to_native())
    stream.disconnect()
    del memory, stream


def _heading(x: float, y: float, heading: float, length: float = 0.5) -> list[tuple[float, float]]:
    return [(x, y), (x + length * math.cos(heading), y + length * math.sin(heading))]


def _valence_colour(valence: float, perceived: bool) -> tuple[int, int, int, int]:
    """Red (negative) through grey to green (positive); faint when not perceived."""
    v = max(-1.0, min(1.0, valence))
    red = int(150 + 80 * max(0.0, -v) - 90 * max(0.0, v))
    green = int(150 + 80 * max(0.0, v) - 90 * max(0.0, -v))
    return (red, green, 150 - int(60 * abs(v)), 255 if perceived else 110)
