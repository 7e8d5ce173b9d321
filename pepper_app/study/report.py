"""`study report`: report.json, PNG plots, and a self-contained report.html.

`report.json` is `{"study", "conditions", "n_participants", "measures",
"randomisation_check", "missing", "plots"}`; each measure has the keys
`measure, mean_test, mean_control, n_test, n_control, t, df, p, hedges_g,
g_ci, mwu_u, mwu_p, alpha` (plus `sd_test`, `sd_control`); a figure that does
not exist is null. `randomisation_check` repeats the measures of the
questionnaires given before the first session (NARS): groups formed at random
should not differ there. The HTML embeds the plots as base64 PNGs and uses no
external resource, so it opens offline.
"""

from __future__ import annotations

import base64
import html
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from pepper_app.study.analysis import IN_SESSION, StudyData, comparisons, load_data
from pepper_app.study.design import CONTROL, TEST, Study
from pepper_app.study.stats import Comparison, mean_ci

COLOURS = {TEST: "#d95f02", CONTROL: "#1b9e77"}


def _clean(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_clean(v) for v in value]
    return value


def _group_values(data: StudyData, measure: str) -> dict[str, list[float]]:
    groups: dict[str, list[float]] = {TEST: [], CONTROL: []}
    for pid, cond in sorted(data.participants.items()):
        value = data.scores.get(pid, {}).get(measure)
        if value is not None and cond in groups:
            groups[cond].append(value)
    return groups


def _box_plot(data: StudyData, measure: str, title: str, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups = _group_values(data, measure)
    fig, ax = plt.subplots(figsize=(4.0, 3.2), dpi=100)
    names = [TEST, CONTROL]
    present = [groups[n] if groups[n] else [math.nan] for n in names]
    ax.boxplot(present, tick_labels=names, widths=0.5, showfliers=False)
    rng = np.random.default_rng(0)
    for i, name in enumerate(names, 1):
        ys = groups[name]
        xs = i + rng.uniform(-0.12, 0.12, size=len(ys))
        ax.scatter(xs, ys, s=18, color=COLOURS[name], alpha=0.8, zorder=3)
    ax.set_title(title, fontsize=9)
    ax.set_ylabel(measure)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def _valence_plot(data: StudyData, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.0, 3.4), dpi=100)
    for cond in (TEST, CONTROL):
        per_turn: list[list[float]] = []
        for pid, c in data.participants.items():
            if c != cond:
                continue
            for idx, values in enumerate(data.valence_by_turn.get(pid, [])):
                while len(per_turn) <= idx:
                    per_turn.append([])
                if values:
                    per_turn[idx].append(float(np.mean(values)))
        points = [(i, mean_ci(v)) for i, v in enumerate(per_turn) if v]
        if not points:
            continue
        xs = [i + 1 for i, _ in points]
        ms = [ci[0] for _, ci in points if ci]
        lo = [ci[1] for _, ci in points if ci]
        hi = [ci[2] for _, ci in points if ci]
        ax.plot(xs, ms, marker="o", color=COLOURS[cond], label=cond)
        ax.fill_between(xs, lo, hi, color=COLOURS[cond], alpha=0.2)
    ax.axhline(0.0, color="grey", lw=0.5)
    ax.set_xlabel("turn")
    ax.set_ylabel("mean fused valence (95% CI)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def _fmt(x: Any, digits: int = 3) -> str:
    if x is None:
        return "–"
    if isinstance(x, float):
        return f"{x:.{digits}f}"
    if isinstance(x, list | tuple):
        return "[" + ", ".join(_fmt(v, digits) for v in x) + "]"
    return html.escape(str(x))


def _title(study: Study, measure: str) -> str:
    for q in study.used_questionnaires:
        for s in q.subscales:
            if s.id == measure:
                return s.name
    return {"mean_valence": "Mean fused valence", "mean_reward": "Mean reward"}.get(
        measure, measure
    )


def write_report(study: Study, out: Path) -> dict[str, Any]:
    """Write report.json, report.html and the PNG plots into `out`; returns the JSON."""
    data = load_data(study)
    results = comparisons(data)
    out.mkdir(parents=True, exist_ok=True)
    plots: list[str] = []
    for c in results:
        name = f"box_{c.measure}.png"
        _box_plot(data, c.measure, _title(study, c.measure), out / name)
        plots.append(name)
    _valence_plot(data, out / "valence_over_turns.png")
    plots.append("valence_over_turns.png")
    pre_measures = {s.id for q in study.pre for s in study.questionnaires[q].subscales}
    counts = {
        cond: sum(1 for c in data.participants.values() if c == cond) for cond in (TEST, CONTROL)
    }
    report: dict[str, Any] = _clean(
        {
            "study": study.name,
            "conditions": {c.name: c.tree for c in study.conditions},
            "n_participants": counts,
            "measures": [c.to_dict() for c in results],
            "randomisation_check": [c.to_dict() for c in results if c.measure in pre_measures],
            "missing": data.missing,
            "plots": plots,
        }
    )
    (out / "report.json").write_text(json.dumps(report, indent=1, sort_keys=True), encoding="utf-8")
    (out / "report.html").write_text(_html(study, results, report, out), encoding="utf-8")
    return report


def _table(rows: list[Comparison], study: Study) -> str:
    head = (
        "<tr><th>measure</th><th>test mean (SD)</th><th>control mean (SD)</th><th>n</th>"
        "<th>Welch t</th><th>df</th><th>p</th><th>Hedges g [95% CI]</th><th>U</th>"
        "<th>p (U)</th><th>alpha</th></tr>"
    )
    body = []
    for c in rows:
        body.append(
            f"<tr><td title='{html.escape(c.measure)}'>{html.escape(_title(study, c.measure))}</td>"
            f"<td>{_fmt(c.mean_test, 2)} ({_fmt(c.sd_test, 2)})</td>"
            f"<td>{_fmt(c.mean_control, 2)} ({_fmt(c.sd_control, 2)})</td>"
            f"<td>{c.n_test} / {c.n_control}</td><td>{_fmt(c.t, 2)}</td><td>{_fmt(c.df, 1)}</td>"
            f"<td>{_fmt(c.p)}</td><td>{_fmt(c.hedges_g, 2)} {_fmt(c.g_ci, 2)}</td>"
            f"<td>{_fmt(c.mwu_u, 1)}</td><td>{_fmt(c.mwu_p)}</td><td>{_fmt(c.alpha, 2)}</td></tr>"
        )
    return f"<table>{head}{''.join(body)}</table>"


def _img(path: Path) -> str:
    data = base64.b64encode(path.read_bytes()).decode("ascii")
    return f"<img alt='{html.escape(path.stem)}' src='data:image/png;base64,{data}'>"


def _html(study: Study, results: list[Comparison], report: dict[str, Any], out: Path) -> str:
    pre = {m["measure"] for m in report["randomisation_check"]}
    main = [c for c in results if c.measure not in pre and c.measure not in IN_SESSION]
    session = [c for c in results if c.measure in IN_SESSION]
    check = [c for c in results if c.measure in pre]
    missing_rows = (
        "".join(
            f"<tr><td>{html.escape(q)}</td><td>{html.escape(i)}</td><td>{n}</td></tr>"
            for q, items in report["missing"].items()
            for i, n in items.items()
            if n
        )
        or "<tr><td colspan='3'>no missing answers</td></tr>"
    )
    conds = ", ".join(
        f"{html.escape(k)} = {html.escape(v)}.xml" for k, v in report["conditions"].items()
    )
    n = report["n_participants"]
    images = "".join(_img(out / p) for p in report["plots"])
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>Study report: {html.escape(study.name)}</title>
<style>
body {{ font-family: sans-serif; margin: 2em; max-width: 72em; }}
table {{ border-collapse: collapse; margin: 1em 0; font-size: 0.9em; }}
th, td {{ border: 1px solid #bbb; padding: 0.3em 0.6em; text-align: right; }}
td:first-child, th:first-child {{ text-align: left; }}
img {{ margin: 0.5em; border: 1px solid #ddd; }}
</style></head><body>
<h1>Study report: {html.escape(study.name)}</h1>
<p>Conditions: {conds}. Participants: {n.get(TEST, 0)} test, {n.get(CONTROL, 0)} control.
Two-sided Welch t-tests (scipy ttest_ind, equal_var=False), Hedges' g with a 95% CI
(normal approximation), Mann-Whitney U (two-sided) as the non-parametric check;
Cronbach's alpha per subscale after reverse scoring. One score per participant.</p>
<h2>Outcome measures</h2>{_table(main, study)}
<h2>In-session measures</h2>{_table(session, study)}
<h2>Randomisation check (before the first session)</h2>{_table(check, study)}
<h2>Missing answers per item</h2>
<table><tr><th>questionnaire</th><th>item</th><th>missing</th></tr>{missing_rows}</table>
<h2>Plots</h2>{images}
</body></html>
"""
