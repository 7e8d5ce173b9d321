"""The report on a fixed data set: every figure of report.json against an independent
computation (scipy for t/df/p and U, hand formulas for Hedges' g and alpha), the
missing-answer counts, the export's columns, and a self-contained report.html."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from pepper_app.record.store import SessionStore, TurnRecord
from pepper_app.study.analysis import export_csv
from pepper_app.study.db import StudyDB
from pepper_app.study.design import load_study
from pepper_app.study.report import write_report
from pepper_app.study.scaffold import write_study

MEASURE_KEYS = {
    "measure",
    "mean_test",
    "mean_control",
    "n_test",
    "n_control",
    "t",
    "df",
    "p",
    "hedges_g",
    "g_ci",
    "mwu_u",
    "mwu_p",
    "alpha",
}
NARS_S = {
    "nars_s1": (4, 7, 8, 9, 10, 12),
    "nars_s2": (1, 2, 11, 13, 14),
    "nars_s3": (3, 5, 6),
}
NARS_REVERSED = {3, 5, 6}


def _hand_g(a: list[float], b: list[float]) -> tuple[float, float, float]:
    n1, n2 = len(a), len(b)
    m1, m2 = sum(a) / n1, sum(b) / n2
    v1 = sum((x - m1) ** 2 for x in a) / (n1 - 1)
    v2 = sum((x - m2) ** 2 for x in b) / (n2 - 1)
    sp = math.sqrt(((n1 - 1) * v1 + (n2 - 1) * v2) / (n1 + n2 - 2))
    g = (m1 - m2) / sp * (1 - 3 / (4 * (n1 + n2) - 9))
    se = math.sqrt((n1 + n2) / (n1 * n2) + g**2 / (2 * (n1 + n2)))
    return g, g - 1.959964 * se, g + 1.959964 * se


def _alpha_from_covariance(rows: np.ndarray) -> float:
    cov = np.cov(rows, rowvar=False, ddof=1)
    k = rows.shape[1]
    return float(k / (k - 1) * (1 - np.trace(cov) / cov.sum()))


@pytest.fixture(scope="module")
def fixed_study(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("fixed") / "study"
    study = write_study(root, participants=10, seed=3, turns=3, policy="rules")
    rng = np.random.default_rng(42)
    with StudyDB(study.db_path) as db:
        for n, a in enumerate(study.assignment):
            db.enrol(a.participant, a.condition, "fixed")
            shift = 1 if a.condition == "test" else 0
            nars = {f"nars_{i}": int(rng.integers(1, 6)) for i in range(1, 15)}
            if n == 0:
                nars["nars_9"] = None  # one missing answer
            db.add_answers(a.participant, 1, "nars", nars)
            ues = {
                item: int(np.clip(rng.integers(2, 5) + shift * (-1 if "_pu_" in item else 1), 1, 5))
                for item in study.questionnaires["ues_sf"].item_ids
            }
            db.add_answers(a.participant, 1, "ues_sf", ues)
            if n != 1:  # participant 2 never rated SAM
                sam = {"sam_valence": int(rng.integers(3, 8)) + shift, "sam_arousal": n % 9 + 1}
                db.add_answers(a.participant, 1, "sam", sam)
    with SessionStore(study.db_path) as store:
        for n, a in enumerate(study.assignment):
            sid = store.start_session(
                robot_id="pepper",
                user_id=a.participant,
                persona=None,
                tree="session" if a.condition == "test" else "baseline",
                condition=a.condition,
                seed=n,
                config_json="{}",
                started_at=0.0,
            )
            for t in range(3):
                store.add_turn(
                    sid,
                    TurnRecord(
                        index=t,
                        started_at=float(t),
                        ended_at=t + 0.5,
                        topic="music",
                        user_text="hello",
                        user_affect={"valence": 0.1 * n - 0.05 * t, "arousal": 0.2},
                        robot_text="hi",
                        response_source="rules",
                        reward=0.01 * n * (t + 1),
                        listen_latency_s=0.1,
                        respond_latency_s=0.1,
                    ),
                )
    return root


def _raw(root: Path) -> dict[str, dict[str, int | None]]:
    out: dict[str, dict[str, int | None]] = {}
    with StudyDB(root / "study.sqlite") as db:
        for a in db.answers():
            out.setdefault(a.participant, {})[a.item] = a.value
    return out


def test_report_figures_equal_independent_computations(fixed_study: Path, tmp_path: Path) -> None:
    study = load_study(fixed_study)
    report = write_report(study, tmp_path / "rep")
    on_disk = json.loads((tmp_path / "rep" / "report.json").read_text())
    assert on_disk == report
    measures = {m["measure"]: m for m in report["measures"]}
    for m in report["measures"]:
        assert set(m) >= MEASURE_KEYS
    raw = _raw(fixed_study)
    cond = {a.participant: a.condition for a in study.assignment}

    def scores(fn: object) -> tuple[list[float], list[float]]:
        test, control = [], []
        for pid in sorted(raw):
            value = fn(raw[pid])  # type: ignore[operator]
            if value is not None:
                (test if cond[pid] == "test" else control).append(value)
        return test, control

    def nars_sum(items: tuple[int, ...]) -> object:
        def f(ans: dict[str, int | None]) -> float | None:
            vals = [ans.get(f"nars_{i}") for i in items]
            if any(v is None for v in vals):
                return None
            return float(
                sum(6 - v if i in NARS_REVERSED else v for i, v in zip(items, vals, strict=True))  # type: ignore[operator]
            )

        return f

    def ues_mean(code: str) -> object:
        def f(ans: dict[str, int | None]) -> float:
            vals = [ans[f"ues_{code}_{k}"] for k in (1, 2, 3)]
            return sum(6 - v if code == "pu" else v for v in vals) / 3  # type: ignore[operator]

        return f

    cases = {k: nars_sum(v) for k, v in NARS_S.items()}
    cases.update({f"ues_{c}": ues_mean(c) for c in ("fa", "pu", "ae", "rw")})
    cases["sam_valence"] = lambda ans: ans.get("sam_valence")
    for measure, fn in cases.items():
        test, control = scores(fn)
        m = measures[measure]
        assert (m["n_test"], m["n_control"]) == (len(test), len(control)), measure
        assert m["mean_test"] == pytest.approx(np.mean(test))
        assert m["mean_control"] == pytest.approx(np.mean(control))
        welch = stats.ttest_ind(test, control, equal_var=False)
        assert m["t"] == pytest.approx(welch.statistic), measure
        assert m["df"] == pytest.approx(welch.df), measure
        assert m["p"] == pytest.approx(welch.pvalue), measure
        g, lo, hi = _hand_g(test, control)
        assert m["hedges_g"] == pytest.approx(g), measure
        assert m["g_ci"] == pytest.approx([lo, hi], abs=1e-5), measure
        u = stats.mannwhitneyu(test, control, alternative="two-sided")
        assert (m["mwu_u"], m["mwu_p"]) == (pytest.approx(u.statistic), pytest.approx(u.pvalue))
    # The NARS missing answer drops that participant from S1 only.
    assert measures["nars_s1"]["n_test"] + measures["nars_s1"]["n_control"] == 9
    assert measures["nars_s2"]["n_test"] + measures["nars_s2"]["n_control"] == 10
    # Alpha after reverse scoring, from the item covariance matrix.
    for code in ("fa", "pu"):
        rows = np.array(
            [
                [
                    6 - v if code == "pu" else v
                    for v in (raw[p][f"ues_{code}_{k}"] for k in (1, 2, 3))
                ]
                for p in sorted(raw)
            ],
            dtype=float,
        )
        assert measures[f"ues_{code}"]["alpha"] == pytest.approx(_alpha_from_covariance(rows))
    s3 = np.array([[6 - raw[p][f"nars_{i}"] for i in (3, 5, 6)] for p in sorted(raw)], dtype=float)  # type: ignore[operator]
    assert measures["nars_s3"]["alpha"] == pytest.approx(_alpha_from_covariance(s3))
    assert measures["sam_valence"]["alpha"] is None
    # In-session measures: one mean per participant over their turns.
    mv_test = [
        np.mean([0.1 * n - 0.05 * t for t in range(3)])
        for n, a in enumerate(study.assignment)
        if a.condition == "test"
    ]
    assert measures["mean_valence"]["mean_test"] == pytest.approx(np.mean(mv_test))
    assert [m["measure"] for m in report["randomisation_check"]] == [
        "nars_s1",
        "nars_s2",
        "nars_s3",
    ]
    assert report["missing"]["nars"]["nars_9"] == 1
    assert report["missing"]["sam"] == {"sam_valence": 1, "sam_arousal": 1}
    assert report["missing"]["ues_sf"] == dict.fromkeys(study.questionnaires["ues_sf"].item_ids, 0)


def test_report_html_is_self_contained_with_embedded_plots(
    fixed_study: Path, tmp_path: Path
) -> None:
    study = load_study(fixed_study)
    report = write_report(study, tmp_path / "rep")
    page = (tmp_path / "rep" / "report.html").read_text()
    assert "valence_over_turns.png" in report["plots"]
    for name in report["plots"]:
        assert (tmp_path / "rep" / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert page.count("data:image/png;base64,") == len(report["plots"])
    assert "http://" not in page and "https://" not in page and "src='/" not in page


def test_export_has_one_raw_row_per_answer(fixed_study: Path, tmp_path: Path) -> None:
    study = load_study(fixed_study)
    path = tmp_path / "answers.csv"
    rows = export_csv(study, path)
    with path.open() as fh:
        reader = csv.reader(fh)
        header = next(reader)
        body = list(reader)
    assert header == ["participant", "condition", "session", "questionnaire", "item", "value"]
    assert len(body) == rows == 10 * 14 + 10 * 12 + 9 * 2
    raw = _raw(fixed_study)
    for participant, condition, session, qid, item, value in body:
        assert condition == study.condition_of(participant).name
        assert session == "1" and qid in ("nars", "ues_sf", "sam")
        expected = raw[participant][item]
        assert value == ("" if expected is None else str(expected))
    first = [r[4] for r in body if r[0] == "P01" and r[3] == "nars"]
    assert first == [f"nars_{i}" for i in range(1, 15)]
