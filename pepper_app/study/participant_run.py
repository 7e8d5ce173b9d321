"""`study run`: one participant through the study on the robot (or the simulator).

Steps, each a tree run by the ordinary runtime with the study's tablet forms
injected (`Services.forms`): `trees/study_pre.xml` (the pre questionnaires),
then each session in the participant's condition (its SelfReport shows the SAM
form), then `trees/study_post.xml` (the post questionnaires and the farewell).
A step is marked done in the database when its tree finishes; answers are
stored as they arrive. So an interrupted run keeps what was answered, and the
next `study run` of that participant starts at the first step not done. A
finished participant is refused unless `again` (which forgets their earlier
answers and steps; their earlier sessions stay in the sessions table).

The tablet server binds `[tablet] host`/`port` of study.toml (default
127.0.0.1 and a free port); `[tablet] public_host` is the address put in the
URLs the tablet opens (the laptop's address on the robot's network).

On the simulator nobody can tap the tablet, so a simulated participant fills
each questionnaire form the way the page would: it fetches the page (must be
200 and HTML) and POSTs the page's JSON, with answers from
`pepper_app.study.answer_model`; SAM comes from the simulated person's own
rating, which the simulator reports on any tablet URL naming "sam".
"""

from __future__ import annotations

import json
import tomllib
import urllib.request
from collections.abc import Callable, Collection
from dataclasses import replace
from typing import Any, TextIO
from urllib.parse import unquote

import numpy as np

from behaviours.tablet_forms import Form
from pepper_app.core.errors import DataError, UsageError
from pepper_app.core.tables import loads_toml
from pepper_app.study.answer_model import Experience, Traits, answer_items, latent_post, latent_pre
from pepper_app.study.db import StudyDB
from pepper_app.study.design import STUDY_FILE, Study
from pepper_app.study.forms import ServerWatch, StudyForms, TabletSettings
from pepper_app.study.simulated_study import FINISHED, persona_of, sam_answers
from pepper_app.study.tablet_server import TabletServer

PRE_TREE, POST_TREE = "study_pre", "study_post"


def tablet_settings(study: Study) -> TabletSettings:
    """The `[tablet]` table of study.toml (defaults when absent).

    Raises:
        DataError: a value of the wrong type, a port out of range, or a wait that
            is not a positive number of seconds.
    """
    try:
        data = loads_toml((study.root / STUDY_FILE).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise DataError(f"{study.root / STUDY_FILE}: cannot read ({exc})") from exc
    table = data.get("tablet", {})
    where = f"{study.root / STUDY_FILE} [tablet]"
    if not isinstance(table, dict):
        raise DataError(f"{where}: expected a table")
    defaults = TabletSettings()
    host, port = table.get("host", defaults.host), table.get("port", defaults.port)
    public = table.get("public_host")
    if not isinstance(host, str) or (public is not None and not isinstance(public, str)):
        raise DataError(f"{where}: host and public_host must be text")
    if isinstance(port, bool) or not isinstance(port, int) or not 0 <= port < 65536:
        raise DataError(f"{where}: 'port' = {port!r}: expected 0..65535 (0 = a free port)")
    waits: dict[str, float] = {}
    for key in WAIT_KEYS:
        value = table.get(key, getattr(defaults, key))
        if (
            isinstance(value, bool)
            or not isinstance(value, int | float)
            or not 0 < value < float("inf")
        ):
            raise DataError(f"{where}: '{key}' = {value!r}: expected a positive number of seconds")
        waits[key] = float(value)
    return TabletSettings(host, port, public, **waits)


WAIT_KEYS = (
    "outage_wait_s",
    "reshow_s",
    "health_interval_s",
    "health_timeout_s",
    "load_timeout_s",
)
"""The `[tablet]` waits of study.toml (`TabletSettings`)."""


def post_form(url: str, answers: dict[str, int | None]) -> int:
    """What the page does: GET it (200, HTML), then POST its JSON; returns the status."""
    with urllib.request.urlopen(url, timeout=10) as resp:
        ctype = resp.headers.get("Content-Type", "")
        if resp.status != 200 or not ctype.startswith("text/html"):
            raise DataError(f"{url}: expected an HTML page, got {resp.status} {ctype}")
    token = url.split("token=", 1)[1]
    base = url.split("/q/", 1)[0]
    body = json.dumps({"token": unquote(token), "answers": answers}).encode()
    req = urllib.request.Request(
        f"{base}/answer", data=body, headers={"Content-Type": "application/json"}, method="POST"
    )
    with urllib.request.urlopen(req, timeout=10) as resp:
        return int(resp.status)


def _lived_experiences(
    study: Study, db: StudyDB, participant: str, tree: str, done: Collection[str]
) -> list[Experience]:
    """What a resumed participant already lived through in their sessions, from the record."""
    from pepper_app.record.store import SessionStore

    experiences: list[Experience] = []
    if not any(step.startswith("session:") for step in done):
        return experiences
    with SessionStore(study.db_path, readonly=True) as store:
        for sid in db.session_ids(participant):
            row = store.get_session(sid)
            if row.tree == tree and row.turns:
                fallbacks = int(row.summary.get("fallbacks", 0))
                experiences.append(Experience.from_turns(store.turns(sid), fallbacks))
    return experiences


def _store_self_report(
    study: Study, db: StudyDB, participant: str, session: int, summary: Any
) -> None:
    """The session's SAM ratings (its self-report), for each SAM form not answered already."""
    stored = {(a.session, a.questionnaire) for a in db.answers() if a.participant == participant}
    for qid in study.per_session:
        if (session, qid) not in stored and study.questionnaires[qid].widget == "sam":
            values = sam_answers(study, qid, summary.self_report)
            db.add_answers(participant, session, qid, values, summary.session_id)


def _session_config(
    study: Study, config: Any, tree: str, session: int, index: int, participant: str
) -> Any:
    """`config` (default the built-in one) with the study's tree, turns, seed, user and policy."""
    from pepper_app.session.app_config import AppConfig

    base = config if config is not None else AppConfig()
    session_config = base.with_runtime(
        tree=tree,
        turns=study.turns,
        seed=(study.seed * 1009 + index * 31 + session) % 2**31,
        user_id=participant,
    )
    return replace(
        session_config,
        policy=replace(session_config.policy, kind="gpt" if study.policy == "gpt" else "rules"),
    )


def _reporter(out: TextIO | None, participant: str) -> Callable[[str], None]:
    """A line writer to `out` naming the participant (silent without `out`)."""

    def report(line: str) -> None:
        if out is not None:
            out.write(f"{participant}: {line}\n")
            out.flush()

    return report


def run_participant(
    study: Study,
    participant: str,
    *,
    again: bool = False,
    backend: str = "sim",
    robot_overrides: dict[str, Any] | None = None,
    host: str | None = None,
    port: int | None = None,
    out: TextIO | None = None,
    config: Any = None,
) -> dict[str, Any]:
    """Run `participant` from the first step not done; returns a summary dict.

    `config` (an `AppConfig`, default the built-in one) supplies everything but the
    tree, turns, seed, participant id and policy kind, which come from the study.

    Raises:
        UsageError: unknown participant, or finished without `again`.
    """
    from pepper_app.record.store import SessionStore
    from pepper_app.session.assembly import NO_RECORD, LaunchOptions, run_session

    condition = study.condition_of(participant)
    index = next(i for i, a in enumerate(study.assignment) if a.participant == participant)
    settings = tablet_settings(study)
    simulated = backend == "sim"
    persona = persona_of(study, index) if simulated else None
    exit_code = 0
    with StudyDB(study.db_path) as db:
        db.enrol(participant, condition.name, persona)
        if db.status(participant) == FINISHED:
            if not again:
                raise UsageError(
                    f"participant {participant} already finished the study "
                    "(pass --again to run them again; their earlier answers are then replaced)"
                )
            db.reset(participant)
        db.set_status(participant, "running")
        # Forms a cut-off run left open are closed: an answer to one now is refused.
        db.close_open_tokens(participant)
        done = db.steps_done(participant)
        traits = Traits.draw(persona or "", np.random.default_rng([study.seed, index, 1]))
        rng = np.random.default_rng([study.seed, index, 2])
        experiences = _lived_experiences(study, db, participant, condition.tree, done)

        def fill(form: Form, local_url: str) -> None:
            q = study.questionnaires[form.questionnaire]
            if q.widget == "sam":
                return  # the simulator's person rates SAM itself
            if form.questionnaire in study.pre:
                latent = latent_pre(q, traits)
            else:
                latent = latent_post(q, traits, Experience.mean(experiences))
            post_form(local_url, dict(answer_items(q, latent, rng)))

        missing: list[dict[str, Any]] = []

        report = _reporter(out, participant)

        with (
            TabletServer(
                db,
                study.questionnaires,
                host=host or settings.host,
                port=settings.port if port is None else port,
            ) as server,
            ServerWatch(
                server,
                interval_s=settings.health_interval_s,
                timeout_s=settings.health_timeout_s,
                report=report,
            ) as watch,
        ):

            def step(tree: str, session: int) -> Any:
                forms = StudyForms(
                    server,
                    participant,
                    session,
                    settings.public_host,
                    fill if simulated else None,
                    settings=settings,
                    watch=watch,
                    track_loads=not simulated,
                )
                session_config = _session_config(study, config, tree, session, index, participant)
                overrides = dict(robot_overrides or {})
                if simulated:
                    overrides.update(
                        persona=persona,
                        seed=(study.seed * 7919 + index * 101 + session) % 2**31,
                        person_id=participant,
                    )
                options = LaunchOptions(
                    backend=backend, robot_overrides=overrides, record=NO_RECORD, db=study.db_path
                )

                def inject(runtime: Any) -> None:
                    runtime.services.forms = forms
                    db.use_store(runtime.store)

                try:
                    return run_session(session_config, options, out=out, prepare=inject)
                finally:
                    db.use_store(None)
                    for qid, why in forms.missing:
                        missing.append({"session": session, "questionnaire": qid, "reason": why})
                        report(f"{qid} (session {session}) recorded as missing: {why}")

            plan = [("pre", PRE_TREE, 1)]
            plan += [(f"session:{k}", condition.tree, k) for k in range(1, study.sessions + 1)]
            plan.append(("post", POST_TREE, study.sessions))
            for name, tree, k in plan:
                if name in done:
                    continue
                summary = step(tree, k)
                if summary.exit_code != 0:
                    exit_code = summary.exit_code
                    break
                if name.startswith("session:"):
                    with SessionStore(study.db_path, readonly=True) as store:
                        turns = store.turns(summary.session_id)
                    experiences.append(Experience.from_turns(turns, summary.fallbacks))
                    _store_self_report(study, db, participant, k, summary)
                db.mark_step(participant, name)
        status = FINISHED if exit_code == 0 else "interrupted"
        db.set_status(participant, status)
        answers = sum(1 for a in db.answers() if a.participant == participant)
    return {
        "participant": participant,
        "condition": condition.name,
        "status": status,
        "answers": answers,
        "exit_code": exit_code,
        "missing": missing,
        "server_restarts": server.restarts,
    }
