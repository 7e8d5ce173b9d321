"""`study simulate`: the whole study on simulated participants, end to end.

Each participant gets a persona drawn from the study's seed and their index,
runs their condition's tree on the simulator (virtual clock) for the study's
turns and sessions, and answers the questionnaires from the model in
`pepper_app.study.answer_model`. Every answer and session lands in the study's
database exactly as `study run` stores a real participant's, so export and
report cannot tell the difference (the participants table records the persona).

Parallelism: `jobs` worker processes (spawned, so no torch state is forked),
each loading the affect estimator once and running its share of participants.
SQLite has one writer and a running session holds the write lock between its
turns, so each participant runs into their own file under `.simulate/`, which
this process then merges into the study's database in one transaction
(sessions renumbered) and deletes. A participant already finished in the study
database is skipped, and an unfinished one resumes from their own file, so an
interrupted simulation resumes.
"""

from __future__ import annotations

import multiprocessing
import sqlite3
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from pepper_app.study.answer_model import (
    Experience,
    Traits,
    answer_items,
    latent_post,
    latent_pre,
)
from pepper_app.study.db import StudyDB
from pepper_app.study.design import Study, load_study

FINISHED = "finished"
PARTS_DIR = ".simulate"
_SESSION_COLUMNS = (
    "robot_id, user_id, persona, tree, condition, seed, config_json, started_at, ended_at,"
    " status, summary_json"
)
_TURN_COLUMNS = (
    "idx, started_at, ended_at, topic, user_text, user_affect_json, robot_text,"
    " response_source, reward, listen_latency_s, respond_latency_s, extras_json"
)


@dataclass(frozen=True)
class ParticipantResult:
    """One simulated participant's run: who, in which condition, how much, how long."""

    participant: str
    condition: str
    persona: str
    sessions: int
    turns: int
    wall_s: float
    skipped: bool


def persona_of(study: Study, index: int) -> str:
    """The simulated persona of the `index`-th participant (stable for a seed)."""
    from sim.personas import PERSONAS

    rng = np.random.default_rng([study.seed, index, 0])
    names = sorted(PERSONAS)
    return names[int(rng.integers(len(names)))]


def sam_answers(study: Study, qid: str, report: dict[str, int] | None) -> dict[str, int | None]:
    """The SAM questionnaire's items from a session's self-report (None where absent)."""
    q = study.questionnaires[qid]
    out: dict[str, int | None] = {}
    for item in q.items:
        value = None if report is None or item.dimension is None else report.get(item.dimension)
        out[item.id] = value
    return out


_ESTIMATOR: Any = None


def _estimator() -> Any:
    global _ESTIMATOR
    if _ESTIMATOR is None:
        from pepper_app.affect.factory import build_estimator
        from pepper_app.session.app_config import AppConfig

        _ESTIMATOR = build_estimator(AppConfig().affect)
    return _ESTIMATOR


def part_path(root: Path, participant: str) -> Path:
    """Where a worker keeps one simulated participant's sessions and answers."""
    return root / PARTS_DIR / f"{participant}.sqlite"


def simulate_participant(root: Path, index: int) -> ParticipantResult:
    """Run participant number `index` (0-based in the assignment) through the study.

    The sessions go into their own database file (`part_path`), which `merge_part`
    then moves into the study's database.
    """
    from pepper_app.record.store import SessionStore
    from pepper_app.session.app_config import AppConfig
    from pepper_app.session.assembly import NO_RECORD, LaunchOptions, run_session

    study = load_study(root)
    assigned = study.assignment[index]
    pid = assigned.participant
    condition = study.condition_of(pid)
    persona = persona_of(study, index)
    started = time.perf_counter()
    db_path = part_path(root, pid)
    db_path.parent.mkdir(parents=True, exist_ok=True)
    with StudyDB(db_path) as db:
        db.enrol(pid, condition.name, persona)
        if db.status(pid) == FINISHED:
            return ParticipantResult(pid, condition.name, persona, 0, 0, 0.0, True)
        db.set_status(pid, "running")
        done = db.steps_done(pid)
        traits = Traits.draw(persona, np.random.default_rng([study.seed, index, 1]))
        answer_rng = np.random.default_rng([study.seed, index, 2])
        for qid in study.pre:
            answers = answer_items(
                study.questionnaires[qid], latent_pre(study.questionnaires[qid], traits), answer_rng
            )
            if f"pre:{qid}" not in done:
                db.add_answers(pid, 1, qid, dict(answers))
                db.mark_step(pid, f"pre:{qid}")
        experiences: list[Experience] = []
        turns = 0
        for k in range(1, study.sessions + 1):
            if f"session:{k}" in done:
                continue
            config = AppConfig().with_runtime(
                tree=condition.tree,
                turns=study.turns,
                seed=(study.seed * 1009 + index * 31 + k) % 2**31,
                user_id=pid,
            )
            config = replace(
                config,
                policy=replace(config.policy, kind="gpt" if study.policy == "gpt" else "rules"),
            )
            options = LaunchOptions(
                backend="sim",
                robot_overrides={
                    "persona": persona,
                    "seed": (study.seed * 7919 + index * 101 + k) % 2**31,
                    "person_id": pid,
                },
                record=NO_RECORD,
                db=db_path,
            )
            summary = run_session(config, options, out=None, estimator=_estimator())
            with SessionStore(db_path) as store:
                record = store.turns(summary.session_id)
            experiences.append(Experience.from_turns(record, summary.fallbacks))
            turns += summary.turns
            for qid in study.per_session:
                q = study.questionnaires[qid]
                if q.widget == "sam":
                    values = sam_answers(study, qid, summary.self_report)
                else:
                    values = dict(
                        answer_items(q, latent_post(q, traits, experiences[-1]), answer_rng)
                    )
                db.add_answers(pid, k, qid, values, session_id=summary.session_id)
            db.mark_step(pid, f"session:{k}")
        overall = Experience.mean(experiences)
        for qid in study.post:
            if f"post:{qid}" in done:
                continue
            q = study.questionnaires[qid]
            db.add_answers(
                pid,
                study.sessions,
                qid,
                dict(answer_items(q, latent_post(q, traits, overall), answer_rng)),
            )
            db.mark_step(pid, f"post:{qid}")
        db.set_status(pid, FINISHED)
    return ParticipantResult(
        pid, condition.name, persona, len(experiences), turns, time.perf_counter() - started, False
    )


def merge_part(part: Path, main: Path) -> None:
    """Move one participant's database `part` into the study's database `main`.

    Sessions, turns, events and study rows move in one transaction (session ids
    renumbered); then `part` is deleted.
    """
    StudyDB(main).close()
    conn = sqlite3.connect(str(main), isolation_level=None, timeout=60.0)
    try:
        conn.execute("ATTACH DATABASE ? AS part", (str(part),))
        conn.execute("BEGIN IMMEDIATE")
        try:
            ids: dict[int, int] = {}
            rows = conn.execute(f"SELECT id, {_SESSION_COLUMNS} FROM part.sessions ORDER BY id")
            for old, *values in rows.fetchall():
                cursor = conn.execute(
                    f"INSERT INTO sessions ({_SESSION_COLUMNS}) VALUES ({', '.join('?' * 11)})",
                    values,
                )
                ids[old] = int(cursor.lastrowid or 0)
                conn.execute(
                    f"INSERT INTO turns (session_id, {_TURN_COLUMNS}) SELECT ?, {_TURN_COLUMNS}"
                    " FROM part.turns WHERE session_id = ?",
                    (ids[old], old),
                )
                conn.execute(
                    "INSERT INTO events (session_id, t, kind, payload_json)"
                    " SELECT ?, t, kind, payload_json FROM part.events WHERE session_id = ?",
                    (ids[old], old),
                )
            conn.execute(
                "INSERT OR REPLACE INTO study_participants SELECT * FROM part.study_participants"
            )
            answers = conn.execute("SELECT * FROM part.study_answers").fetchall()
            conn.executemany(
                "INSERT OR REPLACE INTO study_answers VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
                [(*a[:6], None if a[6] is None else ids.get(a[6]), a[7]) for a in answers],
            )
            conn.execute("INSERT OR REPLACE INTO study_steps SELECT * FROM part.study_steps")
        except BaseException:
            conn.execute("ROLLBACK")
            raise
        conn.execute("COMMIT")
        conn.execute("DETACH DATABASE part")
    finally:
        conn.close()
    for suffix in ("", "-wal", "-shm"):
        Path(f"{part}{suffix}").unlink(missing_ok=True)


def _worker_init() -> None:
    import torch

    torch.set_num_threads(1)


def simulate_study(
    root: Path,
    *,
    jobs: int = 1,
    on_done: Callable[[ParticipantResult], None] | None = None,
) -> list[ParticipantResult]:
    """Simulate every participant of the study at `root`; results in assignment order."""
    study = load_study(root)
    with StudyDB(study.db_path) as db:
        finished = {p for p, _, _, status in db.participants() if status == FINISHED}
    results: dict[int, ParticipantResult] = {}
    todo: list[int] = []
    for i, a in enumerate(study.assignment):
        if a.participant in finished:
            cond = study.condition_of(a.participant).name
            results[i] = ParticipantResult(
                a.participant, cond, persona_of(study, i), 0, 0, 0.0, True
            )
            if on_done is not None:
                on_done(results[i])
        else:
            todo.append(i)

    def collect(i: int, result: ParticipantResult) -> None:
        merge_part(part_path(root, result.participant), study.db_path)
        results[i] = result
        if on_done is not None:
            on_done(result)

    if jobs <= 1:
        for i in todo:
            collect(i, simulate_participant(root, i))
    else:
        ctx = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(
            max_workers=jobs, mp_context=ctx, initializer=_worker_init
        ) as pool:
            futures = {pool.submit(simulate_participant, root, i): i for i in todo}
            for future, i in futures.items():
                collect(i, future.result())
    parts = root / PARTS_DIR
    if parts.is_dir() and not any(parts.iterdir()):
        parts.rmdir()
    return [results[i] for i in sorted(results)]
