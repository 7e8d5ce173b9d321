"""The rerun recording, written to a real .rrd file and read back with rerun.chunk."""

from __future__ import annotations

import sys
from collections import defaultdict
from pathlib import Path
from typing import Any

import py_trees
import pytest
import rerun.chunk as rc

from hardware.world_snapshot import PersonPose, WorldSnapshot
from pepper_app.core.affect_types import Affect, FusedAffect
from pepper_app.record.recording import AFFECT_SOURCES, Viz, VizError

Status = py_trees.common.Status
Rows = dict[str, list[dict[str, Any]]]


def read_rows(path: Path) -> Rows:
    """Temporal rows per entity path, in tick order, without row ids."""
    rows: Rows = defaultdict(list)
    for chunk in rc.RrdReader(path).store().stream().filter(is_static=False).to_chunks():
        for row in chunk.to_record_batch().to_pylist():
            row.pop("rerun.controls.RowId", None)
            rows[chunk.entity_path].append(row)
    for entity_rows in rows.values():
        entity_rows.sort(key=lambda r: r.get("tick", -1))
    return dict(rows)


def _column(rows: Rows, entity: str, column: str) -> list[Any]:
    return [r[column] for r in rows.get(entity, []) if r.get(column) is not None]


def _affect(valence: float, source: str, confidence: float = 0.8) -> Affect:
    probs = (0.2, 0.5, 0.1, 0.05, 0.05, 0.05, 0.05)
    return Affect(probs, valence, valence / 2, confidence, source)


def _tree() -> tuple[py_trees.behaviour.Behaviour, py_trees.behaviours.StatusQueue]:
    listen = py_trees.behaviours.StatusQueue(
        "Listen", queue=[Status.RUNNING, Status.RUNNING, Status.SUCCESS], eventually=None
    )
    turn = py_trees.composites.Sequence(
        "Turn", memory=True, children=[py_trees.behaviours.Success("Greet"), listen]
    )
    root = py_trees.composites.Selector(
        "Session", memory=False, children=[turn, py_trees.behaviours.Success("Greet")]
    )
    return root, listen


def _session(path: Path) -> None:
    root, _ = _tree()
    with Viz(path, recording_id="session-1") as viz:
        viz.set_time(0.0, 0)
        viz.log_tree_structure(root)
        valences = [0.1, 0.3, -0.2, 0.6]
        for tick, valence in enumerate(valences, start=1):
            root.tick_once()
            viz.set_time(tick * 0.1, tick)
            viz.log_tree_status(root)
            viz.log_affect(
                FusedAffect(
                    _affect(valence, "fused"),
                    {"text": _affect(valence + 0.1, "text"), "face": _affect(-valence, "face")},
                )
            )
            viz.log_scalar("reward/score", valence * 2)
            viz.log_scalar("policy/kl", 0.01 * tick)
        viz.log_transcript("robot", "Hello! What do you like to talk about?")
        viz.log_transcript("user", "Football, mostly.")
        viz.log_world(
            WorldSnapshot(
                0.4,
                1.0,
                2.0,
                0.0,
                (PersonPose("p1", 3.0, 4.0, 1.5, True, 0.5, 0.2),),
                ((0.0, 0.0, 6.0, 0.0), (6.0, 0.0, 6.0, 5.0)),
            )
        )


def test_affect_reward_and_policy_traces(tmp_path: Path) -> None:
    path = tmp_path / "session.rrd"
    _session(path)
    rows = read_rows(path)
    assert _column(rows, "/affect/fused/valence", "Scalars:scalars") == [
        [0.1],
        [0.3],
        [-0.2],
        [0.6],
    ]
    assert _column(rows, "/affect/fused/arousal", "Scalars:scalars") == [
        [0.05],
        [0.15],
        [-0.1],
        [0.3],
    ]
    assert _column(rows, "/affect/face/valence", "Scalars:scalars") == [
        [-0.1],
        [-0.3],
        [0.2],
        [-0.6],
    ]
    assert _column(rows, "/affect/text/confidence", "Scalars:scalars") == [[0.8]] * 4
    assert [
        r[0] for r in _column(rows, "/affect/text/valence", "Scalars:scalars")
    ] == pytest.approx([0.2, 0.4, -0.1, 0.7])
    assert _column(rows, "/reward/score", "Scalars:scalars") == [[0.2], [0.6], [-0.4], [1.2]]
    assert [r["tick"] for r in rows["/policy/kl"]] == [1, 2, 3, 4]
    assert "/affect/body/valence" not in rows


def test_tree_graph_and_status_changes_only_when_they_change(tmp_path: Path) -> None:
    path = tmp_path / "session.rrd"
    _session(path)
    rows = read_rows(path)
    nodes = [r for r in rows["/tree"] if r.get("GraphNodes:node_ids") is not None]
    ids = ["Session", "Session/Turn", "Session/Turn/Greet", "Session/Turn/Listen", "Session/Greet"]
    assert all(r["GraphNodes:node_ids"] == ids for r in nodes)
    # Listen runs at ticks 1 and 2 (nothing changes at 2), succeeds at 3, restarts at 4.
    assert [r["tick"] for r in nodes] == [0, 1, 3, 4]
    assert nodes[0]["GraphNodes:labels"][3] == "Listen [INVALID]"
    assert nodes[1]["GraphNodes:labels"][3] == "Listen [RUNNING]"
    assert nodes[2]["GraphNodes:labels"] == [
        "Session [SUCCESS]",
        "Turn [SUCCESS]",
        "Greet [SUCCESS]",
        "Listen [SUCCESS]",
        "Greet [INVALID]",
    ]
    assert len(set(nodes[1]["GraphNodes:colors"])) == 3
    edges = _column(rows, "/tree", "GraphEdges:edges")
    assert [(e["first"], e["second"]) for e in edges[0]] == [
        ("Session", "Session/Turn"),
        ("Session", "Session/Greet"),
        ("Session/Turn", "Session/Turn/Greet"),
        ("Session/Turn", "Session/Turn/Listen"),
    ]
    positions = nodes[0]["GraphNodes:positions"]
    assert positions[0][1] < positions[1][1] < positions[2][1]
    changes = [t[0] for t in _column(rows, "/tree_changes", "TextLog:text")]
    assert "Session/Turn/Listen: INVALID -> RUNNING" in changes
    assert "Session/Turn/Listen: RUNNING -> SUCCESS" in changes
    assert not any("RUNNING -> RUNNING" in c for c in changes)
    assert {r["tick"] for r in rows["/tree_changes"]} == {1, 3, 4}


def test_transcript_and_world(tmp_path: Path) -> None:
    path = tmp_path / "session.rrd"
    _session(path)
    rows = read_rows(path)
    assert _column(rows, "/transcript", "TextLog:text") == [
        ["robot: Hello! What do you like to talk about?"],
        ["user: Football, mostly."],
    ]
    assert _column(rows, "/world/robot", "Points2D:positions") == [[[1.0, 2.0]]]
    assert _column(rows, "/world/people", "Points2D:positions") == [[[3.0, 4.0]]]
    assert _column(rows, "/world/people", "Points2D:labels") == [["p1 v=+0.50 a=+0.20"]]
    assert _column(rows, "/world/walls", "LineStrips2D:strips") == [
        [[[0.0, 0.0], [6.0, 0.0]], [[6.0, 0.0], [6.0, 5.0]]]
    ]
    assert "/world/people/heading" in rows and "/world/robot/heading" in rows


def test_walls_are_logged_only_when_they_change(tmp_path: Path) -> None:
    path = tmp_path / "world.rrd"
    walls = ((0.0, 0.0, 1.0, 0.0),)
    with Viz(path, recording_id="w") as viz:
        for tick in range(3):
            viz.set_time(tick, tick)
            viz.log_world(WorldSnapshot(float(tick), 0.0, 0.0, 0.0, (), walls))
    rows = read_rows(path)
    assert len(rows["/world/walls"]) == 1
    assert len(rows["/world/robot"]) == 3
    assert _column(rows, "/world/people", "Points2D:positions") == [[], [], []]


def test_recordings_are_deterministic(tmp_path: Path) -> None:
    _session(tmp_path / "a.rrd")
    _session(tmp_path / "b.rrd")
    assert read_rows(tmp_path / "a.rrd") == read_rows(tmp_path / "b.rrd")
    (entry,) = rc.RrdReader(tmp_path / "a.rrd").recordings()
    assert (entry.application_id, entry.recording_id) == ("pepper-app", "session-1")


def test_blueprint_lays_out_every_part(tmp_path: Path) -> None:
    path = tmp_path / "session.rrd"
    _session(path)
    reader = rc.RrdReader(path)
    (blueprint_entry,) = reader.blueprints()
    views = set()
    for chunk in reader.store(store=blueprint_entry).stream().to_chunks():
        batch = chunk.to_record_batch()
        if "ViewBlueprint:space_origin" in batch.schema.names:
            kind = batch.column("ViewBlueprint:class_identifier").to_pylist()[0][0]
            origin = batch.column("ViewBlueprint:space_origin").to_pylist()[0][0]
            views.add((kind, origin))
    expected = {
        ("Graph", "tree"),
        ("TextLog", "tree_changes"),
        ("TextLog", "transcript"),
        ("TimeSeries", "reward"),
        ("TimeSeries", "policy"),
        ("2D", "world"),
    } | {("TimeSeries", f"affect/{source}") for source in AFFECT_SOURCES}
    assert views == expected


def test_disabled_viz_writes_nothing(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    root, _ = _tree()
    viz = Viz(None, recording_id="off")
    assert not viz.enabled
    viz.set_time(0.0, 0)
    viz.log_tree_structure(root)
    root.tick_once()
    viz.log_tree_status(root)
    viz.log_affect(FusedAffect(_affect(0.1, "fused")))
    viz.log_scalar("reward/score", 1.0)
    viz.log_transcript("robot", "hi")
    viz.log_world(WorldSnapshot(0.0, 0.0, 0.0, 0.0))
    viz.close()
    assert list(tmp_path.iterdir()) == []


def test_unwritable_recording_path(tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(VizError, match="cannot write the recording"):
        Viz(blocker / "session.rrd", recording_id="x")


def test_viewer_missing_is_a_clear_error(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("PATH", str(tmp_path))
    monkeypatch.setattr(sys, "executable", str(tmp_path / "python"))
    with pytest.raises(VizError, match=r"no rerun viewer found.*--record FILE\.rrd"):
        Viz(None, recording_id="x", spawn=True)
