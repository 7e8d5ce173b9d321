"""The study's `TabletForms`: forms on the tablet server, and the watch that keeps it up.

`ServerWatch` asks the tablet server's `/health` over HTTP every
`health_interval_s` (wall clock, from its own thread, `health_timeout_s` per
try). A try that fails (connection refused: the serving thread died and the
port closed; no answer in time: the port stopped answering) marks the server
down and restarts it on the same host and port (`TabletServer.restart`); the
next try that answers marks it up. Each loss, restart and return is reported
as one line (`report`) and kept in `history`. Leaves never block on it: they
read `fault`.

`StudyForms` is what the Questionnaire and SelfReport leaves see: it opens
one-time tokens, says whether one was answered, and `health` combines the
watch's verdict ("server") with the page-load check ("page": the tablet was
told to show the page but the server has not served it within
`load_timeout_s`, the tablet's onPageFinished never came, as seen from the
server; only where a tablet really fetches pages, `track_loads`). `close`
closes a token the leaf stopped waiting for (a later POST gets 403) and, with a
reason, records the form as missing (`missing`).

Thread-safety: `StudyForms` methods run on the tick thread; the watch runs on
its own thread and publishes `fault` under a lock.
"""

from __future__ import annotations

import json
import logging
import threading
import time
import urllib.error
import urllib.request
from collections.abc import Callable
from dataclasses import dataclass
from types import TracebackType
from typing import Any

from behaviours.tablet_forms import Form, FormFault
from pepper_app.core.errors import DataError
from pepper_app.study.tablet_server import TabletServer

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class TabletSettings:
    """Where the study's tablet server listens, and how tablet faults are waited out.

    `port` 0 picks a free port; `public_host` None gives the tablet `host`.
    `outage_wait_s` (session clock): how long a form may stay unanswerable
    before it is recorded as missing; `reshow_s`: how often a page the tablet
    cannot load is shown again; `health_interval_s` / `health_timeout_s` (wall
    clock): the server watch; `load_timeout_s` (wall clock): how long after
    showing a page the server must have served it.
    """

    host: str = "127.0.0.1"
    port: int = 0
    public_host: str | None = None
    outage_wait_s: float = 60.0
    reshow_s: float = 5.0
    health_interval_s: float = 1.0
    health_timeout_s: float = 2.0
    load_timeout_s: float = 10.0


class ServerWatch:
    """Keeps a `TabletServer` answering (module doc); a context manager that starts it.

    Args:
        server: the server to watch and restart.
        interval_s: seconds between health checks.
        timeout_s: seconds one health check may take.
        report: called with one line per loss, restart and return (any thread).
    """

    def __init__(
        self,
        server: TabletServer,
        *,
        interval_s: float = 1.0,
        timeout_s: float = 2.0,
        report: Callable[[str], None] | None = None,
    ) -> None:
        self.server = server
        self.interval_s = interval_s
        self.timeout_s = timeout_s
        self.report = report
        self.history: list[tuple[float, str, str]] = []
        """(time.monotonic(), "lost" | "restarted" | "restart failed" | "back", detail)."""
        self._fault: str | None = None
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    @property
    def fault(self) -> str | None:
        """Why the server is down now (None while it answers)."""
        with self._lock:
            return self._fault

    def check(self) -> str | None:
        """One health check now: None if `/health` answered 200, else what went wrong."""
        host, port = self.server.address
        host = "127.0.0.1" if host in ("", "0.0.0.0") else host
        url = f"http://{host}:{port}/health"
        try:
            with urllib.request.urlopen(url, timeout=self.timeout_s) as resp:
                if resp.status == 200 and json.loads(resp.read()).get("ok") is True:
                    return None
                return f"the tablet server answered {resp.status}"
        except (urllib.error.URLError, OSError, ValueError) as exc:
            reason = getattr(exc, "reason", exc)
            return f"the tablet server is not answering ({reason})"

    def _event(self, phase: str, detail: str) -> None:
        self.history.append((time.monotonic(), phase, detail))
        if self.report is not None:
            self.report(f"tablet server {phase}: {detail}" if detail else f"tablet server {phase}")

    def poll(self) -> None:
        """One round: check, and on a failure mark down and restart (the thread's body)."""
        problem = self.check()
        with self._lock:
            was = self._fault
            self._fault = problem
        if problem is None:
            if was is not None:
                self._event("back", f"answering on port {self.server.port}")
            return
        if was is None:
            self._event("lost", problem)
        try:
            self.server.restart()
        except OSError as exc:
            self._event("restart failed", f"port {self.server.port}: {exc}")
            return
        self._event("restarted", f"port {self.server.port}")

    def _run(self) -> None:
        while not self._stop.wait(self.interval_s):
            self.poll()

    def start(self) -> ServerWatch:
        if self._thread is None:
            self._stop.clear()
            self._thread = threading.Thread(target=self._run, name="tablet-watch", daemon=True)
            self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=self.interval_s + self.timeout_s + 5.0)
            self._thread = None

    def __enter__(self) -> ServerWatch:
        return self.start()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.stop()


class StudyForms:
    """`TabletForms` for one participant and session, backed by the tablet server.

    Args:
        server: the study's tablet server.
        participant: whose forms these are.
        session: which of their sessions.
        public_host: the host the tablet is given in URLs (None: the bound one).
        fill: called with each opened form and its local URL (the simulated participant;
            one that cannot reach the server leaves the form unanswered).
        settings: the `[tablet]` waits.
        watch: the server's watch (None: the server is taken to be up).
        track_loads: whether the tablet really fetches pages (the page-load check).
    """

    def __init__(
        self,
        server: TabletServer,
        participant: str,
        session: int,
        public_host: str | None = None,
        fill: Any = None,
        *,
        settings: TabletSettings | None = None,
        watch: ServerWatch | None = None,
        track_loads: bool = False,
    ) -> None:
        self.server = server
        self.participant = participant
        self.session = session
        self.public_host = public_host
        self.fill = fill
        self.settings = settings or TabletSettings()
        self.outage_wait_s = self.settings.outage_wait_s
        self.reshow_s = self.settings.reshow_s
        self.watch = watch
        self.track_loads = track_loads
        self.missing: list[tuple[str, str]] = []
        """(questionnaire, reason) of each form recorded as missing."""
        self._shown: dict[str, float] = {}

    def open(self, questionnaire: str) -> Form:
        token = self.server.db.issue_token(self.participant, self.session, questionnaire)
        url = self.server.page_url(token, questionnaire, self.public_host)
        form = Form(questionnaire, url, token)
        if self.fill is not None:
            try:
                self.fill(form, self.server.page_url(token, questionnaire))
            except (OSError, DataError) as exc:
                # The simulated participant could not reach the page: the form stays
                # open, and the leaf waits for it like any unanswered form.
                log.warning("simulated answer to %s not delivered: %s", questionnaire, exc)
        return form

    def answers(self, form: Form) -> dict[str, int | None] | None:
        record = self.server.db.token(form.ticket)
        if not record.used or record.answer_json is None:
            return None
        values: dict[str, int | None] = json.loads(record.answer_json)
        return values

    def shown(self, form: Form) -> None:
        self._shown[form.ticket] = time.monotonic()

    def health(self, form: Form) -> FormFault | None:
        down = None if self.watch is None else self.watch.fault
        if down is not None:
            return FormFault("server", down)
        shown = self._shown.get(form.ticket)
        if not self.track_loads or shown is None:
            return None
        loaded = self.server.loaded_at(form.ticket)
        if (loaded is None or loaded < shown) and time.monotonic() - shown > (
            self.settings.load_timeout_s
        ):
            return FormFault("page", "the tablet did not load the page")
        return None

    def close(self, form: Form, missing: str | None = None) -> None:
        self._shown.pop(form.ticket, None)
        self.server.db.close_token(form.ticket)
        if missing is not None:
            self.missing.append((form.questionnaire, missing))
