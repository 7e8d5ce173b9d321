"""The tablet web server: questionnaire pages out, answers in, over plain HTTP.

Standard library only (`http.server.ThreadingHTTPServer` on a daemon thread):
the load is one tablet a few requests a minute, the pages are static files and
one template, and Pepper's tablet needs nothing beyond HTTP/1.1 GET and POST,
so a dependency would add nothing but weight.

Routes:
- `GET /q/<questionnaire>?token=T`: the page (403 page for an unknown or used token);
- `GET /static/app.js|style.css`, `GET /thanks`, `GET /health`;
- `POST /answer`: JSON `{"token": T, "answers": {item: int | null, ...}}` naming
  every item of the token's questionnaire. 200 `{"ok": true, "stored": bool}`
  (`stored` false for an identical repeat: idempotent); 403 `{"error"}` for an
  unknown token, one already used with other answers, or one closed because
  the robot stopped waiting for it (`StudyDB.close_token`); 400 `{"error"}` for a
  body that is not JSON, wrong types, unknown or missing items, or a value out
  of the scale (nothing stored); 413 for a body over `MAX_BODY` bytes.

Tokens are one-time and bound to (participant, session, questionnaire) in the
study database, so another device on the network cannot inject or overwrite
answers without the token the robot showed. `on_answer(token, values)` is
called on the request thread after a new answer set is committed.
"""

from __future__ import annotations

import json
import logging
import re
import sys
import threading
import time
from collections.abc import Callable
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from types import TracebackType
from typing import Any
from urllib.parse import parse_qs, quote, urlsplit

from pepper_app.study.db import StudyDB, Token, TokenError, canonical_json
from pepper_app.study.pages import STATIC_FILES, page_file, render_error, render_questionnaire
from pepper_app.study.questionnaires import Questionnaire

log = logging.getLogger(__name__)

TOKEN_FORM = re.compile(r"[A-Za-z0-9_-]{8,128}")
"""What an issued token looks like (`secrets.token_urlsafe`); anything else is unknown."""
MAX_BODY = 64 * 1024
"""Largest POST body accepted (an answer set is well under 1 KiB)."""
DRAIN_LIMIT = 4 * 1024 * 1024
READ_TIMEOUT_S = 10.0
"""How long a request may take to arrive (a client that stops sending gets 408)."""
STOP_WAIT_S = 2.0
"""How long closing or restarting waits for the old serving thread to stop."""

AnswerCallback = Callable[[Token, dict[str, int | None]], None]


class AnswerError(ValueError):
    """A submitted answer set is malformed (HTTP 400)."""


def parse_answers(q: Questionnaire, body: object) -> dict[str, int | None]:
    """The `answers` of a decoded POST body, checked against `q`.

    Raises:
        AnswerError: not an object of every item to an integer in range or null.
    """
    if not isinstance(body, dict):
        raise AnswerError("expected a JSON object with 'token' and 'answers'")
    answers = body.get("answers")
    if not isinstance(answers, dict):
        raise AnswerError("'answers' must be an object of item -> value")
    unknown = sorted(set(answers) - set(q.item_ids))
    if unknown:
        raise AnswerError(f"unknown item(s) for {q.id}: {', '.join(unknown)}")
    missing = [i for i in q.item_ids if i not in answers]
    if missing:
        raise AnswerError(f"missing item(s): {', '.join(missing)}")
    out: dict[str, int | None] = {}
    for item in q.item_ids:
        value = answers[item]
        if value is None:
            out[item] = None
            continue
        try:
            out[item] = q.check_value(item, value)
        except ValueError as exc:
            raise AnswerError(str(exc)) from None
    return out


class TabletServer:
    """Serves a study's tablet pages on `host:port` (0 = a free port) until closed.

    `restart()` serves again on the same address after the serving thread died
    or stopped answering (the tablet's URLs, tokens and answers stay valid: they
    live in the database). `loaded_at(token)` is when a page for that token was
    last served (the tablet's page-load signal, seen from the server).
    """

    def __init__(
        self,
        db: StudyDB,
        questionnaires: dict[str, Questionnaire],
        *,
        host: str = "127.0.0.1",
        port: int = 0,
        on_answer: AnswerCallback | None = None,
        read_timeout_s: float = READ_TIMEOUT_S,
    ) -> None:
        self.db = db
        self.read_timeout_s = read_timeout_s
        self.questionnaires = questionnaires
        self.on_answer = on_answer
        self.restarts = 0
        self.failure: str | None = None
        """Why the serving thread last died, if it did."""
        self._lock = threading.Lock()
        self._loads: dict[str, float] = {}
        self._httpd = self._bind(host, port)
        self._address = (host, self.port)
        self._thread = self._serve()

    def _bind(self, host: str, port: int) -> ThreadingHTTPServer:
        handler = type("Handler", (_Handler,), {"app": self, "timeout": self.read_timeout_s})
        return _Server((host, port), handler)

    def _serve(self) -> threading.Thread:
        httpd = self._httpd

        def loop() -> None:
            try:
                httpd.serve_forever()
            except Exception as exc:  # the thread dies; the watch restarts the server
                self.failure = f"{type(exc).__name__}: {exc}"

        thread = threading.Thread(target=loop, name="tablet-server", daemon=True)
        thread.start()
        return thread

    @property
    def address(self) -> tuple[str, int]:
        """The host and port served (the port stays the same across restarts)."""
        return self._address

    @property
    def serving(self) -> bool:
        """Whether the serving thread is alive (it may still hang: see the watch)."""
        return self._thread.is_alive()

    def restart(self) -> None:
        """Stop whatever is left of the server and serve again on the same host and port.

        Raises:
            OSError: the port cannot be bound again (another process holds it).
        """
        with self._lock:
            _stop(self._httpd, self._thread)
            self._httpd = self._bind(*self._address)
            self._thread = self._serve()
            self.restarts += 1

    def page_loaded(self, token: str) -> None:
        """Called by the request thread that served a questionnaire page for `token`."""
        with self._lock:
            self._loads[token] = time.monotonic()

    def loaded_at(self, token: str) -> float | None:
        """When (`time.monotonic`) a page for `token` was last served; None if never."""
        with self._lock:
            return self._loads.get(token)

    @property
    def port(self) -> int:
        return int(self._httpd.server_address[1])

    @property
    def base_url(self) -> str:
        host = str(self._httpd.server_address[0])
        return f"http://{host}:{self.port}"

    def page_url(self, token: str, questionnaire: str, host: str | None = None) -> str:
        """The URL the tablet opens for one token (`host` overrides the bound address)."""
        base = f"http://{host}:{self.port}" if host else self.base_url
        return f"{base}/q/{questionnaire}?token={quote(token)}"

    def issue(self, participant: str, session: int, questionnaire: str) -> tuple[str, str]:
        """A new token for one questionnaire and the page URL that carries it."""
        token = self.db.issue_token(participant, session, questionnaire)
        return token, self.page_url(token, questionnaire)

    def close(self) -> None:
        with self._lock:
            _stop(self._httpd, self._thread)

    def __enter__(self) -> TabletServer:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


def _stop(httpd: ThreadingHTTPServer, thread: threading.Thread) -> None:
    """Shut a server down and free its port, even if its serving thread died or hangs."""
    if thread.is_alive():
        # shutdown() waits for serve_forever to notice; a hung loop never would.
        stopper = threading.Thread(target=httpd.shutdown, name="tablet-stop", daemon=True)
        stopper.start()
        stopper.join(timeout=STOP_WAIT_S)
    httpd.server_close()
    thread.join(timeout=STOP_WAIT_S)


def _token_text(token: str) -> str:
    """`token` if it can be one the database issued, else TokenError (before any lookup).

    Raises:
        TokenError: not 8..128 URL-safe characters (NUL, surrogates, anything odd).
    """
    if not TOKEN_FORM.fullmatch(token):
        raise TokenError("unknown token")
    return token


class _Server(ThreadingHTTPServer):
    daemon_threads = True

    def handle_error(self, request: Any, client_address: Any) -> None:
        """One line, not a traceback: a request that broke its handler thread only."""
        exc = sys.exc_info()[1]
        log.warning("tablet server: a request from %s failed: %r", client_address, exc)


class _Handler(BaseHTTPRequestHandler):
    app: TabletServer
    server_version = "pepper-app-tablet"

    # Errors in a request line too broken to name a version still get a status line.
    default_request_version = "HTTP/1.0"

    def parse_request(self) -> bool:
        """The standard parse, refusing HTTP/0.9 (a request line without a version)."""
        if not super().parse_request():
            return False
        if len(self.requestline.split()) < 3:
            self.close_connection = True
            self.send_error(HTTPStatus.BAD_REQUEST, "HTTP/0.9 is not supported")
            return False
        return True

    def log_message(self, format: str, *args: Any) -> None:
        """Quiet: the study runner prints what matters."""

    def _send(self, status: int, body: bytes, content_type: str) -> None:
        self.send_response(status)
        self.send_header("Content-Type", content_type)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store")
        self.end_headers()
        self.wfile.write(body)

    def _html(self, status: int, text: str) -> None:
        self._send(status, text.encode("utf-8"), "text/html; charset=utf-8")

    def _json(self, status: int, value: dict[str, Any]) -> None:
        self._send(status, json.dumps(value).encode("utf-8"), "application/json")

    def do_GET(self) -> None:
        url = urlsplit(self.path)
        path = url.path
        if path == "/health":
            self._json(HTTPStatus.OK, {"ok": True})
        elif path == "/thanks":
            self._html(HTTPStatus.OK, page_file("thanks.html"))
        elif path.startswith("/static/") and path[len("/static/") :] in STATIC_FILES:
            name = path[len("/static/") :]
            self._send(HTTPStatus.OK, page_file(name).encode("utf-8"), STATIC_FILES[name])
        elif path.startswith("/q/"):
            self._questionnaire(path[len("/q/") :], parse_qs(url.query).get("token", [""])[0])
        else:
            self._html(HTTPStatus.NOT_FOUND, render_error("no such page"))

    def _questionnaire(self, qid: str, token: str) -> None:
        try:
            record = self.app.db.token(_token_text(token))
        except TokenError:
            self._html(HTTPStatus.FORBIDDEN, render_error("this link is not valid"))
            return
        if record.questionnaire != qid or qid not in self.app.questionnaires:
            self._html(HTTPStatus.FORBIDDEN, render_error("this link is not valid"))
            return
        if record.closed:
            self._html(HTTPStatus.FORBIDDEN, render_error("this form is closed"))
            return
        if record.used:
            self._html(HTTPStatus.FORBIDDEN, render_error("this page was already answered"))
            return
        page = render_questionnaire(self.app.questionnaires[qid], token)
        # Recorded before the reply: a tablet that has read the page may be asked at once.
        self.app.page_loaded(token)
        self._html(HTTPStatus.OK, page)

    def _error(self, status: int, message: str) -> None:
        self._json(status, {"error": message if len(message) <= 300 else message[:297] + "..."})

    def _body(self) -> bytes | None:
        """The POST body, or None once an error was sent (no/odd length, too large, too slow)."""
        lengths = self.headers.get_all("Content-Length") or []
        if len(set(lengths)) > 1:
            self.close_connection = True
            self._error(HTTPStatus.BAD_REQUEST, "conflicting Content-Length headers")
            return None
        try:
            length = int(lengths[0])
        except (IndexError, ValueError):
            self.close_connection = True
            chunked = "chunked" in (self.headers.get("Transfer-Encoding") or "").lower()
            why = " (chunked bodies are not accepted)" if chunked else ""
            self._error(HTTPStatus.LENGTH_REQUIRED, f"Content-Length required{why}")
            return None
        if length < 0:
            self.close_connection = True
            self._error(HTTPStatus.BAD_REQUEST, "Content-Length must not be negative")
            return None
        try:
            if length > MAX_BODY:
                # Read (and drop) a moderately large body so the client sees the reply
                # rather than a reset; beyond DRAIN_LIMIT just close.
                if length <= DRAIN_LIMIT:
                    while length > 0:
                        chunk = self.rfile.read(min(length, 65536))
                        if not chunk:
                            break
                        length -= len(chunk)
                self.close_connection = True
                self._error(HTTPStatus.REQUEST_ENTITY_TOO_LARGE, "answer too large")
                return None
            raw = self.rfile.read(length)
        except TimeoutError:
            raw = b""
        if len(raw) < length:
            self.close_connection = True
            self._error(HTTPStatus.REQUEST_TIMEOUT, "the answer did not arrive complete")
            return None
        return raw

    def do_POST(self) -> None:
        if urlsplit(self.path).path != "/answer":
            self._json(HTTPStatus.NOT_FOUND, {"error": "no such endpoint"})
            return
        raw = self._body()
        if raw is None:
            return
        try:
            body = json.loads(raw.decode("utf-8"))
        except (UnicodeDecodeError, ValueError, RecursionError):
            # ValueError: also a number past the int digit limit; RecursionError: too deep.
            self._error(HTTPStatus.BAD_REQUEST, "the answer is not valid JSON")
            return
        token = body.get("token") if isinstance(body, dict) else None
        if not isinstance(token, str):
            self._error(HTTPStatus.BAD_REQUEST, "'token' must be a string")
            return
        try:
            record = self.app.db.token(_token_text(token))
        except TokenError as exc:
            self._error(HTTPStatus.FORBIDDEN, str(exc))
            return
        if record.closed:
            self._error(HTTPStatus.FORBIDDEN, "this form is closed")
            return
        q = self.app.questionnaires.get(record.questionnaire)
        if q is None:
            self._json(HTTPStatus.FORBIDDEN, {"error": "unknown questionnaire"})
            return
        try:
            values = parse_answers(q, body)
        except AnswerError as exc:
            self._error(HTTPStatus.BAD_REQUEST, str(exc))
            return
        try:
            stored = self.app.db.redeem(token, values, canonical_json(values))
        except TokenError as exc:
            self._error(HTTPStatus.FORBIDDEN, str(exc))
            return
        if stored and self.app.on_answer is not None:
            self.app.on_answer(record, values)
        self._json(HTTPStatus.OK, {"ok": True, "stored": stored})
