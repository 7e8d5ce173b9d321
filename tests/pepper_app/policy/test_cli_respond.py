"""`pepper-app policy respond` on a file and on stdin, and bad input."""

from __future__ import annotations

import io
import json
from pathlib import Path

import pytest

from pepper_app.cli.main import main
from pepper_app.policy.vocabulary import TOPICS

FIELDS = {"user", "response", "candidates", "source", "latency_ms", "topic", "emotion"}


def _lines(out: str) -> list[dict]:
    return [json.loads(line) for line in out.strip().splitlines()]


def test_respond_answers_every_line_of_a_file_with_the_embedded_model(
    tmp_path: Path, capsys
) -> None:
    path = tmp_path / "lines.txt"
    path.write_text("Fresh snow makes me so happy.\n\nfood\tMy favourite cafe closed down.\n")
    assert main(["policy", "respond", "--input", str(path), "--candidates", "2", "--json"]) == 0
    *answers, summary = _lines(capsys.readouterr().out)
    assert [a["user"] for a in answers] == [
        "Fresh snow makes me so happy.",
        "My favourite cafe closed down.",
    ]
    for answer in answers:
        assert set(answer) >= FIELDS
        assert answer["response"].strip()
        assert answer["source"] in ("gpt", "safe-line") or answer["source"].startswith("fallback")
        assert answer["latency_ms"] > 0
        assert 1 <= len(answer["candidates"]) <= 2
    assert answers[0]["topic"] == "weather"  # guessed from the words
    assert answers[1]["topic"] == "food"  # given
    assert summary["answered"] == 2 and summary["policy"] == "gpt"
    assert summary["latency_p95_ms"] >= summary["latency_p50_ms"] > 0


def test_respond_reads_stdin_and_the_rules_never_see_affect(monkeypatch, capsys) -> None:
    monkeypatch.setattr("sys.stdin", io.StringIO("pets\tMy dog is wonderful!\nI hate rain.\n"))
    assert main(["policy", "respond", "--policy", "rules"]) == 0
    answers = _lines(capsys.readouterr().out)
    assert len(answers) == 2
    assert all(a["source"] == "rules" and a["emotion"] == "neutral" for a in answers)
    assert answers[0]["topic"] == "pets" and answers[1]["topic"] in TOPICS


def test_respond_with_a_model_directory(tmp_path: Path, tiny_lm, tiny_tokenizer, capsys) -> None:
    lm, _ = tiny_lm(0)
    lm.save_pretrained(tmp_path / "lm")
    tiny_tokenizer.save_pretrained(tmp_path / "lm")
    (tmp_path / "in.txt").write_text("travel\tI just got back from Lisbon!\n")
    argv = ["policy", "respond", "--model", str(tmp_path / "lm"), "--input"]
    assert main([*argv, str(tmp_path / "in.txt"), "--candidates", "1"]) == 0
    (answer,) = _lines(capsys.readouterr().out)
    assert answer["response"].strip() and answer["topic"] == "travel"


@pytest.mark.parametrize(
    ("argv", "text", "code", "message"),
    [
        (["--input", "/no/such/file"], None, 2, "--input /no/such/file"),
        ([], "sailing\tI like boats.\n", 3, "topic 'sailing'"),
        ([], "\n\n", 3, "no utterances"),
        (["--policy", "rules", "--lm", "gpt2"], "hi\n", 2, "not with --policy rules"),
        (["--model", "/tmp"], "hi\n", 2, "neither a `policy train` output"),
    ],
)
def test_respond_rejects_bad_input(monkeypatch, capsys, argv, text, code, message) -> None:
    if text is not None:
        monkeypatch.setattr("sys.stdin", io.StringIO(text))
    assert main(["policy", "respond", *argv]) == code
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
