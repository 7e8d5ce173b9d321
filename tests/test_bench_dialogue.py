"""benchmarks/bench_dialogue.py: rows on held-out human pairs, the replies page, skips, targets."""

from __future__ import annotations

import functools
import importlib.util
import json
import sys
from pathlib import Path
from types import ModuleType

import pytest

from pepper_app.policy import human_dialogue as hd
from pepper_app.policy.config import PolicyConfig
from pepper_app.policy.corpus import load_corpus, templates_path

BENCH = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_dialogue.py"


@functools.cache
def _bench() -> ModuleType:
    spec = importlib.util.spec_from_file_location("bench_dialogue", BENCH)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["bench_dialogue"] = module  # its dataclasses look their module up
    spec.loader.exec_module(module)
    return module


def _data(root: Path) -> Path:
    (root / "dailydialog").mkdir(parents=True)
    (root / "meld").mkdir()
    (root / hd.DAILYDIALOG_DIALOGUES).write_text(
        "My dog died last night . __eou__ Oh no , I am so sorry about your dog . __eou__\n"
        "I got the new job today ! __eou__ Congratulations , that is great news ! __eou__\n"
        "Is it going to rain later ? __eou__ I think so , take an umbrella . __eou__\n",
        encoding="utf-8",
    )
    (root / hd.DAILYDIALOG_EMOTIONS).write_text("5 0\n4 4\n0 0\n", encoding="utf-8")
    rows = [
        "1,Where did you put my keys?,Ross,neutral,neutral,0,0,1,1,a,b",
        "2,They are on the kitchen table.,Rachel,neutral,neutral,0,1,1,1,a,b",
        "3,I can't believe you ate my sandwich!,Joey,anger,negative,1,0,1,1,a,b",
        "4,Sorry, I was really hungry.,Chandler,sadness,negative,1,1,1,1,a,b",
        "5,We won the lottery!,Monica,joy,positive,2,0,1,1,a,b",
        "6,No way, that is amazing!,Phoebe,surprise,positive,2,1,1,1,a,b",
    ]
    rows[3] = '4,"Sorry, I was really hungry.",Chandler,sadness,negative,1,1,1,1,a,b'
    rows[5] = '6,"No way, that is amazing!",Phoebe,surprise,positive,2,1,1,1,a,b'
    header = (
        "Sr No.,Utterance,Speaker,Emotion,Sentiment,Dialogue_ID,Utterance_ID,Season,Episode,"
        "StartTime,EndTime\n"
    )
    (root / hd.MELD_DEV).write_text(header + "\n".join(rows) + "\n", encoding="utf-8")
    return root


def _summary(out: str) -> dict:
    return json.loads(out.strip().splitlines()[-1])


def test_the_clear_lines_are_many_varied_and_not_from_the_corpus() -> None:
    lines = _bench().load_clear_lines(_bench().CLEAR_LINES)
    assert len(lines) >= 40
    kinds = {x["kind"] for x in lines}
    assert {"grief", "joy", "fear", "anger", "disgust", "surprise", "small talk"} <= kinds
    assert "question to the robot" in kinds
    corpus = {e.user.lower() for e in load_corpus()}
    templates = templates_path().read_text(encoding="utf-8").lower()
    assert not [
        x["text"] for x in lines if x["text"].lower() in corpus or x["text"].lower() in templates
    ]
    assert len({x["text"] for x in lines}) == len(lines)


def test_bad_clear_lines_are_refused(tmp_path: Path) -> None:
    path = tmp_path / "lines.json"
    path.write_text('{"lines": [{"kind": "joy", "emotion": "happy", "text": "Yay!"}]}', "utf-8")
    with pytest.raises(Exception, match=r"lines\[0\]"):
        _bench().load_clear_lines(path)


def test_held_out_rows_and_the_json_summary(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    data = _data(tmp_path / "data")
    assert _bench().main(["--data", str(data), "--n", "3", "--no-judge", "--candidates", "2"]) == 0
    out = capsys.readouterr().out
    summary = _summary(out)
    rows = {r["policy"]: r for r in summary["rows"]}
    assert list(rows) == ["human", "human, re-paired", "rules", "default"]
    assert rows["human"]["rel_share"] == pytest.approx(1.0)
    assert rows["human, re-paired"]["rel_share"] == pytest.approx(0.0)
    assert rows["default"]["base"] == "embedded tiny GPT" and rows["default"]["n"] == 6
    assert rows["rules"]["p95_ms"] is not None and rows["rules"]["fallback"] == 0
    assert "optimised proxies (the ranking/PPO maximise these)" in out
    assert out.index("independent figures") < out.index("optimised proxies")
    assert set(summary["targets_met"]) == {"rel_share", "p95_ms"}
    assert summary["by_source"] == {"dailydialog": 3, "meld": 3}


def test_without_the_datasets_the_bench_says_why_and_stops(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert _bench().main(["--data", str(tmp_path), "--skip", "default", "--no-judge"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("skipped: no held-out human dialogue here")
    assert hd.ENV_VAR in _summary(out)["skipped"]


def test_the_replies_page_has_every_line_and_policy(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    lines = tmp_path / "lines.json"
    lines.write_text(
        json.dumps(
            {
                "lines": [
                    {"kind": "grief", "emotion": "sadness", "text": "My | old cat died."},
                    {"kind": "joy", "emotion": "joy", "text": "I won the race!"},
                ]
            }
        ),
        encoding="utf-8",
    )
    page = tmp_path / "replies.md"
    argv = ["--replies", str(page), "--lines", str(lines), "--candidates", "2"]
    assert _bench().main(argv) == 0
    text = page.read_text(encoding="utf-8")
    assert text.startswith("# Replies to plain lines")
    assert "## Grief" in text and "## Joy" in text
    assert "| person | rules | default |" in text and "My \\| old cat died." in text
    assert "| default | embedded tiny GPT |" in text
    summary = _summary(capsys.readouterr().out)
    assert summary["mode"] == "replies" and summary["lines"] == 2
    assert [r["policy"] for r in summary["rows"]] == ["rules", "default"]


def test_a_judge_that_is_the_policys_base_is_not_independent() -> None:
    bench = _bench()
    _, same = bench.describe_base(PolicyConfig(lm="smollm2"), object())
    assert same == frozenset({"smollm2"})
    _, same = bench.describe_base(PolicyConfig(lm="gemma3-270m"), object())
    assert same == frozenset({"gemma3-270m"})
    assert bench.describe_base(PolicyConfig(kind="rules"), object()) == ("rules", frozenset())
    row = {
        "judges": {"smollm2": {"pmi": 0.7}, "gemma3-270m": {"pmi": 0.9}},
        "rel_share": 0.5,
        "p95_ms": 900.0,
    }
    figures, met = bench.vs_targets(row, ["smollm2"])
    assert figures == {"pmi[smollm2]": 0.7, "rel_share": 0.5, "p95_ms": 900.0}
    assert met == {"pmi[smollm2]": True, "rel_share": False, "p95_ms": True}
