"""`study run` on the NAOqi backend against the sim-backed emulator: its ALTabletService
fetches every page from the real tablet server (200, HTML) and its simulated person
answers by POSTing what the page's form posts; the answers land in the database."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from hardware.naoqi_emulator.emulator import NaoqiEmulator
from hardware.naoqi_emulator.sim_backing import SimBacking
from pepper_app.session.app_config import AppConfig
from pepper_app.speech.config import ListenConfig
from pepper_app.study.db import StudyDB
from pepper_app.study.participant_run import run_participant
from pepper_app.study.scaffold import write_study

FAST = {
    "heartbeat_s": 0.1,
    "heartbeat_timeout_s": 0.5,
    "reconnect_initial_s": 0.02,
    "reconnect_max_s": 0.2,
}


def test_study_run_through_the_emulator_uses_the_real_server(tmp_path: Path) -> None:
    study = write_study(tmp_path / "s", participants=2, seed=2, turns=2, policy="rules")
    config = replace(AppConfig(), listen=ListenConfig(engine="wordspot"))
    backing = SimBacking("enthusiast", seed=1, speed=20.0)
    with NaoqiEmulator(speed=20.0, backing=backing) as emulator:
        result = run_participant(
            study,
            "P01",
            backend="naoqi",
            robot_overrides={"url": emulator.url, **FAST},
            config=config,
        )
        loads = list(emulator.tablet_loads)
    assert result["status"] == "finished", result
    assert loads and all(ok for _, ok in loads)
    assert all(url.startswith("http://127.0.0.1:") and "/q/" in url for url, _ in loads)
    assert [q for q, _ in backing.form_posts] == ["nars", "sam", "ues_sf"]
    assert all(status == 200 for _, status in backing.form_posts)
    with StudyDB(study.db_path) as db:
        answers = [a for a in db.answers() if a.participant == "P01"]
    by_q = {q: [a for a in answers if a.questionnaire == q] for q in ("nars", "sam", "ues_sf")}
    assert [len(v) for v in by_q.values()] == [14, 2, 12]
    assert all(a.value is not None for a in answers)


def test_the_emulated_tablet_refuses_a_page_that_does_not_load(tmp_path: Path) -> None:
    with NaoqiEmulator(speed=20.0) as emulator:
        assert emulator.show_page("http://127.0.0.1:9/nothing-listens-here") is False
        assert emulator.tablet_loads == [("http://127.0.0.1:9/nothing-listens-here", False)]
        assert emulator.show_page("pepper-app://sam") is True
