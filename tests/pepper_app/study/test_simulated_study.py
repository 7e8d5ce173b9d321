"""`study simulate` end to end on simulated participants (both trees, the rule policy),
then export and report through the CLI; a second simulate resumes (skips the finished)."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from pepper_app.cli.main import main
from pepper_app.record.store import SessionStore
from pepper_app.study.db import StudyDB
from pepper_app.study.design import load_study
from pepper_app.study.simulated_study import persona_of


def _last_json(out: str) -> dict[str, object]:
    return json.loads(out.strip().splitlines()[-1])


def test_simulated_study_end_to_end(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    root = tmp_path / "sim"
    argv = ["study", "init", str(root), "--participants", "4", "--seed", "5", "--turns", "2"]
    assert main([*argv, "--policy", "rules"]) == 0
    capsys.readouterr()
    assert main(["study", "simulate", str(root), "--json"]) == 0
    assert _last_json(capsys.readouterr().out)["simulated"] == 4
    study = load_study(root)
    assert not (root / ".simulate").exists()  # every participant's file was merged
    with StudyDB(study.db_path) as db:
        people = db.participants()
        assert [p[3] for p in people] == ["finished"] * 4
        assert [p[2] for p in people] == [persona_of(study, i) for i in range(4)]
        ids = {p[0]: db.session_ids(p[0]) for p in people}
    with SessionStore(study.db_path, readonly=True) as store:
        for pid, sessions in ids.items():
            assert len(sessions) == 1
            row = store.get_session(sessions[0])
            assert row.tree == study.condition_of(pid).tree
            assert row.turns == 2
    csv_path = tmp_path / "answers.csv"
    assert main(["study", "export", str(root), "--csv", str(csv_path), "--json"]) == 0
    assert _last_json(capsys.readouterr().out)["rows"] == 4 * (14 + 12 + 2)
    with csv_path.open() as fh:
        rows = list(csv.DictReader(fh))
    assert {r["questionnaire"] for r in rows} == {"nars", "ues_sf", "sam"}
    for r in rows:
        assert r["condition"] == study.condition_of(r["participant"]).name
        if r["value"]:
            limit = 9 if r["questionnaire"] == "sam" else 5
            assert 1 <= int(r["value"]) <= limit
    assert main(["study", "report", str(root), "--out", str(tmp_path / "rep"), "--json"]) == 0
    report = json.loads((tmp_path / "rep" / "report.json").read_text())
    by = {m["measure"]: m for m in report["measures"]}
    assert by["ues_overall"]["n_test"] == 2 and by["ues_overall"]["n_control"] == 2
    assert by["mean_valence"]["mean_test"] is not None
    capsys.readouterr()
    # Resuming: everyone finished, nothing reruns.
    assert main(["study", "simulate", str(root), "--json"]) == 0
    assert _last_json(capsys.readouterr().out) | {"wall_s": 0} == {
        "simulated": 0,
        "skipped": 4,
        "study": str(root),
        "wall_s": 0,
    }


def test_report_without_answers_is_a_clear_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    root = tmp_path / "empty"
    assert main(["study", "init", str(root), "--participants", "2"]) == 0
    assert main(["study", "report", str(root), "--out", str(tmp_path / "r")]) == 3
    assert "no answers yet" in capsys.readouterr().err
