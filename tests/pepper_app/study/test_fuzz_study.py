"""Property-based fuzzing of the study's outside input (Hypothesis, profile "ci" as in
tests/pepper_app/test_fuzz.py; HYPOTHESIS_PROFILE=soak for a long run).

The tablet server over real sockets on loopback: random bytes as a request, random and
mutated JSON bodies (wrong types, huge numbers, NaN/Infinity, deep nesting, odd strings),
wrong / missing / duplicated Content-Length, chunked bodies, over-size bodies and a client
that declares more than it sends. Each case ends within a bounded time in a 4xx with a
JSON or HTML error message, or a 200 whose stored answers are valid; after each case the
server still answers a valid request.

The study files a study reads back: assignment.csv (truncated, bit-flipped, columns
renamed / dropped / duplicated, random bytes), study.toml (bit flips and every field of
the wrong type or range) and questionnaire data files: the typed error (one line, its
exit code) or a valid study, never another exception; and the CLI says it in one line.
"""

from __future__ import annotations

import json
import math
import socket
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from hypothesis import example, given
from hypothesis import strategies as st

from pepper_app.core.errors import DataError, PepperAppError, UsageError
from pepper_app.study.db import StudyDB
from pepper_app.study.design import ASSIGNMENT_FILE, STUDY_FILE, Study, load_study
from pepper_app.study.participant_run import tablet_settings
from pepper_app.study.questionnaires import load_file
from pepper_app.study.scaffold import write_study
from pepper_app.study.tablet_server import MAX_BODY, TabletServer

CASE_LIMIT_S = 4.0
"""No case may take longer (the server's read timeout is 0.5 s here)."""
SAM_OK = {"sam_valence": 5, "sam_arousal": 5}


# -- the tablet server ---------------------------------------------------------------------


@pytest.fixture(scope="module")
def served(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[TabletServer, StudyDB]]:
    root = tmp_path_factory.mktemp("fuzz-study")
    study = load_study(write_study(root / "s", participants=2, seed=0).root)
    with StudyDB(study.db_path) as db:
        db.enrol("P01", study.condition_of("P01").name)
        with TabletServer(db, study.questionnaires, read_timeout_s=0.5) as srv:
            yield srv, db


def _exchange(port: int, data: bytes, *, close_write: bool = True) -> bytes:
    """Send `data` as one request and read until the server closes (or stops talking)."""
    with socket.create_connection(("127.0.0.1", port), timeout=CASE_LIMIT_S) as sock:
        try:
            sock.sendall(data)
            if close_write:
                sock.shutdown(socket.SHUT_WR)
        except OSError:
            pass  # the server may answer and close before it read everything
        chunks = []
        try:
            while chunk := sock.recv(65536):
                chunks.append(chunk)
        except (ConnectionResetError, TimeoutError):
            pass
    return b"".join(chunks)


def _responses(reply: bytes) -> list[tuple[int, str, bytes]]:
    """Every (status, content type, body) in a reply stream (keep-alive may give several)."""
    out = []
    rest = reply
    while rest:
        head, sep, rest = rest.partition(b"\r\n\r\n")
        assert sep, f"a reply without a full header: {head[:200]!r}"
        lines = head.decode("iso-8859-1").split("\r\n")
        proto, status = lines[0].split(" ", 2)[:2]
        assert proto.startswith("HTTP/1."), lines[0]
        headers = {k.lower(): v.strip() for k, _, v in (h.partition(":") for h in lines[1:])}
        length = int(headers.get("content-length", len(rest)))
        out.append((int(status), headers.get("content-type", ""), rest[:length]))
        rest = rest[length:]
    return out


def _check_reply(reply: bytes, request: bytes) -> list[tuple[int, str, bytes]]:
    """Only 4xx with a message, or 200; nothing at all only for a request without a line."""
    responses = _responses(reply)
    if not responses:
        first = request.split(b"\n", 1)[0].strip()
        assert not first or b"\n" not in request, f"no reply to {request[:120]!r}"
    for status, ctype, body in responses:
        assert status == 200 or 400 <= status < 500, (status, body[:200])
        if status >= 400:
            if ctype.startswith("application/json"):
                message = json.loads(body)["error"]
                assert isinstance(message, str) and 0 < len(message) <= 300, message
            else:
                assert ctype.startswith("text/html") and body, (status, ctype, body[:200])
    return responses


def _still_serving(srv: TabletServer) -> None:
    reply = _exchange(srv.port, b"GET /health HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n")
    assert _responses(reply)[0][0] == 200
    assert srv.serving


def _post_bytes(body: bytes, *, length: str | None = "auto", extra: str = "") -> bytes:
    head = "POST /answer HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n"
    if length == "auto":
        head += f"Content-Length: {len(body)}\r\n"
    elif length is not None:
        head += f"Content-Length: {length}\r\n"
    return (head + extra + "Connection: close\r\n\r\n").encode("latin-1") + body


def _run_case(srv: TabletServer, request: bytes, *, close_write: bool = True) -> list[Any]:
    started = time.monotonic()
    reply = _exchange(srv.port, request, close_write=close_write)
    assert time.monotonic() - started < CASE_LIMIT_S
    responses = _check_reply(reply, request)
    _still_serving(srv)
    return responses


@given(st.binary(max_size=3000))
@example(b"\r\n")
@example(b"GET /health\r\n")  # HTTP/0.9
@example(b"POST /answer HTTP/1.1\r\n" + b"X: " + b"a" * 70000 + b"\r\n\r\n")
@example(b"GET /" + b"a" * 70000 + b" HTTP/1.1\r\n\r\n")
@example(b"\x16\x03\x01\x02\x00\x01\x00\x01\xfc\x03\x03")  # a TLS hello
def test_random_bytes_get_a_4xx_or_nothing_and_the_server_lives(
    served: tuple[TabletServer, StudyDB], data: bytes
) -> None:
    _run_case(served[0], data)


def _json_values() -> st.SearchStrategy[Any]:
    leaves = (
        st.none()
        | st.booleans()
        | st.integers()
        | st.integers(min_value=10**18, max_value=10**40)
        | st.floats(allow_nan=True, allow_infinity=True)
        | st.text(max_size=30)
    )
    return st.recursive(
        leaves,
        lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=12), inner),
        max_leaves=20,
    )


@given(_json_values())
@example([[[[]]]])
@example({"token": None, "answers": SAM_OK})
@example({"token": "\ud800", "answers": SAM_OK})
@example({"token": "a\x00b", "answers": SAM_OK})
@example({"token": "x" * 20000, "answers": SAM_OK})
def test_random_json_bodies_are_refused_with_a_message(
    served: tuple[TabletServer, StudyDB], value: Any
) -> None:
    srv, db = served
    before = len(db.answers())
    body = json.dumps(value).encode("utf-8", "surrogatepass")
    (status, _, _), *_ = _run_case(srv, _post_bytes(body))
    assert 400 <= status < 500 and len(db.answers()) == before


MUTATIONS = st.sampled_from(
    ["value", "drop", "add", "token", "answers", "flip", "truncate", "duplicate_key"]
)


@given(
    MUTATIONS,
    st.sampled_from(sorted(SAM_OK)),
    _json_values(),
    st.integers(min_value=0, max_value=10**6),
)
@example("value", "sam_valence", float("nan"), 0)
@example("value", "sam_valence", float("inf"), 0)
@example("value", "sam_valence", 10**400, 0)
@example("value", "sam_valence", -(10**30), 0)
@example("value", "sam_valence", 5.0, 0)
@example("value", "sam_valence", "5", 0)
@example("value", "sam_valence", None, 0)
@example("duplicate_key", "sam_valence", 9, 0)
def test_mutated_valid_answers_are_refused_or_stored_valid(
    served: tuple[TabletServer, StudyDB], how: str, item: str, value: Any, n: int
) -> None:
    srv, db = served
    token, _ = srv.issue("P01", 1, "sam")
    payload: dict[str, Any] = {"token": token, "answers": dict(SAM_OK)}
    if how == "value":
        payload["answers"][item] = value
    elif how == "drop":
        del payload["answers"][item]
    elif how == "add":
        payload["answers"][str(value)[:20] or "x"] = 3
    elif how == "token":
        payload["token"] = value if n % 2 else token[: n % len(token)] + "A"
    elif how == "answers":
        payload["answers"] = value
    text = json.dumps(payload, allow_nan=True)
    body = text.encode("utf-8", "surrogatepass")
    if how == "flip" and body:
        i = n % len(body)
        body = body[:i] + bytes([body[i] ^ (1 << (n % 8))]) + body[i + 1 :]
    elif how == "truncate":
        body = body[: n % (len(body) + 1)]
    elif how == "duplicate_key":
        body = body[:-1] + b', "token": "' + b"other" + b'"}'
    (status, _, reply), *_ = _run_case(srv, _post_bytes(body))
    record = db.token(token)
    if status == 200:
        stored = json.loads(record.answer_json or "null")
        q = srv.questionnaires["sam"]
        assert set(stored) == set(q.item_ids)
        assert all(v is None or (type(v) is int and 1 <= v <= 9) for v in stored.values())
    else:
        assert 400 <= status < 500 and not record.used, reply


def test_a_number_too_long_to_parse_and_nesting_too_deep_are_400(
    served: tuple[TabletServer, StudyDB],
) -> None:
    srv, db = served
    token, _ = srv.issue("P01", 1, "sam")
    for raw in (
        b'{"token": "%s", "answers": {"sam_valence": %s, "sam_arousal": 5}}'
        % (token.encode(), b"9" * 5000),
        b"[" * 30000 + b"]" * 30000,
        b'{"token": "%s", "answers": %s}' % (token.encode(), b"[" * 20000 + b"]" * 20000),
        b'{"token": "%s", "answers": {"sam_valence": NaN, "sam_arousal": Infinity}}'
        % token.encode(),
    ):
        (status, _, reply), *_ = _run_case(srv, _post_bytes(raw))
        assert status == 400, reply
    assert not db.token(token).used


@pytest.mark.parametrize(
    ("length", "extra", "expected"),
    [
        (None, "", 411),
        ("abc", "", 411),
        ("-1", "", 400),
        ("1e3", "", 411),
        ("99999999999999999999999", "", 413),
        (str(MAX_BODY + 1), "", 413),
        ("5", "", 400),  # shorter than the body: the first 5 bytes are not JSON
        ("auto", "Content-Length: 3\r\n", 400),  # two different lengths
        (None, "Transfer-Encoding: chunked\r\n", 411),
    ],
)
def test_content_length_faults_get_their_4xx(
    served: tuple[TabletServer, StudyDB], length: str | None, extra: str, expected: int
) -> None:
    srv, db = served
    token, _ = srv.issue("P01", 1, "sam")
    body = json.dumps({"token": token, "answers": SAM_OK}).encode()
    if "chunked" in extra:
        body = b"%x\r\n%s\r\n0\r\n\r\n" % (len(body), body)
    (status, _, reply), *_ = _run_case(srv, _post_bytes(body, length=length, extra=extra))
    assert status == expected, reply
    assert not db.token(token).used


def test_a_client_that_declares_more_than_it_sends_is_timed_out(
    served: tuple[TabletServer, StudyDB],
) -> None:
    srv, _ = served
    request = _post_bytes(b'{"token": "abc"', length="400")
    (status, _, reply), *_ = _run_case(srv, request, close_write=False)
    assert status == 408 and b"complete" in reply


def test_an_over_size_body_is_413_and_the_connection_closes(
    served: tuple[TabletServer, StudyDB],
) -> None:
    srv, _ = served
    body = b'{"token": "x", "answers": {"a": "' + b"a" * (2 * 1024 * 1024) + b'"}}'
    (status, _, _), *_ = _run_case(srv, _post_bytes(body))
    assert status == 413


@given(st.text(max_size=40), st.text(max_size=60))
@example("sam", "\x00")
@example("../../etc/passwd", "")
@example("sam", "%ED%A0%80")
def test_random_page_paths_and_tokens_get_a_page_or_a_4xx(
    served: tuple[TabletServer, StudyDB], path: str, token: str
) -> None:
    from urllib.parse import quote

    srv, _ = served
    target = f"/q/{quote(path, safe='/%')}?token={quote(token, safe='%')}"
    request = f"GET {target} HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n".encode()
    (status, _, _), *_ = _run_case(srv, request)
    assert 400 <= status < 500


# -- the study's files ---------------------------------------------------------------------


@pytest.fixture(scope="module")
def study_files(tmp_path_factory: pytest.TempPathFactory) -> dict[str, bytes]:
    root = tmp_path_factory.mktemp("fuzz-files")
    study = write_study(root / "s", participants=8, seed=3)
    nars = next(p for p in Path(load_file.__code__.co_filename).parent.glob("*/nars.toml"))
    return {
        STUDY_FILE: (study.root / STUDY_FILE).read_bytes(),
        ASSIGNMENT_FILE: (study.root / ASSIGNMENT_FILE).read_bytes(),
        "nars.toml": nars.read_bytes(),
    }


def _one_line(exc: PepperAppError) -> None:
    text = str(exc)
    assert text and "\n" not in text and "Traceback" not in text, text
    assert exc.exit_code in (2, 3)


def _load(root: Path) -> Study | None:
    try:
        study = load_study(root)
        tablet_settings(study)
    except (DataError, UsageError) as exc:
        _one_line(exc)
        return None
    return study


def _mutate(data: bytes, how: str, n: int, text: str) -> bytes:
    if how == "truncate":
        return data[: n % (len(data) + 1)]
    if how == "flip":
        i = n % len(data)
        return data[:i] + bytes([data[i] ^ (1 << (n % 8))]) + data[i + 1 :]
    if how == "insert":
        i = n % (len(data) + 1)
        return data[:i] + text.encode("utf-8", "surrogatepass") + data[i:]
    if how == "delete_line":
        lines = data.split(b"\n")
        del lines[n % len(lines)]
        return b"\n".join(lines)
    if how == "duplicate_line":
        lines = data.split(b"\n")
        i = n % len(lines)
        return b"\n".join([*lines[: i + 1], lines[i], *lines[i + 1 :]])
    return text.encode("utf-8", "surrogatepass")  # "replace": random content


HOW = st.sampled_from(["truncate", "flip", "insert", "delete_line", "duplicate_line", "replace"])


def _study_dir(tmp_path: Path, files: dict[str, bytes], name: str, data: bytes) -> Path:
    root = tmp_path / f"s{time.monotonic_ns()}"
    root.mkdir()
    for file in (STUDY_FILE, ASSIGNMENT_FILE):
        (root / file).write_bytes(data if file == name else files[file])
    return root


@given(HOW, st.integers(min_value=0, max_value=10**6), st.text(max_size=40))
@example("replace", 0, "participant,condition,block\nP01,test,x\nP02,control,1\n")
@example("replace", 0, "participant,condition,block\nP01,test,99999999999999999999999\n")
@example("replace", 0, "participant,condition,block\nP01,test,\u00b2\nP02,control,1\n")
@example("replace", 0, "participant,condition,block\n  ,test,1\nP02,control,1\n")
@example("replace", 0, "participant,condition\nP01,test,1,extra,columns\nP02,control\n")
@example("replace", 0, "condition,participant,block\ntest,P01,0\ncontrol,P01,1\n")
@example("replace", 0, "participant;condition;block\nP01;test;1\n")
@example("replace", 0, '"unterminated\nP01,test,1\n')
@example("flip", 3, "")
def test_a_damaged_assignment_csv_is_a_data_error_or_a_valid_study(
    tmp_path: Path, study_files: dict[str, bytes], how: str, n: int, text: str
) -> None:
    data = _mutate(study_files[ASSIGNMENT_FILE], how, n, text)
    study = _load(_study_dir(tmp_path, study_files, ASSIGNMENT_FILE, data))
    if study is not None:
        assert study.assignment and len({a.participant for a in study.assignment}) == len(
            study.assignment
        )
        assert {a.condition for a in study.assignment} <= {c.name for c in study.conditions}


@given(HOW, st.integers(min_value=0, max_value=10**6), st.text(max_size=40))
@example("replace", 0, "study = 5\n")
@example("replace", 0, '[study]\nseed = "7"\nturns = 1\nsessions = 1\n')
@example("flip", 0, "")
def test_a_damaged_study_toml_is_a_data_error_or_a_valid_study(
    tmp_path: Path, study_files: dict[str, bytes], how: str, n: int, text: str
) -> None:
    data = _mutate(study_files[STUDY_FILE], how, n, text)
    _load(_study_dir(tmp_path, study_files, STUDY_FILE, data))


WRONG = st.sampled_from(
    ['"text"', "-1", "0", "1.5", "true", "[1, 2]", "{ a = 1 }", "1e400", "nan", "99999999999"]
)
STUDY_KEYS = [
    ("study", "seed"),
    ("study", "turns"),
    ("study", "sessions"),
    ("study", "policy"),
    ("study", "name"),
    ("questionnaires", "pre"),
    ("questionnaires", "per_session"),
    ("questionnaires", "post"),
    ("tablet", "host"),
    ("tablet", "port"),
    ("tablet", "public_host"),
    ("tablet", "outage_wait_s"),
    ("tablet", "reshow_s"),
    ("tablet", "health_interval_s"),
    ("tablet", "health_timeout_s"),
    ("tablet", "load_timeout_s"),
]


@pytest.mark.parametrize(("table", "key"), STUDY_KEYS)
@given(value=WRONG)
def test_every_study_toml_field_of_the_wrong_type_is_a_data_error_or_valid(
    tmp_path: Path, study_files: dict[str, bytes], table: str, key: str, value: str
) -> None:
    text = study_files[STUDY_FILE].decode()
    lines = [ln for ln in text.splitlines() if not ln.startswith(f"{key} =")]
    header = f"[{table}]"
    if header not in lines:
        lines.append(header)
    lines.insert(lines.index(header) + 1, f"{key} = {value}")
    study = _load(_study_dir(tmp_path, study_files, STUDY_FILE, "\n".join(lines).encode()))
    if study is not None:
        s = tablet_settings(study)
        assert 0 <= s.port < 65536 and all(
            math.isfinite(v) and v > 0
            for v in (s.outage_wait_s, s.reshow_s, s.health_interval_s, s.load_timeout_s)
        )
        assert study.turns >= 1 and study.sessions >= 1


@given(HOW, st.integers(min_value=0, max_value=10**6), st.text(max_size=40))
@example("replace", 0, 'id = "nars"\n[scale]\nmin = 1\nmax = "5"\n')
@example("replace", 0, 'id = "nars"\nitems = 5\n')
@example("replace", 0, 'id = "nars"\n[scale]\nmin = 5\nmax = 1\n')
def test_a_damaged_questionnaire_file_is_a_data_error_or_a_valid_questionnaire(
    tmp_path: Path, study_files: dict[str, bytes], how: str, n: int, text: str
) -> None:
    path = tmp_path / f"q{time.monotonic_ns()}.toml"
    path.write_bytes(_mutate(study_files["nars.toml"], how, n, text))
    try:
        q = load_file(path)
    except DataError as exc:
        _one_line(exc)
        return
    assert q.item_ids and q.minimum < q.maximum


@pytest.mark.parametrize(
    ("name", "content"),
    [
        (ASSIGNMENT_FILE, b"participant,condition,block\nP01,test,\xff\xfe\n"),
        (ASSIGNMENT_FILE, b"participant,condition,block\nP01,test,seven\n"),
        (STUDY_FILE, b"[study]\nseed = 1\xff\n"),
    ],
)
def test_the_cli_reports_a_damaged_study_in_one_line(
    tmp_path: Path,
    study_files: dict[str, bytes],
    capsys: pytest.CaptureFixture[str],
    name: str,
    content: bytes,
) -> None:
    from pepper_app.cli.main import main

    root = _study_dir(tmp_path, study_files, name, content)
    code = main(["study", "export", str(root), "--csv", str(tmp_path / "a.csv")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 3 and len(err) == 1 and "Traceback" not in err[0], err
    assert str(root) in err[0]
