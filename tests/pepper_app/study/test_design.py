"""`study init`: the balanced block-randomised assignment, study.toml and the codebook."""

from __future__ import annotations

import csv
from collections import Counter
from pathlib import Path

import pytest

from pepper_app.cli.main import main
from pepper_app.core.errors import DataError, UsageError
from pepper_app.study.design import block_randomise, load_study, participant_ids
from pepper_app.study.scaffold import write_study


def test_block_randomisation_balances_every_block_and_follows_the_seed() -> None:
    ids = participant_ids(24)
    a = block_randomise(ids, ["test", "control"], seed=7)
    assert [x.participant for x in a] == ids
    for block in range(1, 7):
        members = [x.condition for x in a if x.block == block]
        assert Counter(members) == {"test": 2, "control": 2}
    assert block_randomise(ids, ["test", "control"], seed=7) == a
    orders = {
        tuple(x.condition for x in block_randomise(ids, ["test", "control"], s)) for s in range(6)
    }
    assert len(orders) > 1


def test_an_odd_count_differs_by_at_most_one_and_ids_sort(tmp_path: Path) -> None:
    study = write_study(tmp_path / "s", participants=9, seed=1)
    counts = Counter(a.condition for a in study.assignment)
    assert abs(counts["test"] - counts["control"]) <= 1
    assert [a.participant for a in study.assignment][:2] == ["P01", "P02"]
    assert participant_ids(120)[0] == "P001"


def test_init_writes_study_assignment_and_codebook(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    root = tmp_path / "pilot"
    assert main(["study", "init", str(root), "--participants", "24", "--seed", "7", "--json"]) == 0
    out = capsys.readouterr().out
    assert "P07" in out and out.strip().splitlines()[-1].startswith("{")
    study = load_study(root)
    assert {c.name: c.tree for c in study.conditions} == {"test": "session", "control": "baseline"}
    assert (study.pre, study.per_session, study.post) == (("nars",), ("sam",), ("ues_sf",))
    with (root / "codebook.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert [r["item"] for r in rows] == [
        *(f"nars_{i}" for i in range(1, 15)),
        "sam_valence",
        "sam_arousal",
        *(f"ues_{s}_{k}" for s in ("fa", "pu", "ae", "rw") for k in (1, 2, 3)),
    ]
    by_item = {r["item"]: r for r in rows}
    assert by_item["nars_3"]["reverse"] == "6 - x" and by_item["nars_4"]["reverse"] == "no"
    assert by_item["nars_4"]["subscale"] == "nars_s1"
    assert by_item["ues_pu_2"]["reverse"] == "6 - x"
    assert "1 = Strongly disagree" in by_item["nars_1"]["anchors"]
    assert "9 = Pleasant" in by_item["sam_valence"]["anchors"]
    md = (root / "codebook.md").read_text()
    assert "9 = pleasant" in md and "9 = excited" in md and "`nars_14`" in md
    # A second init over the same folder is refused.
    assert main(["study", "init", str(root), "--participants", "4"]) == 2


def test_a_study_questionnaire_file_reaches_the_codebook(tmp_path: Path) -> None:
    from tests.pepper_app.study.test_questionnaires import GODSPEED

    root = tmp_path / "s"
    write_study(root, participants=4, seed=0)
    (root / "questionnaires").mkdir()
    (root / "questionnaires" / "godspeed_like.toml").write_text(GODSPEED)
    text = (
        (root / "study.toml")
        .read_text()
        .replace('post = ["ues_sf"]', 'post = ["ues_sf", "godspeed_like"]')
    )
    (root / "study.toml").write_text(text)
    from pepper_app.study.codebook import write_codebook

    write_codebook(load_study(root))
    assert "gs_like_2,Friendly - Unfriendly" in (root / "codebook.csv").read_text()


def test_bad_study_files_are_refused(tmp_path: Path) -> None:
    root = tmp_path / "s"
    write_study(root, participants=4, seed=0)
    text = (root / "study.toml").read_text()
    (root / "study.toml").write_text(text.replace('pre = ["nars"]', 'pre = ["narz"]'))
    with pytest.raises(DataError, match="unknown questionnaire 'narz'"):
        load_study(root)
    (root / "study.toml").write_text(text.replace("turns = 8", "turns = -1"))
    with pytest.raises(DataError, match="turns"):
        load_study(root)
    with pytest.raises(UsageError, match=r"no study\.toml"):
        load_study(tmp_path / "nowhere")
    (root / "study.toml").write_text(text)
    with pytest.raises(UsageError, match="P99"):
        load_study(root).condition_of("P99")
