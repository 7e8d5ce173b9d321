"""A process that records session after session does not keep each recording's threads."""

from __future__ import annotations

import os
from pathlib import Path

import rerun as rr

from pepper_app.record.recording import Viz

RECORDINGS = 6


def _os_threads() -> int:
    return len(os.listdir("/proc/self/task"))


def _record(path: Path) -> None:
    with Viz(path, recording_id=path.stem) as viz:
        assert viz._rec is not None
        for i in range(20):
            viz._rec.log("x", rr.Scalars([float(i)]))


def test_closed_recordings_release_their_stream_threads(tmp_path: Path) -> None:
    _record(tmp_path / "first.rrd")
    before = _os_threads()
    for k in range(RECORDINGS):
        _record(tmp_path / f"r{k}.rrd")
    grew = _os_threads() - before
    assert grew <= 0, f"{grew} threads left by {RECORDINGS} recordings"
    assert all((tmp_path / f"r{k}.rrd").stat().st_size > 0 for k in range(RECORDINGS))
