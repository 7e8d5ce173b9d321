"""From the study database to one score per participant and measure, and the tests.

Scores: a questionnaire's subscale score (data file: sum or mean, after
reverse scoring; missing if any of its items is) per participant, averaged over
sessions when it is given more than once. In-session measures per
participant: `mean_valence` (the fused valence of every turn of their
sessions, averaged) and `mean_reward` (the turns' rewards, averaged). Between-
group tests then use one value per participant (`pepper_app.study.stats`).

Cronbach's alpha per subscale (of 2 items or more) uses every complete
(participant, session) answer set, reverse-scored. Missing answers per item
count, for every enrolled participant, each expected answer that is absent or
empty.
"""

from __future__ import annotations

import csv
import os
from collections import defaultdict
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pepper_app.core.errors import DataError
from pepper_app.record.store import SessionStore
from pepper_app.study.db import Answer, StudyDB
from pepper_app.study.design import CONTROL, TEST, Study
from pepper_app.study.questionnaires import cronbach_alpha
from pepper_app.study.stats import Comparison, compare

EXPORT_COLUMNS = ("participant", "condition", "session", "questionnaire", "item", "value")
IN_SESSION = ("mean_valence", "mean_reward")


@dataclass(frozen=True)
class StudyData:
    """Everything the report needs, read once from the database."""

    study: Study
    answers: list[Answer]
    participants: dict[str, str]
    scores: dict[str, dict[str, float]]
    valence_by_turn: dict[str, list[list[float]]]
    alphas: dict[str, float | None]
    missing: dict[str, dict[str, int]]


def export_csv(study: Study, path: Path) -> int:
    """Write every answer (raw) as `EXPORT_COLUMNS`; returns the row count.

    The file is written beside `path` and renamed over it.
    """
    with StudyDB(study.db_path) as db:
        answers = db.answers()
    order = {
        (q.id, item): (n, k)
        for n, q in enumerate(study.used_questionnaires)
        for k, item in enumerate(q.item_ids)
    }
    answers.sort(
        key=lambda a: (
            a.participant,
            a.session,
            *order.get((a.questionnaire, a.item), (99, 0)),
            a.item,
        )
    )
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    try:
        with tmp.open("w", newline="", encoding="utf-8") as fh:
            writer = csv.writer(fh)
            writer.writerow(EXPORT_COLUMNS)
            for a in answers:
                value = "" if a.value is None else a.value
                writer.writerow(
                    [a.participant, a.condition, a.session, a.questionnaire, a.item, value]
                )
        tmp.replace(path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise DataError(f"cannot write {path}: {exc}") from exc
    return len(answers)


def _expected(study: Study) -> list[tuple[int, str]]:
    """(session, questionnaire) pairs every participant should answer."""
    pairs = [(1, q) for q in study.pre]
    pairs += [(k, q) for k in range(1, study.sessions + 1) for q in study.per_session]
    pairs += [(study.sessions, q) for q in study.post]
    return pairs


def load_data(study: Study) -> StudyData:
    """Read answers and sessions and compute per-participant scores, alphas, missing."""
    if not study.db_path.is_file():
        raise DataError(
            f"{study.db_path}: no answers yet (run `pepper-app study run` or `study simulate`)"
        )
    with StudyDB(study.db_path) as db:
        answers = db.answers()
        enrolled = {p: c for p, c, _, _ in db.participants()}
        sessions_of = {p: db.session_ids(p) for p in enrolled}
    scores: dict[str, dict[str, list[float]]] = defaultdict(lambda: defaultdict(list))
    alphas, missing = _questionnaire_scores(study, answers, enrolled, scores)
    valence_by_turn = _session_measures(study, sessions_of, scores)
    flat = {pid: {m: float(np.mean(v)) for m, v in per.items() if v} for pid, per in scores.items()}
    return StudyData(study, answers, enrolled, flat, valence_by_turn, alphas, missing)


def _questionnaire_scores(
    study: Study,
    answers: Sequence[Answer],
    enrolled: Mapping[str, str],
    scores: dict[str, dict[str, list[float]]],
) -> tuple[dict[str, float | None], dict[str, dict[str, int]]]:
    """Add each participant's subscale scores to `scores`; (alphas, missing counts)."""
    by_set: dict[tuple[str, int, str], dict[str, int | None]] = defaultdict(dict)
    for a in answers:
        by_set[(a.participant, a.session, a.questionnaire)][a.item] = a.value
    alpha_rows: dict[str, list[list[float]]] = defaultdict(list)
    missing: dict[str, dict[str, int]] = {}
    for session, qid in _expected(study):
        q = study.questionnaires[qid]
        counts = missing.setdefault(qid, dict.fromkeys(q.item_ids, 0))
        for pid in enrolled:
            values = by_set.get((pid, session, qid), {})
            for item in q.item_ids:
                if values.get(item) is None:
                    counts[item] += 1
            for sub_id, score in q.subscale_scores(values).items():
                if score is not None:
                    scores[pid][sub_id].append(score)
            for sub in q.subscales:
                vals = [values.get(i) for i in sub.items]
                if len(sub.items) >= 2 and all(v is not None for v in vals):
                    alpha_rows[sub.id].append(
                        [float(q.scored(i, int(v))) for i, v in zip(sub.items, vals, strict=True)]  # type: ignore[arg-type]
                    )
    alphas: dict[str, float | None] = {}
    for q in study.used_questionnaires:
        for sub in q.subscales:
            alphas[sub.id] = cronbach_alpha(alpha_rows[sub.id]) if len(sub.items) >= 2 else None
    return alphas, missing


def _session_measures(
    study: Study,
    sessions_of: Mapping[str, Sequence[int]],
    scores: dict[str, dict[str, list[float]]],
) -> dict[str, list[list[float]]]:
    """Add mean valence and reward per participant to `scores`; valences by turn index."""
    valence_by_turn: dict[str, list[list[float]]] = {}
    with SessionStore(study.db_path, readonly=True) as store:
        for pid, ids in sessions_of.items():
            valences: list[float] = []
            rewards: list[float] = []
            per_turn: list[list[float]] = []
            for sid in ids:
                for t in store.turns(sid):
                    if t.user_affect is not None and "valence" in t.user_affect:
                        v = float(t.user_affect["valence"])  # type: ignore[arg-type]
                        valences.append(v)
                        while len(per_turn) <= t.index:
                            per_turn.append([])
                        per_turn[t.index].append(v)
                    if t.reward is not None:
                        rewards.append(t.reward)
            if valences:
                scores[pid]["mean_valence"].append(float(np.mean(valences)))
            if rewards:
                scores[pid]["mean_reward"].append(float(np.mean(rewards)))
            valence_by_turn[pid] = per_turn
    return valence_by_turn


def measure_ids(study: Study) -> list[str]:
    """Measures in report order: pre subscales, post, per-session, in-session."""
    out: list[str] = []
    for qid in (*study.pre, *study.post, *study.per_session):
        for sub in study.questionnaires[qid].subscales:
            if sub.id not in out:
                out.append(sub.id)
    return [*out, *IN_SESSION]


def comparisons(data: StudyData) -> list[Comparison]:
    """One `Comparison` per measure, test vs control."""
    out = []
    for m in measure_ids(data.study):
        groups: dict[str, list[float]] = {TEST: [], CONTROL: []}
        for pid, cond in sorted(data.participants.items()):
            value = data.scores.get(pid, {}).get(m)
            if value is not None and cond in groups:
                groups[cond].append(value)
        out.append(compare(m, groups[TEST], groups[CONTROL], data.alphas.get(m)))
    return out
