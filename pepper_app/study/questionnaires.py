"""Questionnaires as data: one TOML file per questionnaire, loaded and checked here.

A questionnaire file (see `questionnaires/nars.toml`) names its `id`, `title`,
`reference`, `instructions`, an integer `[scale]` (`min`, `max`, optional
`anchors` keyed by the value as a string), its `[[subscales]]` (`id`, `name`,
`score` = "sum" or "mean", `all_items = true` for an overall score over every
item) and its `[[items]]` (`id`, `text`, `subscale`, optional `reverse`,
per-item `anchors`, and `dimension` for the SAM widget). Reverse scoring is
`min + max - x`. Adding a questionnaire is adding such a file: the package's
own folder is read first, then a study's `questionnaires/` folder, whose files
may add new questionnaires but not replace the packaged ones.

Everything here is pure data and functions: no I/O beyond reading the files.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pepper_app.core.errors import DataError
from pepper_app.core.tables import loads_toml

PACKAGE_DIR = Path(__file__).with_name("questionnaires")
"""The packaged questionnaire files (NARS, UES-SF, SAM)."""

SCORES = ("sum", "mean")


@dataclass(frozen=True)
class Item:
    """One question: its codebook id, wording, subscale and scoring direction."""

    id: str
    text: str
    subscale: str
    reverse: bool
    anchors: dict[int, str]
    dimension: str | None = None


@dataclass(frozen=True)
class Subscale:
    """A score computed from some items (after reverse scoring)."""

    id: str
    name: str
    score: str
    items: tuple[str, ...]


@dataclass(frozen=True)
class Questionnaire:
    """A whole questionnaire as its data file defines it."""

    id: str
    title: str
    reference: str
    instructions: str
    higher_means: str
    widget: str
    minimum: int
    maximum: int
    anchors: dict[int, str]
    items: tuple[Item, ...]
    subscales: tuple[Subscale, ...]
    source: Path

    def item(self, item_id: str) -> Item:
        for item in self.items:
            if item.id == item_id:
                return item
        raise KeyError(item_id)

    @property
    def item_ids(self) -> tuple[str, ...]:
        return tuple(i.id for i in self.items)

    def anchors_of(self, item: Item) -> dict[int, str]:
        """The item's own anchors, else the scale's."""
        return item.anchors or self.anchors

    def scored(self, item_id: str, raw: int) -> int:
        """The value after reverse scoring (`min + max - raw` for a reversed item)."""
        if self.item(item_id).reverse:
            return self.minimum + self.maximum - raw
        return raw

    def check_value(self, item_id: str, value: object) -> int:
        """`value` as a valid raw answer to `item_id`.

        Raises:
            ValueError: unknown item, not an integer, or out of the scale's range.
        """
        if item_id not in self.item_ids:
            raise ValueError(f"{self.id} has no item {item_id!r}")
        if isinstance(value, bool) or not isinstance(value, int):
            raise ValueError(f"{item_id}: {value!r} is not a whole number")
        if not self.minimum <= value <= self.maximum:
            raise ValueError(f"{item_id}: {value} is outside {self.minimum}..{self.maximum}")
        return value

    def subscale_scores(self, answers: Mapping[str, int | None]) -> dict[str, float | None]:
        """Each subscale's score from raw answers; None where an item is missing."""
        scores: dict[str, float | None] = {}
        for sub in self.subscales:
            values = [answers.get(i) for i in sub.items]
            if any(v is None for v in values):
                scores[sub.id] = None
                continue
            scored = [self.scored(i, int(v)) for i, v in zip(sub.items, values, strict=True)]  # type: ignore[arg-type]
            total = float(sum(scored))
            scores[sub.id] = total if sub.score == "sum" else total / len(scored)
        return scores


def _require(table: Mapping[str, Any], key: str, kind: type, where: str) -> Any:
    value = table.get(key)
    if not isinstance(value, kind) or (isinstance(value, bool) and kind is not bool):
        raise DataError(f"{where}: '{key}' = {value!r}: expected {kind.__name__}")
    return value


def _anchors(raw: object, lo: int, hi: int, where: str) -> dict[int, str]:
    if raw is None:
        return {}
    if not isinstance(raw, dict):
        raise DataError(f"{where}: 'anchors' must be a table of value = label")
    out: dict[int, str] = {}
    for key, label in raw.items():
        try:
            value = int(key)
        except ValueError:
            raise DataError(f"{where}: anchor key {key!r} is not an integer") from None
        if not lo <= value <= hi or not isinstance(label, str):
            raise DataError(f"{where}: anchor {key!r} = {label!r}: expected {lo}..{hi} = text")
        out[value] = label
    return out


def _item(raw: Any, iw: str, lo: int, hi: int) -> Item:
    if not isinstance(raw, dict):
        raise DataError(f"{iw}: expected a table")
    reverse = raw.get("reverse", False)
    if not isinstance(reverse, bool):
        raise DataError(f"{iw}: 'reverse' = {reverse!r}: expected true or false")
    dimension = raw.get("dimension")
    if dimension is not None and not isinstance(dimension, str):
        raise DataError(f"{iw}: 'dimension' = {dimension!r}: expected text")
    return Item(
        id=_require(raw, "id", str, iw),
        text=_require(raw, "text", str, iw),
        subscale=_require(raw, "subscale", str, iw),
        reverse=reverse,
        anchors=_anchors(raw.get("anchors"), lo, hi, iw),
        dimension=dimension,
    )


def _subscale(raw: Any, sw: str, items: Sequence[Item]) -> Subscale:
    if not isinstance(raw, dict):
        raise DataError(f"{sw}: expected a table")
    sid = _require(raw, "id", str, sw)
    score = raw.get("score", "mean")
    if score not in SCORES:
        raise DataError(f"{sw}: 'score' = {score!r}: expected one of {SCORES}")
    ids = [i.id for i in items]
    members = ids if raw.get("all_items") else [i.id for i in items if i.subscale == sid]
    return Subscale(sid, _require(raw, "name", str, sw), score, tuple(members))


def parse_questionnaire(data: Mapping[str, Any], source: Path) -> Questionnaire:
    """Check a questionnaire file's parsed TOML and build it.

    Raises:
        DataError: a missing or ill-typed field, an unknown subscale, duplicate ids.
    """
    where = str(source)
    qid = _require(data, "id", str, where)
    if not qid.isidentifier() or qid != qid.lower():
        raise DataError(f"{where}: id {qid!r}: expected a lower-case identifier")
    scale = _require(data, "scale", dict, where)
    lo = _require(scale, "min", int, f"{where} [scale]")
    hi = _require(scale, "max", int, f"{where} [scale]")
    if hi <= lo:
        raise DataError(f"{where} [scale]: max {hi} must exceed min {lo}")
    anchors = _anchors(scale.get("anchors"), lo, hi, f"{where} [scale]")
    raw_subs = _require(data, "subscales", list, where)
    raw_items = _require(data, "items", list, where)
    items = [_item(raw, f"{where} item {n}", lo, hi) for n, raw in enumerate(raw_items, 1)]
    ids = [i.id for i in items]
    if len(set(ids)) != len(ids) or not ids:
        raise DataError(f"{where}: item ids must be unique and there must be at least one")
    subscales = [
        _subscale(raw, f"{where} subscale {n}", items) for n, raw in enumerate(raw_subs, 1)
    ]
    known = {s.id for s in subscales}
    for item in items:
        if item.subscale not in known:
            raise DataError(f"{where}: item {item.id} names unknown subscale {item.subscale!r}")
    for sub in subscales:
        if not sub.items:
            raise DataError(f"{where}: subscale {sub.id} has no items")
    widget = data.get("widget", "likert")
    if widget not in ("likert", "sam"):
        raise DataError(f"{where}: 'widget' = {widget!r}: expected 'likert' or 'sam'")
    return Questionnaire(
        id=qid,
        title=_require(data, "title", str, where),
        reference=str(data.get("reference", "")),
        instructions=str(data.get("instructions", "")),
        higher_means=str(data.get("higher_means", "")),
        widget=widget,
        minimum=lo,
        maximum=hi,
        anchors=anchors,
        items=tuple(items),
        subscales=tuple(subscales),
        source=source,
    )


def load_file(path: Path) -> Questionnaire:
    """Read one questionnaire file.

    Raises:
        DataError: unreadable file, bad TOML, or a bad definition.
    """
    try:
        data = loads_toml(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise DataError(f"{path}: cannot read the questionnaire ({exc})") from exc
    return parse_questionnaire(data, path)


def load_questionnaires(extra_dirs: Iterable[Path] = ()) -> dict[str, Questionnaire]:
    """Every packaged questionnaire, plus those in `extra_dirs` (by id, sorted files).

    Raises:
        DataError: a bad file, or two files defining the same id.
    """
    found: dict[str, Questionnaire] = {}
    for folder in (PACKAGE_DIR, *extra_dirs):
        if not folder.is_dir():
            continue
        for path in sorted(folder.glob("*.toml")):
            q = load_file(path)
            if q.id in found:
                raise DataError(
                    f"{path}: questionnaire {q.id!r} is already defined by {found[q.id].source}"
                )
            found[q.id] = q
    return found


def cronbach_alpha(rows: Sequence[Sequence[float]]) -> float | None:
    """Cronbach's alpha of complete rows (participants x items, already reverse-scored).

    k/(k-1) * (1 - sum of item variances / variance of the totals), sample
    variances (ddof 1). None with fewer than 2 items or 2 rows, or no variance.
    """
    if len(rows) < 2 or len(rows[0]) < 2:
        return None
    k = len(rows[0])

    def var(xs: Sequence[float]) -> float:
        m = sum(xs) / len(xs)
        return sum((x - m) ** 2 for x in xs) / (len(xs) - 1)

    item_var = sum(var([r[j] for r in rows]) for j in range(k))
    total_var = var([sum(r) for r in rows])
    if total_var == 0 or not math.isfinite(total_var):
        return None
    return k / (k - 1) * (1.0 - item_var / total_var)
