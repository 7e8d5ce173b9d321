"""The questionnaire data files: NARS, UES-SF and SAM as published, reverse scoring
item by item, and a new questionnaire added as nothing but a data file."""

from __future__ import annotations

from pathlib import Path

import pytest

from pepper_app.core.errors import DataError
from pepper_app.study.questionnaires import load_file, load_questionnaires

GODSPEED = """
id = "godspeed_like"
title = "Godspeed-like likeability"
reference = "after Bartneck et al. (2009)"
[scale]
min = 1
max = 5
[[subscales]]
id = "gs_like"
name = "Likeability"
score = "mean"
[[items]]
id = "gs_like_1"
text = "Dislike - Like"
subscale = "gs_like"
anchors = { "1" = "Dislike", "5" = "Like" }
[[items]]
id = "gs_like_2"
text = "Friendly - Unfriendly"
subscale = "gs_like"
reverse = true
anchors = { "1" = "Friendly", "5" = "Unfriendly" }
[[items]]
id = "gs_like_3"
text = "Unkind - Kind"
subscale = "gs_like"
"""


def test_nars_has_the_14_items_and_subscales_of_nomura_2006() -> None:
    nars = load_questionnaires()["nars"]
    assert nars.item_ids == tuple(f"nars_{i}" for i in range(1, 15))
    assert (nars.minimum, nars.maximum) == (1, 5)
    subs = {s.id: s for s in nars.subscales}
    assert subs["nars_s1"].items == tuple(f"nars_{i}" for i in (4, 7, 8, 9, 10, 12))
    assert subs["nars_s2"].items == tuple(f"nars_{i}" for i in (1, 2, 11, 13, 14))
    assert subs["nars_s3"].items == tuple(f"nars_{i}" for i in (3, 5, 6))
    assert {s.score for s in nars.subscales} == {"sum"}
    assert [i.id for i in nars.items if i.reverse] == ["nars_3", "nars_5", "nars_6"]


def test_reverse_scoring_item_by_item() -> None:
    qs = load_questionnaires()
    reversed_items = {"nars_3", "nars_5", "nars_6", "ues_pu_1", "ues_pu_2", "ues_pu_3"}
    for qid in ("nars", "ues_sf"):
        for item in qs[qid].items:
            for raw in range(1, 6):
                expected = 6 - raw if item.id in reversed_items else raw
                assert qs[qid].scored(item.id, raw) == expected, (item.id, raw)


def test_nars_subscale_sums_range_and_reverse() -> None:
    nars = load_questionnaires()["nars"]
    all_five = {i: 5 for i in nars.item_ids}
    scores = nars.subscale_scores(all_five)
    # S3's items are all reversed: answering 5 everywhere gives 3 * 1.
    assert scores == {"nars_s1": 30.0, "nars_s2": 25.0, "nars_s3": 3.0}
    ones = nars.subscale_scores({i: 1 for i in nars.item_ids})
    assert ones == {"nars_s1": 6.0, "nars_s2": 5.0, "nars_s3": 15.0}
    missing = dict(all_five)
    del missing["nars_7"]
    assert nars.subscale_scores(missing)["nars_s1"] is None


def test_ues_sf_subscales_are_means_and_overall_reverses_pu() -> None:
    ues = load_questionnaires()["ues_sf"]
    assert len(ues.items) == 12
    subs = {s.id: s for s in ues.subscales}
    for code in ("fa", "pu", "ae", "rw"):
        assert subs[f"ues_{code}"].items == tuple(f"ues_{code}_{k}" for k in (1, 2, 3))
    answers = {i: 4 for i in ues.item_ids}
    answers.update({"ues_pu_1": 2, "ues_pu_2": 1, "ues_pu_3": 3})
    scores = ues.subscale_scores(answers)
    assert scores["ues_pu"] == pytest.approx((4 + 5 + 3) / 3)
    assert scores["ues_overall"] == pytest.approx((9 * 4 + 4 + 5 + 3) / 12)


def test_sam_is_nine_points_with_pleasant_and_excited_high() -> None:
    sam = load_questionnaires()["sam"]
    assert (sam.minimum, sam.maximum, sam.widget) == (1, 9, "sam")
    assert sam.item_ids == ("sam_valence", "sam_arousal")
    assert sam.anchors_of(sam.item("sam_valence"))[9] == "Pleasant"
    assert sam.anchors_of(sam.item("sam_arousal"))[9] == "Excited"
    with pytest.raises(ValueError, match=r"outside 1\.\.9"):
        sam.check_value("sam_valence", 10)
    with pytest.raises(ValueError, match="whole number"):
        sam.check_value("sam_valence", True)


def test_a_questionnaire_is_added_by_a_data_file(tmp_path: Path) -> None:
    (tmp_path / "godspeed_like.toml").write_text(GODSPEED)
    qs = load_questionnaires([tmp_path])
    gs = qs["godspeed_like"]
    assert gs.item_ids == ("gs_like_1", "gs_like_2", "gs_like_3")
    assert gs.scored("gs_like_2", 1) == 5
    assert gs.subscale_scores({"gs_like_1": 5, "gs_like_2": 1, "gs_like_3": 4}) == {
        "gs_like": pytest.approx(14 / 3)
    }


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (('subscale = "gs_like"\nreverse = true', 'subscale = "gs_nope"'), "unknown subscale"),
        (("max = 5", "max = 1"), "must exceed"),
        (('score = "mean"', 'score = "median"'), "score"),
        (("reverse = true", 'reverse = "yes"'), "reverse"),
        (('id = "gs_like_3"', 'id = "gs_like_1"'), "unique"),
        (('"5" = "Like"', '"6" = "Like"'), "anchor"),
    ],
)
def test_a_bad_questionnaire_file_is_refused_with_a_reason(
    tmp_path: Path, edit: tuple[str, str], message: str
) -> None:
    path = tmp_path / "bad.toml"
    assert edit[0] in GODSPEED
    path.write_text(GODSPEED.replace(edit[0], edit[1], 1))
    with pytest.raises(DataError, match=message):
        load_file(path)


def test_a_study_file_cannot_replace_a_packaged_questionnaire(tmp_path: Path) -> None:
    (tmp_path / "x.toml").write_text(GODSPEED.replace('id = "godspeed_like"', 'id = "nars"'))
    with pytest.raises(DataError, match="already defined"):
        load_questionnaires([tmp_path])
