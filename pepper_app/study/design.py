"""A study's design: `study.toml`, the balanced random assignment, the codebook.

`study.toml` holds the conditions (name and tree: `test` runs the emotion-aware
`session` tree, `control` the rule-based `baseline` tree), the questionnaires
given before the first session (`pre`), after every session (`per_session`) and
after the last (`post`), turns per session, sessions per participant, the seed
and the participant ids. The assignment is block randomisation: each block of
`len(conditions) * block_repeats` consecutive participants holds every condition
equally often, in an order shuffled by the seed, so the groups stay balanced
whenever a block completes (and differ by at most one block's imbalance).
"""

from __future__ import annotations

import csv
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pepper_app.core.errors import DataError, UsageError
from pepper_app.core.tables import loads_toml
from pepper_app.study.questionnaires import Questionnaire, load_questionnaires

STUDY_FILE = "study.toml"
ASSIGNMENT_FILE = "assignment.csv"
DB_FILE = "study.sqlite"
QUESTIONNAIRE_DIR = "questionnaires"

DEFAULT_CONDITIONS: tuple[tuple[str, str], ...] = (("test", "session"), ("control", "baseline"))
TEST, CONTROL = "test", "control"


@dataclass(frozen=True)
class Condition:
    """One arm of the study: its name and the tree its sessions run."""

    name: str
    tree: str


@dataclass(frozen=True)
class Assignment:
    """Which condition a participant is in, and the randomisation block that put them there."""

    participant: str
    condition: str
    block: int


@dataclass(frozen=True)
class Study:
    """A loaded study folder (its design; answers live in its database)."""

    root: Path
    name: str
    seed: int
    turns: int
    sessions: int
    policy: str
    conditions: tuple[Condition, ...]
    pre: tuple[str, ...]
    per_session: tuple[str, ...]
    post: tuple[str, ...]
    assignment: tuple[Assignment, ...]
    questionnaires: dict[str, Questionnaire]

    @property
    def db_path(self) -> Path:
        return self.root / DB_FILE

    def condition_of(self, participant: str) -> Condition:
        for a in self.assignment:
            if a.participant == participant:
                return next(c for c in self.conditions if c.name == a.condition)
        known = ", ".join(a.participant for a in self.assignment[:3])
        raise UsageError(
            f"participant {participant!r} is not in {self.root / ASSIGNMENT_FILE} "
            f"(ids look like {known}, ...)"
        )

    @property
    def used_questionnaires(self) -> tuple[Questionnaire, ...]:
        order = dict.fromkeys((*self.pre, *self.per_session, *self.post))
        return tuple(self.questionnaires[q] for q in order)


def participant_ids(n: int) -> list[str]:
    """`n` participant ids, "P01" onwards (zero-padded to a common width)."""
    width = max(2, len(str(n)))
    return [f"P{i:0{width}d}" for i in range(1, n + 1)]


def block_randomise(
    participants: list[str], conditions: list[str], seed: int, block_repeats: int = 2
) -> list[Assignment]:
    """Balanced blocks of `len(conditions) * block_repeats`, each shuffled by `seed`."""
    rng = np.random.default_rng(seed)
    size = len(conditions) * block_repeats
    out: list[Assignment] = []
    for start in range(0, len(participants), size):
        block = [c for c in conditions for _ in range(block_repeats)]
        order = rng.permutation(len(block))
        for offset, pid in enumerate(participants[start : start + size]):
            out.append(Assignment(pid, block[int(order[offset])], start // size + 1))
    return out


def _strings(table: dict[str, Any], key: str, where: str) -> tuple[str, ...]:
    value = table.get(key, [])
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise DataError(f"{where}: '{key}' = {value!r}: expected a list of questionnaire ids")
    return tuple(value)


def load_study(root: Path) -> Study:
    """Read and check a study folder.

    Raises:
        UsageError: no study.toml there.
        DataError: malformed study.toml or assignment.csv, unknown questionnaire or tree.
    """
    path = root / STUDY_FILE
    if not path.is_file():
        raise UsageError(f"{root}: no {STUDY_FILE} (create one with `pepper-app study init`)")
    try:
        data = loads_toml(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise DataError(f"{path}: cannot read ({exc})") from exc
    for table in ("study", "questionnaires", "tablet"):
        if not isinstance(data.get(table, {}), dict):
            raise DataError(f"{path}: [{table}] must be a table")
    head = data.get("study", {})
    where = f"{path} [study]"
    for key in ("seed", "turns", "sessions"):
        value = head.get(key)
        if isinstance(value, bool) or not isinstance(value, int) or value < 0:
            raise DataError(f"{where}: '{key}' = {value!r}: expected a whole number >= 0")
    if head["turns"] < 1 or head["sessions"] < 1:
        raise DataError(f"{where}: turns and sessions must be at least 1")
    policy = head.get("policy", "gpt")
    if policy not in ("gpt", "rules"):
        raise DataError(f"{where}: 'policy' = {policy!r}: expected 'gpt' or 'rules'")
    qs = load_questionnaires([root / QUESTIONNAIRE_DIR])
    qtable = data.get("questionnaires", {})
    qwhere = f"{path} [questionnaires]"
    pre, per, post = (_strings(qtable, k, qwhere) for k in ("pre", "per_session", "post"))
    for qid in (*pre, *per, *post):
        if qid not in qs:
            raise DataError(f"{qwhere}: unknown questionnaire {qid!r} (known: {sorted(qs)})")
    raw_conditions = data.get("conditions", [])
    if not isinstance(raw_conditions, list):
        raise DataError(f"{path}: 'conditions' must be [[conditions]] tables")
    conditions = tuple(
        Condition(str(c.get("name")), str(c.get("tree")))
        for c in raw_conditions
        if isinstance(c, dict)
    )
    if {c.name for c in conditions} != {TEST, CONTROL} or len(conditions) != 2:
        raise DataError(f"{path}: expected two [[conditions]] named '{TEST}' and '{CONTROL}'")
    assignment = _read_assignment(root / ASSIGNMENT_FILE, {c.name for c in conditions})
    return Study(
        root=root,
        name=str(head.get("name", root.name)),
        seed=head["seed"],
        turns=head["turns"],
        sessions=head["sessions"],
        policy=policy,
        conditions=conditions,
        pre=pre,
        per_session=per,
        post=post,
        assignment=tuple(assignment),
        questionnaires=qs,
    )


def _read_assignment(path: Path, conditions: set[str]) -> list[Assignment]:
    try:
        with path.open(newline="", encoding="utf-8") as fh:
            reader = csv.DictReader(fh)
            rows = list(reader)
            columns = reader.fieldnames or []
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise DataError(f"{path}: cannot read the assignment ({exc})") from exc
    if not {"participant", "condition"} <= set(columns):
        raise DataError(f"{path}: expected the columns participant,condition,block")
    out: list[Assignment] = []
    for n, row in enumerate(rows, 2):
        participant, condition = (row.get("participant") or "").strip(), row.get("condition")
        if condition not in conditions or not participant or None in row:
            raise DataError(f"{path} line {n}: expected participant,condition,block")
        block = (row.get("block") or "0").strip()
        if not (block.isascii() and block.isdigit()) or len(block) > 9:
            raise DataError(f"{path} line {n}: block {block!r}: expected a whole number")
        out.append(Assignment(participant, str(condition), int(block)))
    if len({a.participant for a in out}) != len(out) or not out:
        raise DataError(f"{path}: participant ids must be unique and there must be some")
    return out
