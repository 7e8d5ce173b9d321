"""The tablet server over real HTTP on loopback: pages, one-time tokens (403),
malformed answers (400, nothing stored), idempotent repeats, a 1 MB body,
non-JSON and wrong types."""

from __future__ import annotations

import http.client
import json
from collections.abc import Iterator
from pathlib import Path

import pytest

from pepper_app.study.db import StudyDB, Token
from pepper_app.study.design import load_study
from pepper_app.study.scaffold import write_study
from pepper_app.study.tablet_server import TabletServer


@pytest.fixture
def served(tmp_path: Path) -> Iterator[tuple[TabletServer, StudyDB, list[tuple[Token, dict]]]]:
    study = load_study(write_study(tmp_path / "s", participants=2, seed=0).root)
    calls: list[tuple[Token, dict]] = []
    with StudyDB(study.db_path) as db:
        db.enrol("P01", study.condition_of("P01").name)
        with TabletServer(
            db, study.questionnaires, on_answer=lambda t, v: calls.append((t, v))
        ) as srv:
            yield srv, db, calls


def _request(
    srv: TabletServer, method: str, path: str, body: bytes | None = None
) -> tuple[int, str, str]:
    conn = http.client.HTTPConnection("127.0.0.1", srv.port, timeout=10)
    try:
        headers = {"Content-Type": "application/json"} if body is not None else {}
        conn.request(method, path, body=body, headers=headers)
        resp = conn.getresponse()
        return resp.status, resp.getheader("Content-Type") or "", resp.read().decode()
    finally:
        conn.close()


def _post(srv: TabletServer, payload: object) -> tuple[int, dict]:
    status, _, text = _request(srv, "POST", "/answer", json.dumps(payload).encode())
    return status, json.loads(text)


SAM_OK = {"sam_valence": 7, "sam_arousal": 3}


def test_pages_and_static_files_are_served(served: tuple) -> None:
    srv, _, _ = served
    token, url = srv.issue("P01", 1, "nars")
    assert url == f"{srv.base_url}/q/nars?token={token}"
    status, ctype, page = _request(srv, "GET", url[len(srv.base_url) :])
    assert status == 200 and ctype.startswith("text/html")
    assert "I would feel uneasy if robots really had emotions." in page
    assert page.count("class='choice'") == 14 * 5 and token in page
    assert _request(srv, "GET", "/static/app.js")[0:2] == (200, "application/javascript")
    assert _request(srv, "GET", "/static/style.css")[0] == 200
    assert _request(srv, "GET", "/thanks")[0] == 200
    assert _request(srv, "GET", "/static/../server.py")[0] == 404
    _, sam_url = srv.issue("P01", 1, "sam")
    status, _, sam = _request(srv, "GET", sam_url[len(srv.base_url) :])
    assert status == 200 and sam.count("<svg") == 2 * 5 and "Pleasant" in sam
    assert "http://" not in sam.replace("http://www.w3.org/2000/svg", "")


def test_unknown_and_stale_tokens_are_forbidden(served: tuple) -> None:
    srv, db, calls = served
    assert _request(srv, "GET", "/q/sam?token=nope")[0] == 403
    assert _post(srv, {"token": "nope", "answers": SAM_OK})[0] == 403
    token, _ = srv.issue("P01", 1, "sam")
    assert _request(srv, "GET", f"/q/nars?token={token}")[0] == 403  # wrong questionnaire
    assert _post(srv, {"token": token, "answers": SAM_OK}) == (200, {"ok": True, "stored": True})
    # Idempotent: the same answers again change nothing and are not reported twice.
    assert _post(srv, {"token": token, "answers": SAM_OK}) == (200, {"ok": True, "stored": False})
    assert len(calls) == 1 and calls[0][1] == SAM_OK and calls[0][0].participant == "P01"
    # Stale: the used token cannot overwrite the answers, nor show the page again.
    status, reply = _post(srv, {"token": token, "answers": {"sam_valence": 1, "sam_arousal": 1}})
    assert status == 403 and "already answered" in reply["error"]
    assert _request(srv, "GET", f"/q/sam?token={token}")[0] == 403
    assert {(a.item, a.value) for a in db.answers()} == {("sam_valence", 7), ("sam_arousal", 3)}


@pytest.mark.parametrize(
    ("answers", "message"),
    [
        ({"sam_valence": 10, "sam_arousal": 3}, "outside 1..9"),
        ({"sam_valence": 0, "sam_arousal": 3}, "outside 1..9"),
        ({"sam_valence": "7", "sam_arousal": 3}, "whole number"),
        ({"sam_valence": 7.5, "sam_arousal": 3}, "whole number"),
        ({"sam_valence": True, "sam_arousal": 3}, "whole number"),
        ({"sam_valence": 7}, "missing item"),
        ({"sam_valence": 7, "sam_arousal": 3, "nars_1": 2}, "unknown item"),
        ([7, 3], "object"),
    ],
)
def test_malformed_answers_are_rejected_and_nothing_is_stored(
    served: tuple, answers: object, message: str
) -> None:
    srv, db, calls = served
    token, _ = srv.issue("P01", 1, "sam")
    status, reply = _post(srv, {"token": token, "answers": answers})
    assert status == 400 and message in reply["error"]
    assert db.answers() == [] and calls == []
    # The token is still good for a valid answer afterwards.
    assert _post(srv, {"token": token, "answers": SAM_OK})[0] == 200


def test_non_json_wrong_types_and_a_1_mb_body(served: tuple) -> None:
    srv, db, _ = served
    token, _ = srv.issue("P01", 1, "sam")
    status, _, text = _request(srv, "POST", "/answer", b"valence=7&arousal=3")
    assert status == 400 and "not valid JSON" in json.loads(text)["error"]
    status, _, text = _request(srv, "POST", "/answer", b"\xff\xfe\x00")
    assert status == 400
    assert _post(srv, ["not", "an", "object"])[0] == 400
    assert _post(srv, {"token": 12345, "answers": SAM_OK})[0] == 400
    big = json.dumps({"token": token, "answers": SAM_OK, "pad": "x" * (1024 * 1024)}).encode()
    status, _, text = _request(srv, "POST", "/answer", big)
    assert status == 413
    assert db.answers() == []
    assert _request(srv, "GET", "/health")[0] == 200  # still serving
