"""Tablet faults during a study, over real HTTP on loopback: the server's thread dies or its
port stops answering (the watch restarts it on the same port, the page is shown again), the
tablet cannot load the page (shown again every reshow_s), a form unanswerable past
outage_wait_s is recorded as missing with the reason, and an answer posted after the robot
stopped waiting is refused (403), nothing stored. Last, a study run through the NAOqi
emulator whose tablet goes offline: the questionnaire is missing, the run goes on."""

from __future__ import annotations

import http.client
import json
import socket
import time
import urllib.request
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path
from typing import Any

import pytest
from py_trees.common import Status

from hardware.errors import TabletPageError
from hardware.robot import requires_connection
from pepper_app.core.conversation import TabletOutage
from pepper_app.study.db import StudyDB
from pepper_app.study.design import Study, load_study
from pepper_app.study.forms import ServerWatch, StudyForms, TabletSettings
from pepper_app.study.scaffold import write_study
from pepper_app.study.tablet_server import TabletServer

from ...behaviours.conftest import ScriptedRobot

SAM_OK = {"sam_valence": 6, "sam_arousal": 4}


@pytest.fixture
def study(tmp_path: Path) -> Study:
    return load_study(write_study(tmp_path / "s", participants=2, seed=0).root)


@pytest.fixture
def served(study: Study) -> Iterator[tuple[TabletServer, StudyDB]]:
    with StudyDB(study.db_path) as db:
        db.enrol("P01", study.condition_of("P01").name)
        with TabletServer(db, study.questionnaires) as srv:
            yield srv, db


def _post(port: int, token: str, answers: dict[str, Any]) -> tuple[int, dict[str, Any]]:
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=5)
    try:
        body = json.dumps({"token": token, "answers": answers}).encode()
        conn.request("POST", "/answer", body=body, headers={"Content-Type": "application/json"})
        resp = conn.getresponse()
        return resp.status, json.loads(resp.read())
    finally:
        conn.close()


def _get(url: str) -> int:
    try:
        with urllib.request.urlopen(url, timeout=5) as resp:
            return int(resp.status)
    except urllib.error.HTTPError as exc:
        return int(exc.code)


def _kill_serving_thread(srv: TabletServer) -> None:
    """The serving loop raises on its next connection: the thread dies, the port stays bound
    and stops answering (connections wait in the backlog, never accepted)."""

    def boom() -> None:
        raise RuntimeError("serving thread died")

    srv._httpd._handle_request_noblock = boom  # type: ignore[method-assign]


def test_a_dead_serving_thread_is_detected_and_restarted_on_the_same_port(
    served: tuple[TabletServer, StudyDB],
) -> None:
    srv, db = served
    port = srv.port
    token, url = srv.issue("P01", 1, "sam")
    lines: list[str] = []
    watch = ServerWatch(srv, interval_s=0.1, timeout_s=0.5, report=lines.append)
    watch.poll()
    assert watch.fault is None and lines == []
    _kill_serving_thread(srv)
    started = time.monotonic()
    watch.poll()  # the check's own connection kills the loop, then times out
    assert watch.fault is not None and "not answering" in watch.fault
    assert time.monotonic() - started < 3.0
    assert srv.failure == "RuntimeError: serving thread died"
    assert srv.restarts == 1 and srv.port == port and srv.serving
    watch.poll()
    assert watch.fault is None
    assert [phase for _, phase, _ in watch.history] == ["lost", "restarted", "back"]
    assert lines[0].startswith("tablet server lost: the tablet server is not answering")
    # The token issued before the restart is still good: the page, then the answer.
    assert _get(url) == 200
    assert _post(port, token, SAM_OK) == (200, {"ok": True, "stored": True})
    assert {(a.item, a.value) for a in db.answers()} == {("sam_valence", 6), ("sam_arousal", 4)}


def test_a_closed_port_is_reopened_by_the_watch_thread(
    served: tuple[TabletServer, StudyDB],
) -> None:
    srv, _ = served
    port = srv.port
    token, _ = srv.issue("P01", 1, "sam")
    with ServerWatch(srv, interval_s=0.05, timeout_s=0.5) as watch:
        srv._httpd.shutdown()  # the serving thread ends and the port closes
        srv._httpd.server_close()
        deadline = time.monotonic() + 5.0
        while srv.restarts == 0 or watch.fault is not None:
            assert time.monotonic() < deadline, watch.history
            time.sleep(0.02)
        assert "not answering" in watch.history[0][2]
    assert _post(port, token, SAM_OK)[0] == 200


def test_a_port_taken_by_another_process_keeps_the_fault(
    served: tuple[TabletServer, StudyDB],
) -> None:
    srv, _ = served
    port = srv.port
    srv._httpd.shutdown()
    srv._httpd.server_close()
    squatter = socket.socket()
    squatter.bind(("127.0.0.1", port))
    squatter.listen(1)
    try:
        watch = ServerWatch(srv, interval_s=0.1, timeout_s=0.3)
        watch.poll()
        assert watch.fault is not None
        assert watch.history[-1][1] == "restart failed" and str(port) in watch.history[-1][2]
    finally:
        squatter.close()
    watch.poll()  # the port is free again: restarted
    watch.poll()
    assert watch.fault is None and srv.port == port


def test_an_answer_after_the_robot_stopped_waiting_is_refused(
    served: tuple[TabletServer, StudyDB],
) -> None:
    srv, db = served
    forms = StudyForms(srv, "P01", 1)
    form = forms.open("sam")
    forms.close(form, "no self-report within 30 s")
    assert forms.missing == [("sam", "no self-report within 30 s")]
    status, reply = _post(srv.port, form.ticket, SAM_OK)
    assert status == 403 and "closed" in reply["error"]
    assert _get(form.url) == 403
    assert db.answers() == [] and forms.answers(form) is None
    # A run cut off with forms open: the next run closes them before it starts.
    left_open = forms.open("nars")
    assert db.close_open_tokens("P01") == 1
    assert _post(srv.port, left_open.ticket, {})[0] == 403


class TabletRobot(ScriptedRobot):
    """A scripted robot whose tablet fetches the shown page over HTTP, as Pepper's does;
    `wifi` False: the page cannot load (TabletPageError); `silent`: shown, never fetched."""

    def __init__(self, clock: Any) -> None:
        super().__init__(clock)
        self.wifi = True
        self.silent = False
        self.shows = 0

    @requires_connection
    def show_tablet(self, url: str) -> None:
        self.calls.append(f"show:{url}")
        self.shows += 1
        if not self.wifi:
            raise TabletPageError(f"the tablet could not show {url} (tried 3 times)")
        if not self.silent:
            assert _get(url) == 200


def _leaf(harness: Any, clock: Any, srv: TabletServer, xml: str, **waits: Any) -> tuple:
    robot = TabletRobot(clock)
    h = harness(xml, robot=robot)
    watch = ServerWatch(srv, interval_s=0.05, timeout_s=0.5)
    settings = replace(TabletSettings(), **waits)
    forms = StudyForms(srv, "P01", 1, settings=settings, watch=watch, track_loads=True)
    h.services.forms = forms
    return h, robot, forms, watch


def _tick_until(h: Any, done: Any, wall_s: float = 10.0) -> Status:
    deadline = time.monotonic() + wall_s
    while True:
        status = h.tick()
        if done(h) or status != Status.RUNNING:
            return status
        assert time.monotonic() < deadline, [n for n in h.notes if isinstance(n, TabletOutage)]
        time.sleep(0.005)


def _outages(h: Any) -> list[tuple[str, str]]:
    return [(n.phase, n.reason) for n in h.notes if isinstance(n, TabletOutage)]


def test_the_questionnaire_waits_out_a_server_restart_and_shows_the_page_again(
    harness: Any, clock: Any, served: tuple[TabletServer, StudyDB]
) -> None:
    srv, _ = served
    h, robot, forms, watch = _leaf(
        harness, clock, srv, '<Questionnaire name="q" questionnaire="sam"/>'
    )
    with watch:
        h.tick()
        (form,) = [f for f in [getattr(h.node("q")._page, "form", None)] if f is not None]
        assert robot.shows == 1
        _kill_serving_thread(srv)
        _tick_until(h, lambda h: any(p == "lost" for p, _ in _outages(h)))
        assert "waiting for sam: the tablet server is not answering" in h.node("q").feedback_message
        _tick_until(h, lambda h: any(p == "back" for p, _ in _outages(h)))
        assert robot.shows == 2 and srv.restarts >= 1  # shown again once it was back
        assert _post(srv.port, form.ticket, SAM_OK)[0] == 200
        assert _tick_until(h, lambda h: False) == Status.SUCCESS
    assert h.node("q").answered == SAM_OK and forms.missing == []
    assert [p for p, _ in _outages(h)] == ["lost", "back"]
    assert robot.calls[-1] == "hide"


def test_a_page_the_tablet_cannot_load_is_shown_again_until_it_loads(
    harness: Any, clock: Any, served: tuple[TabletServer, StudyDB]
) -> None:
    srv, _ = served
    h, robot, forms, _ = _leaf(
        harness, clock, srv, '<Questionnaire name="q" questionnaire="nars"/>', reshow_s=2.0
    )
    robot.wifi = False
    h.tick()
    assert _outages(h)[0][0] == "lost" and "could not load the page" in _outages(h)[0][1]
    for _ in range(45):  # 4.5 s of session clock: shown again at 2 s and 4 s
        h.tick()
    assert robot.shows == 3
    robot.wifi = True
    _tick_until(h, lambda h: any(p == "back" for p, _ in _outages(h)))
    assert robot.shows == 4 and h.node("q").status == Status.RUNNING
    assert forms.missing == []


def test_a_page_that_never_loads_is_caught_by_the_servers_load_check(
    harness: Any, clock: Any, served: tuple[TabletServer, StudyDB]
) -> None:
    srv, _ = served
    h, robot, _, _ = _leaf(
        harness,
        clock,
        srv,
        '<Questionnaire name="q" questionnaire="nars"/>',
        load_timeout_s=0.2,
        reshow_s=1.0,
    )
    robot.silent = True  # showWebview said yes; onPageFinished never came
    _tick_until(h, lambda h: bool(_outages(h)))
    assert _outages(h) == [("lost", "the tablet did not load the page")]
    robot.silent = False
    _tick_until(h, lambda h: any(p == "back" for p, _ in _outages(h)))
    assert robot.shows >= 2


def test_a_page_the_tablet_loads_while_being_shown_stays_healthy(
    harness: Any, clock: Any, served: tuple[TabletServer, StudyDB]
) -> None:
    """The emulator and this robot fetch the page inside show_tablet: the load is older
    than show_tablet's return, and must still count as the load of that show."""
    srv, _ = served
    h, robot, _, _ = _leaf(
        harness, clock, srv, '<Questionnaire name="q" questionnaire="nars"/>', load_timeout_s=0.1
    )
    deadline = time.monotonic() + 0.6
    while time.monotonic() < deadline:
        assert h.tick() == Status.RUNNING
        time.sleep(0.01)
    assert robot.shows == 1 and _outages(h) == []


def test_an_outage_past_the_bound_records_the_form_missing_and_refuses_late_answers(
    harness: Any, clock: Any, served: tuple[TabletServer, StudyDB]
) -> None:
    srv, db = served
    h, robot, forms, _ = _leaf(
        harness,
        clock,
        srv,
        '<SelfReport name="sam"/>',
        outage_wait_s=6.0,
        reshow_s=5.0,
    )
    robot.wifi = False
    start = clock.now()
    assert _tick_until(h, lambda h: False) == Status.SUCCESS
    assert clock.now() - start == pytest.approx(6.0, abs=0.3)
    phases = [p for p, _ in _outages(h)]
    assert phases == ["lost", "missing"]
    ((qid, reason),) = forms.missing
    assert qid == "sam" and "could not load the page" in reason and "for 6 s" in reason
    assert robot.calls[-1] == "hide"
    shown = next(c for c in robot.calls if c.startswith("show:"))
    token = shown.split("token=", 1)[1]
    status, reply = _post(srv.port, token, SAM_OK)
    assert status == 403 and "closed" in reply["error"] and db.answers() == []


def test_a_study_run_whose_tablet_goes_offline_records_the_questionnaire_missing(
    tmp_path: Path,
) -> None:
    from hardware.naoqi_emulator.emulator import NaoqiEmulator
    from hardware.naoqi_emulator.sim_backing import SimBacking
    from pepper_app.record.store import SessionStore
    from pepper_app.session.app_config import AppConfig
    from pepper_app.speech.config import ListenConfig
    from pepper_app.study.participant_run import run_participant

    from .test_study_emulator import FAST

    study = write_study(tmp_path / "s", participants=2, seed=2, turns=1, policy="rules")
    toml = study.root / "study.toml"
    toml.write_text(
        toml.read_text() + "\n[tablet]\noutage_wait_s = 3.0\nreshow_s = 1.0\n", encoding="utf-8"
    )
    study = load_study(study.root)
    config = replace(AppConfig(), listen=ListenConfig(engine="wordspot"))
    backing = SimBacking("enthusiast", seed=1, speed=20.0)
    out = tmp_path / "out.txt"
    with NaoqiEmulator(speed=20.0, backing=backing) as emulator, out.open("w") as fh:
        emulator.tablet_fault = "offline"
        result = run_participant(
            study,
            "P01",
            backend="naoqi",
            robot_overrides={"url": emulator.url, **FAST},
            config=config,
            out=fh,
        )
        offline_loads = list(emulator.tablet_loads)
    # Missing answers, not a lost participant: the run went on and finished.
    assert result["status"] == "finished" and result["exit_code"] == 0, result
    assert [m["questionnaire"] for m in result["missing"]] == ["nars", "sam", "ues_sf"]
    assert all("could not load the page" in m["reason"] for m in result["missing"])
    assert len(offline_loads) >= 2 and not any(ok for _, ok in offline_loads)
    text = out.read_text()
    assert "tablet (nars): the tablet could not load the page" in text
    assert "nars (session 1) recorded as missing" in text
    with SessionStore(study.db_path, readonly=True) as store:
        sessions = store.list_sessions()
        kinds = [kind for s in sessions for _, kind, _ in store.events(s.id)]
        payloads = [p for s in sessions for _, k, p in store.events(s.id) if k == "tablet_missing"]
    assert kinds.count("tablet_lost") == 3 and kinds.count("tablet_missing") == 3
    assert [p["questionnaire"] for p in payloads] == ["nars", "sam", "ues_sf"]
    with StudyDB(study.db_path) as db:
        assert not [a for a in db.answers() if a.value is not None]


def test_the_emulated_tablet_offline_and_silent(served: tuple[TabletServer, StudyDB]) -> None:
    from hardware.naoqi_emulator.emulator import NaoqiEmulator

    srv, _ = served
    _, url = srv.issue("P01", 1, "nars")
    token = url.split("token=", 1)[1]
    with NaoqiEmulator(speed=20.0) as emulator:
        emulator.tablet_fault = "offline"
        assert emulator.show_page(url) is False
        emulator.tablet_fault = "silent"
        assert emulator.show_page(url) is True and emulator.tablet_url == url
        assert srv.loaded_at(token) is None  # shown, never fetched
        emulator.tablet_fault = None
        assert emulator.show_page(url) is True and srv.loaded_at(token) is not None
        assert [ok for _, ok in emulator.tablet_loads] == [False, False, True]


def test_a_simulated_participant_who_cannot_reach_the_server_leaves_the_form_open(
    served: tuple[TabletServer, StudyDB],
) -> None:
    from pepper_app.study.participant_run import post_form

    srv, _ = served
    srv._httpd.shutdown()
    srv._httpd.server_close()
    forms = StudyForms(srv, "P01", 1, fill=lambda form, url: post_form(url, dict(SAM_OK)))
    form = forms.open("sam")  # the POST fails: no exception into the leaf's tick
    assert forms.answers(form) is None
    srv.restart()
    assert _post(srv.port, form.ticket, SAM_OK)[0] == 200
