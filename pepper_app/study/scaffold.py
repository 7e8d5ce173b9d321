"""`study init`: a new study folder with its design, assignment and codebook.

Apart from `design` (which reads a study) because writing one also writes the
codebook, and the codebook describes a study that `design` has read.
"""

from __future__ import annotations

import csv
from pathlib import Path

from pepper_app.core.atomic import atomic_path, write_text
from pepper_app.core.errors import UsageError
from pepper_app.study.codebook import write_codebook
from pepper_app.study.design import (
    ASSIGNMENT_FILE,
    DB_FILE,
    DEFAULT_CONDITIONS,
    STUDY_FILE,
    Study,
    block_randomise,
    load_study,
    participant_ids,
)


def _toml_list(values: tuple[str, ...] | list[str]) -> str:
    return "[" + ", ".join(f'"{v}"' for v in values) + "]"


def write_study(
    root: Path,
    *,
    participants: int,
    seed: int,
    turns: int = 8,
    sessions: int = 1,
    policy: str = "gpt",
    name: str | None = None,
    force: bool = False,
) -> Study:
    """Create a study folder: study.toml, assignment.csv, codebook.csv/.md.

    Raises:
        UsageError: the folder already holds a study (unless `force`), or bad counts.
    """
    if participants < 2:
        raise UsageError(f"--participants {participants}: a two-group study needs at least 2")
    if (root / STUDY_FILE).exists() and not force:
        raise UsageError(f"{root / STUDY_FILE} already exists: pick another folder")
    if (root / DB_FILE).exists():
        raise UsageError(f"{root / DB_FILE} already holds answers: pick another folder")
    root.mkdir(parents=True, exist_ok=True)
    ids = participant_ids(participants)
    assignment = block_randomise(ids, [c for c, _ in DEFAULT_CONDITIONS], seed)
    conditions = "\n".join(
        f'[[conditions]]\nname = "{c}"\ntree = "{t}"\n' for c, t in DEFAULT_CONDITIONS
    )
    text = (
        "# A pepper-app study (pepper-app study init). Edit before the first participant.\n"
        "[study]\n"
        f'name = "{name or root.name}"\n'
        f"seed = {seed}\n"
        f"turns = {turns}            # turns per session\n"
        f"sessions = {sessions}         # sessions per participant\n"
        f'policy = "{policy}"        # the test condition\'s policy (gpt or rules)\n\n'
        "[questionnaires]\n"
        f"pre = {_toml_list(['nars'])}          # before the first session\n"
        f"per_session = {_toml_list(['sam'])}   # after every session\n"
        f"post = {_toml_list(['ues_sf'])}       # after the last session\n\n"
        f"{conditions}"
    )
    write_text(root / STUDY_FILE, text)
    with (
        atomic_path(root / ASSIGNMENT_FILE) as tmp,
        tmp.open("w", newline="", encoding="utf-8") as fh,
    ):
        writer = csv.writer(fh)
        writer.writerow(["participant", "condition", "block"])
        for a in assignment:
            writer.writerow([a.participant, a.condition, a.block])
    study = load_study(root)
    write_codebook(study)
    return study
