"""benchmarks/bench_turn.py: its figures from stored turns, a whole run, bad arguments refused."""

from __future__ import annotations

import functools
import importlib.util
import json
from pathlib import Path
from types import ModuleType

import pytest

from pepper_app.record.store import TurnRecord

BENCH = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_turn.py"


@functools.cache
def _bench() -> ModuleType:
    spec = importlib.util.spec_from_file_location("bench_turn", BENCH)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def turn(index: int, source: str, **extras: float) -> TurnRecord:
    return TurnRecord(
        index=index,
        started_at=0.0,
        ended_at=1.0,
        topic="food",
        user_text="hello",
        user_affect=None,
        robot_text="Hi.",
        response_source=source,
        reward=None,
        listen_latency_s=0.5,
        respond_latency_s=0.1,
        extras=extras,
    )


def test_figures_add_each_turn_its_own_recognition_latency() -> None:
    turns = [
        turn(0, "gpt", first_word_s=0.2, policy_s=0.15),
        turn(1, "gpt", first_word_s=0.8, filler_s=0.7, policy_s=1.2),
        turn(2, "fallback(deadline 4000 ms passed)", first_word_s=0.7, filler_s=0.7),
        turn(3, "gpt", first_word_s=0.3, policy_s=0.25, learn_s=0.05),
    ]
    figures = _bench().summarise(turns, [0.5, 1.0])
    assert figures["turns"] == 4
    assert figures["filler_share"] == 0.5 and figures["fallback_share"] == 0.25
    assert figures["sources"] == {"gpt": 3, "fallback": 1}
    # 0.2+0.5, 0.8+1.0, 0.7+0.5, 0.3+1.0 -> 0.7, 1.8, 1.2, 1.3
    assert figures["first_word_p50_ms"] == pytest.approx(1250.0)
    assert figures["first_word_after_transcript_p50_ms"] == pytest.approx(500.0)
    assert figures["policy_p50_ms"] == pytest.approx(250.0)
    assert figures["learn_p95_ms"] == pytest.approx(50.0)
    assert figures["target_met"] is False  # p95 of 0.7, 1.2, 1.3, 1.8 is past 1.5 s


def test_a_rule_policy_run_answers_at_once_without_fillers(
    capsys: pytest.CaptureFixture[str],
) -> None:
    argv = ["--virtual", "--sessions", "1", "--turns", "2", "--policy", "rules", "--asr-ms", "300"]
    assert _bench().main(argv) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["clock"] == "virtual" and summary["turns"] >= 1
    assert summary["filler_share"] == 0.0 and summary["fallback_share"] == 0.0
    assert summary["asr_p95_ms"] == 300.0
    assert summary["first_word_p50_ms"] >= 300.0


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--sessions", "0"], "--sessions must be >= 1"),
        (["--asr-ms", "-5"], "--asr-ms must be in"),
        (["--filler-ms", "-1"], "filler_ms"),
        (["--deadline-ms", "0"], "deadline_ms"),
    ],
)
def test_bad_arguments_are_refused_on_one_line(
    argv: list[str], message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as info:
        _bench().main(argv)
    assert info.value.code == 2
    assert message in capsys.readouterr().err
