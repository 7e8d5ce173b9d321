"""`pepper-app sessions list|show|export` against a real session database."""

from __future__ import annotations

import csv
import hashlib
import json
from pathlib import Path

import pytest

from pepper_app.cli import main as cli_main
from pepper_app.record.store import SessionStore, TurnRecord


@pytest.fixture(autouse=True)
def _only_this_verb(monkeypatch: pytest.MonkeyPatch) -> None:
    """Build the real dispatcher with just this verb, so sibling verbs cannot interfere."""
    monkeypatch.setattr(cli_main, "VERBS", ("sessions",))


def _run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = cli_main.main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture
def db(tmp_path: Path) -> Path:
    path = tmp_path / "sessions.sqlite"
    with SessionStore(path) as store:
        sid = store.start_session(
            robot_id="pepper1",
            user_id="p1",
            persona="introvert",
            tree="session",
            condition="affect",
            seed=7,
            config_json="{}",
            started_at=0.0,
        )
        for i, (emotion, valence) in enumerate([("joy", 0.6), ("sadness", -0.4)]):
            store.add_turn(
                sid,
                TurnRecord(
                    index=i,
                    started_at=5.0 * i,
                    ended_at=5.0 * i + 4.0,
                    topic="travel",
                    user_text=f"I went to Rome, turn {i}",
                    user_affect={"emotion": emotion, "valence": valence, "arousal": 0.1},
                    robot_text="How was the food there?",
                    response_source="gpt",
                    reward=valence,
                    listen_latency_s=1.0,
                    respond_latency_s=0.05,
                    extras={"kl": 0.02},
                ),
            )
        store.end_session(sid, ended_at=10.0, status="completed", summary={"turns": 2})
        store.start_session(
            robot_id="pepper1",
            user_id="p2",
            persona=None,
            tree="baseline",
            condition="control",
            seed=None,
            config_json="{}",
            started_at=1_797_000_000.0,
        )
    return path


def test_list(db: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = _run(capsys, "sessions", "list", "--db", str(db))
    assert code == 0
    lines = out.splitlines()
    assert lines[0].split() == [
        "id",
        "started",
        "status",
        "turns",
        "user",
        "persona",
        "tree",
        "condition",
    ]
    assert lines[1].split() == [
        "1",
        "0.0s",
        "completed",
        "2",
        "p1",
        "introvert",
        "session",
        "affect",
    ]
    assert lines[2].split()[:3] == ["2", "2026-12-11", "14:40:00"]
    assert lines[2].split()[3:] == ["running", "0", "p2", "-", "baseline", "control"]


def test_list_json_is_the_last_line(db: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = _run(capsys, "sessions", "list", "--db", str(db), "--json")
    assert code == 0
    summary = json.loads(out.splitlines()[-1])
    assert [s["id"] for s in summary["sessions"]] == [1, 2]
    assert summary["sessions"][0]["summary"] == {"turns": 2}


def test_show(db: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = _run(capsys, "sessions", "show", "1", "--db", str(db))
    assert code == 0
    lines = out.splitlines()
    assert lines[0].startswith("session 1: completed, 2 turns, user p1 (persona introvert)")
    assert "summary: turns=2" in lines
    table = lines[lines.index(next(x for x in lines if x.startswith("turn"))) :]
    assert table[1].split()[:6] == ["0", "travel", "joy", "+0.60", "+0.60", "gpt"]
    assert table[2].split()[:6] == ["1", "travel", "sadness", "-0.40", "-0.40", "gpt"]
    assert "I went to Rome, turn 1" in table[2]


def test_show_json_carries_every_turn(db: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = _run(capsys, "sessions", "show", "1", "--db", str(db), "--json")
    assert code == 0
    summary = json.loads(out.splitlines()[-1])
    assert [t["index"] for t in summary["turns"]] == [0, 1]
    assert summary["turns"][1]["user_affect"]["emotion"] == "sadness"
    assert summary["session"]["persona"] == "introvert"


def test_show_session_without_turns(db: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = _run(capsys, "sessions", "show", "2", "--db", str(db))
    assert code == 0
    assert out.splitlines()[-1] == "no turns"


def test_export(db: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    target = tmp_path / "out.csv"
    code, out, _ = _run(
        capsys, "sessions", "export", "1", "--csv", str(target), "--db", str(db), "--json"
    )
    assert code == 0
    assert json.loads(out.splitlines()[-1])["turns"] == 2
    with target.open(newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["emotion"] for r in rows] == ["joy", "sadness"]
    assert [r["extra_kl"] for r in rows] == ["0.02", "0.02"]


def test_reading_never_modifies_the_database(db: Path, capsys: pytest.CaptureFixture[str]) -> None:
    before = hashlib.sha256(db.read_bytes()).hexdigest()
    for argv in (("list",), ("show", "1"), ("show", "99")):
        _run(capsys, "sessions", *argv, "--db", str(db))
    assert hashlib.sha256(db.read_bytes()).hexdigest() == before


def test_unknown_id(db: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, _, err = _run(capsys, "sessions", "show", "99", "--db", str(db))
    assert code == 3
    assert "no session with id 99" in err
    assert "Traceback" not in err
    code, _, err = _run(capsys, "sessions", "export", "99", "--csv", "x.csv", "--db", str(db))
    assert code == 3 and "no session with id 99" in err


def test_missing_db(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    missing = tmp_path / "nope.sqlite"
    code, _, err = _run(capsys, "sessions", "list", "--db", str(missing))
    assert code == 3
    assert f"{missing}: no such session database" in err
    assert not missing.exists()


def test_foreign_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    foreign = tmp_path / "notes.txt"
    foreign.write_text("not a database at all\n" * 100)
    code, _, err = _run(capsys, "sessions", "list", "--db", str(foreign))
    assert code == 3
    assert "not a readable SQLite database" in err
    assert foreign.read_text() == "not a database at all\n" * 100


def test_bad_arguments(db: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        cli_main.main(["sessions", "show", "one", "--db", str(db)])
    assert exc.value.code == 2
    assert "invalid int value: 'one'" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        cli_main.main(["sessions", "export", "1", "--db", str(db)])
    assert exc.value.code == 2
    assert "--csv" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        cli_main.main(["sessions"])
    assert exc.value.code == 2


def test_default_db_path_is_under_runs(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.chdir(tmp_path)
    code, _, err = _run(capsys, "sessions", "list")
    assert code == 3
    assert "runs/sessions.sqlite: no such session database" in err
