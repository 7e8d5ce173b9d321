"""The codebook, generated from the questionnaire data files a study uses.

`codebook.csv` has one row per item (`questionnaire,item,text,scale_min,
scale_max,anchors,subscale,subscale_score,reverse,when`); `codebook.md` is the
same for people, with each questionnaire's reference and scoring rules.
"""

from __future__ import annotations

import csv
from pathlib import Path

from pepper_app.study.design import Study
from pepper_app.study.questionnaires import Questionnaire

CODEBOOK_COLUMNS = (
    "questionnaire",
    "item",
    "text",
    "scale_min",
    "scale_max",
    "anchors",
    "subscale",
    "subscale_score",
    "reverse",
    "when",
)


def _when(study: Study, qid: str) -> str:
    parts = []
    if qid in study.pre:
        parts.append("before the first session")
    if qid in study.per_session:
        parts.append("after every session")
    if qid in study.post:
        parts.append("after the last session")
    return "; ".join(parts)


def _anchor_text(q: Questionnaire, anchors: dict[int, str]) -> str:
    return "; ".join(f"{v} = {label}" for v, label in sorted(anchors.items()))


def write_codebook(study: Study) -> tuple[Path, Path]:
    """Write codebook.csv and codebook.md into the study folder; returns their paths."""
    csv_path, md_path = study.root / "codebook.csv", study.root / "codebook.md"
    with csv_path.open("w", newline="", encoding="utf-8") as fh:
        writer = csv.writer(fh)
        writer.writerow(CODEBOOK_COLUMNS)
        for q in study.used_questionnaires:
            subs = {s.id: s for s in q.subscales}
            for item in q.items:
                writer.writerow(
                    [
                        q.id,
                        item.id,
                        item.text,
                        q.minimum,
                        q.maximum,
                        _anchor_text(q, q.anchors_of(item)),
                        item.subscale,
                        subs[item.subscale].score,
                        f"{q.minimum + q.maximum} - x" if item.reverse else "no",
                        _when(study, q.id),
                    ]
                )
    lines = [f"# Codebook: {study.name}", ""]
    lines += [
        "Values are stored raw (before reverse scoring), one row per answer, "
        "by `pepper-app study export`. A missing answer is an empty cell.",
        "",
    ]
    for q in study.used_questionnaires:
        lines += [f"## {q.title} (`{q.id}`)", "", f"Given {_when(study, q.id)}."]
        if q.reference:
            lines += ["", f"Reference: {q.reference}"]
        lines += [
            "",
            f"Scale {q.minimum}..{q.maximum}: {_anchor_text(q, q.anchors) or 'see items'}.",
        ]
        if q.higher_means:
            lines += ["", f"Higher scores mean: {q.higher_means}."]
        if q.widget == "sam":
            lines += [
                "",
                "SAM direction: 9 = pleasant (valence), 9 = excited (arousal); "
                "1 = unpleasant / calm. The figures are drawn left (1) to right (9).",
            ]
        lines += ["", "| subscale | name | score | items |", "|---|---|---|---|"]
        for s in q.subscales:
            lines.append(f"| `{s.id}` | {s.name} | {s.score} | {', '.join(s.items)} |")
        lines += ["", "| item | text | anchors | subscale | reverse |", "|---|---|---|---|---|"]
        for item in q.items:
            rev = f"{q.minimum + q.maximum} - x" if item.reverse else "no"
            anchors = _anchor_text(q, q.anchors_of(item))
            lines.append(f"| `{item.id}` | {item.text} | {anchors} | `{item.subscale}` | {rev} |")
        lines.append("")
    md_path.write_text("\n".join(lines), encoding="utf-8")
    return csv_path, md_path
