"""`study simulate`: the whole study on simulated participants, end to end.

Each participant gets a persona drawn from the study's seed and their index,
runs their condition's tree on the simulator (virtual clock) for the study's
turns and sessions, and answers the questionnaires from the model in
`pepper_app.study.simulated`. Every answer and session lands in the study's
database exactly as `study run` stores a real participant's, so export and
report cannot tell the difference (the participants table records the persona).

Parallelism: `jobs` worker processes (spawned, so no torch state is forked),
each loading the affect estimator once and running its share of participants;
they write to the one SQLite file (WAL; each write is a short transaction).
A participant already finished is skipped, so an interrupted simulation resumes.
"""

from __future__ import annotations

import multiprocessing
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from pepper_app.study.db import StudyDB
from pepper_app.study.design import Study, load_study
from pepper_app.study.simulated import (
    Experience,
    Traits,
    answer_items,
    latent_post,
    latent_pre,
)

FINISHED = "finished"


@dataclass(frozen=True)
class ParticipantResult:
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
        from pepper_app.config import AppConfig

        _ESTIMATOR = build_estimator(AppConfig().affect)
    return _ESTIMATOR


def simulate_participant(root: Path, index: int) -> ParticipantResult:
    """Run participant number `index` (0-based in the assignment) through the study."""
    from pepper_app.config import AppConfig
    from pepper_app.launch import NO_RECORD, LaunchOptions, run_session
    from pepper_app.store import SessionStore

    study = load_study(root)
    assigned = study.assignment[index]
    pid = assigned.participant
    condition = study.condition_of(pid)
    persona = persona_of(study, index)
    started = time.perf_counter()
    with StudyDB(study.db_path) as db:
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
                db=study.db_path,
            )
            summary = run_session(config, options, out=None, estimator=_estimator())
            with SessionStore(study.db_path) as store:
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
    StudyDB(study.db_path).close()
    indices = list(range(len(study.assignment)))
    results: dict[int, ParticipantResult] = {}
    if jobs <= 1:
        for i in indices:
            results[i] = simulate_participant(root, i)
            if on_done is not None:
                on_done(results[i])
    else:
        ctx = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(
            max_workers=jobs, mp_context=ctx, initializer=_worker_init
        ) as pool:
            futures = {pool.submit(simulate_participant, root, i): i for i in indices}
            for future, i in futures.items():
                results[i] = future.result()
                if on_done is not None:
                    on_done(results[i])
    return [results[i] for i in indices]
