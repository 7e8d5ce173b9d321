"""`study run` of one participant on the simulator through the real tablet server:
pre-questionnaire, session, SAM, post-questionnaire; refusal of a finished
participant, --again, and resuming at the first step not done."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from pepper_app.cli.main import main
from pepper_app.record.store import SessionStore
from pepper_app.study.db import StudyDB
from pepper_app.study.design import load_study
from pepper_app.study.scaffold import write_study


@pytest.fixture
def study_root(tmp_path: Path) -> Path:
    return write_study(tmp_path / "s", participants=2, seed=4, turns=2, policy="rules").root


def _answers(root: Path, pid: str) -> dict[tuple[int, str], dict[str, int | None]]:
    out: dict[tuple[int, str], dict[str, int | None]] = {}
    with StudyDB(root / "study.sqlite") as db:
        for a in db.answers():
            if a.participant == pid:
                out.setdefault((a.session, a.questionnaire), {})[a.item] = a.value
    return out


def test_a_participant_runs_pre_session_post_through_the_tablet_server(
    study_root: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["study", "run", str(study_root), "--participant", "P01", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["status"] == "finished" and summary["answers"] == 14 + 2 + 12
    answers = _answers(study_root, "P01")
    assert set(answers) == {(1, "nars"), (1, "sam"), (1, "ues_sf")}
    assert all(v is not None and 1 <= v <= 5 for v in answers[(1, "nars")].values())
    assert all(1 <= v <= 9 for v in answers[(1, "sam")].values() if v is not None)
    study = load_study(study_root)
    with StudyDB(study.db_path) as db:
        tokens = (
            db._db()
            .execute(
                "SELECT questionnaire, used_at IS NOT NULL FROM study_tokens"
                " WHERE participant = 'P01'"
            )
            .fetchall()
        )
        sessions = db.session_ids("P01")
    # Every questionnaire went through a one-time token, answered over HTTP.
    assert {q for q, _ in tokens} >= {"nars", "ues_sf", "sam"}
    assert all(used for q, used in tokens if q != "sam")
    with SessionStore(study.db_path, readonly=True) as store:
        trees = [store.get_session(s).tree for s in sessions]
    assert trees == ["study_pre", study.condition_of("P01").tree, "study_post"]
    # Finished: refused with a clear message, unless --again.
    assert main(["study", "run", str(study_root), "--participant", "P01"]) == 2
    assert "already finished" in capsys.readouterr().err
    assert main(["study", "run", str(study_root), "--participant", "P01", "--again"]) == 0
    assert main(["study", "run", str(study_root), "--participant", "P99"]) == 2


def test_an_interrupted_run_resumes_where_it_stopped(study_root: Path) -> None:
    study = load_study(study_root)
    kept = {f"nars_{i}": 1 for i in range(1, 15)}
    with StudyDB(study.db_path) as db:
        db.enrol("P02", study.condition_of("P02").name)
        db.add_answers("P02", 1, "nars", dict(kept))
        db.mark_step("P02", "pre")
        db.set_status("P02", "interrupted")
    assert main(["study", "run", str(study_root), "--participant", "P02"]) == 0
    answers = _answers(study_root, "P02")
    assert answers[(1, "nars")] == kept  # not asked again
    assert set(answers) == {(1, "nars"), (1, "sam"), (1, "ues_sf")}
    with StudyDB(study.db_path) as db:
        assert db.steps_done("P02") == {"pre", "session:1", "post"}
        assert db.status("P02") == "finished"
        with SessionStore(study.db_path, readonly=True) as store:
            trees = [store.get_session(s).tree for s in db.session_ids("P02")]
    assert "study_pre" not in trees


def test_the_tablet_table_of_study_toml_binds_the_server(study_root: Path) -> None:
    import socket

    from pepper_app.core.errors import DataError
    from pepper_app.study.participant_run import StudyForms, tablet_settings
    from pepper_app.study.tablet_server import TabletServer

    study = load_study(study_root)
    assert tablet_settings(study) == tablet_settings(study).__class__("127.0.0.1", 0, None)
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        free = probe.getsockname()[1]
    text = (study_root / "study.toml").read_text()
    (study_root / "study.toml").write_text(
        text + f'\n[tablet]\nhost = "127.0.0.1"\nport = {free}\npublic_host = "192.168.1.20"\n'
    )
    settings = tablet_settings(study)
    with StudyDB(study.db_path) as db:
        db.enrol("P01", "test")
        with TabletServer(db, study.questionnaires, host=settings.host, port=settings.port) as srv:
            assert srv.port == free
            form = StudyForms(srv, "P01", 1, settings.public_host).open("nars")
            assert form.url.startswith(f"http://192.168.1.20:{free}/q/nars?token=")
    (study_root / "study.toml").write_text(text + "\n[tablet]\nport = 70000\n")
    with pytest.raises(DataError, match="port"):
        tablet_settings(study)
