"""`pepper-app policy train|eval` end to end on a tiny model, and bad arguments."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
import rerun.chunk as rc
import torch

from pepper_app.affect.meld import MeldUtterance
from pepper_app.cli.main import main
from pepper_app.policy.reward import LMRewardModel


def _utterance(i: int, text: str, emotion: str, sentiment: str) -> MeldUtterance:
    return MeldUtterance(
        row=i,
        text=text,
        speaker="Joey",
        emotion=emotion,
        sentiment=sentiment,
        dialogue_id=i,
        utterance_id=0,
    )


@pytest.fixture
def tiny_dirs(tmp_path: Path, tiny_lm, tiny_tokenizer) -> tuple[Path, Path]:
    """A tiny LM saved as a model directory, and an LM reward head fit on it."""
    lm, _ = tiny_lm(0)
    lm_dir = tmp_path / "tiny-lm"
    lm.save_pretrained(lm_dir)
    tiny_tokenizer.save_pretrained(lm_dir)
    train = [
        _utterance(0, "a lovely day at the park!", "joy", "positive"),
        _utterance(1, "yes, a lovely cat.", "joy", "positive"),
        _utterance(2, "it was a hard week.", "sadness", "negative"),
        _utterance(3, "sorry, a hard week.", "sadness", "negative"),
    ]
    head, report = LMRewardModel.fit(lm, tiny_tokenizer, train, train, epochs=20)
    head.save(tmp_path / "head", lm_name=str(lm_dir), report=report)
    return lm_dir, tmp_path / "head"


def _last_json(out: str) -> dict:
    return json.loads(out.strip().splitlines()[-1])


def _scalars(path: Path, entity: str) -> list[float]:
    values: list[float] = []
    for chunk in rc.RrdReader(path).store().stream().filter(is_static=False).to_chunks():
        if chunk.entity_path != entity:
            continue
        for row in chunk.to_record_batch().to_pylist():
            for key, value in row.items():
                if key.endswith("Scalars:scalars") and value is not None:
                    values.extend(value)
    return values


def test_train_resume_and_eval_on_a_tiny_model(tmp_path: Path, tiny_dirs, capsys) -> None:
    lm_dir, head = tiny_dirs
    out = tmp_path / "run"
    common = ["--lm", str(lm_dir), "--reward", f"lm:{head}", "--out", str(out), "--batch", "4"]
    common += ["--epochs", "1", "--response-length", "6", "--no-progress", "--json"]
    assert main(["policy", "train", "--steps", "2", "--save-every", "1", *common]) == 0
    first = _last_json(capsys.readouterr().out)
    assert first["steps"] == 2 and first["verb"] == "policy train"
    for name in ("checkpoint.json", "train.png", "train.rrd", "policy/config.json"):
        assert (out / name).is_file(), name

    assert main(["policy", "train", "--steps", "3", "--resume", *common]) == 0
    resumed = _last_json(capsys.readouterr().out)
    assert resumed["steps"] == 3 and resumed["steps_this_run"] == 1
    assert len(_scalars(out / "train.rrd", "/ppo/kl")) == 3

    args = ["policy", "eval", "--model", str(out), "--n", "6", "--batch", "3", "--json"]
    assert main(args) == 0
    summary = _last_json(capsys.readouterr().out)
    assert summary["n"] == 6
    for key in ("mean_reward", "ref_mean_reward", "kl", "reward_gain"):
        assert isinstance(summary[key], float), key
    assert math.isfinite(summary["kl"]) and summary["kl"] != 0.0
    assert {"user", "policy", "reference"} <= set(summary["samples"][0])


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--steps", "0"], "--steps 0"),
        (["--batch", "4", "--minibatches", "8"], "--minibatches 8"),
        (["--contexts", "imdb"], "--contexts 'imdb'"),
        (["--kl-target", "-1"], "--kl-target -1"),
        (["--reward", "vibes"], "--reward 'vibes'"),
        (["--kl", "adaptive", "--beta", "0"], "adaptive beta"),
        (["--kl-horizon", "10000"], "--kl-horizon-updates 625"),
        (["--kl-horizon-updates", "0"], "--kl-horizon-updates 0.0"),
        (["--kl-horizon-updates", "nan"], "--kl-horizon-updates nan"),
    ],
)
def test_train_rejects_bad_arguments(tmp_path: Path, capsys, argv, message) -> None:
    assert main(["policy", "train", "--out", str(tmp_path / "o"), *argv]) == 2
    assert message in capsys.readouterr().err


def test_resume_without_a_checkpoint_and_overwrite_are_refused(tmp_path: Path, capsys) -> None:
    assert main(["policy", "train", "--out", str(tmp_path), "--resume"]) == 3
    assert "not a PPO checkpoint" in capsys.readouterr().err
    (tmp_path / "checkpoint.json").write_text("{}")
    assert main(["policy", "train", "--out", str(tmp_path)]) == 2
    assert "pass --resume" in capsys.readouterr().err


def test_eval_rejects_a_directory_that_is_no_model(tmp_path: Path, capsys) -> None:
    assert main(["policy", "eval", "--model", str(tmp_path)]) == 2
    assert "neither a `policy train` output" in capsys.readouterr().err
    assert main(["policy", "eval", "--model", str(tmp_path), "--n", "0"]) == 2
    assert "--n 0" in capsys.readouterr().err


def test_whole_reply_is_recorded_in_the_checkpoint_and_its_command(
    tmp_path: Path, tiny_dirs, capsys
) -> None:
    lm_dir, head = tiny_dirs
    out = tmp_path / "run"
    argv = ["policy", "train", "--lm", str(lm_dir), "--reward", f"lm:{head}"]
    argv += ["--batch", "2", "--epochs", "1", "--steps", "1", "--no-progress", "--json"]
    whole = ["--whole-reply", "--response-length", "5"]
    assert main([*argv, "--out", str(out), *whole]) == 0
    meta = json.loads((out / "checkpoint.json").read_text())
    assert meta["config"]["stop_at_sentence_end"] is False
    assert meta["config"]["response_length"] == 5
    assert "--whole-reply --response-length 5" in meta["command"]
    assert main([*argv, "--out", str(tmp_path / "plain")]) == 0
    capsys.readouterr()
    plain = json.loads((tmp_path / "plain" / "checkpoint.json").read_text())
    assert plain["config"]["stop_at_sentence_end"] is True
    assert "--whole-reply" not in plain["command"]
    assert plain["config"]["kl_horizon_updates"] == 10.0
    assert "--kl adaptive --beta 0.15 --kl-target 6.0 --kl-horizon-updates 10" in plain["command"]
    card = (tmp_path / "plain" / "MODEL_CARD.md").read_text()
    assert "KL penalty: adaptive: beta from 0.15 towards a KL of 6 nats" in card
    assert "horizon 10 PPO updates" in card


def test_resume_converts_a_checkpoint_saved_with_an_episode_horizon(
    tmp_path: Path, tiny_dirs, capsys
) -> None:
    lm_dir, head = tiny_dirs
    out = tmp_path / "run"
    common = ["--lm", str(lm_dir), "--reward", f"lm:{head}", "--out", str(out), "--batch", "4"]
    common += ["--epochs", "1", "--response-length", "6", "--no-progress", "--json"]
    assert main(["policy", "train", "--steps", "1", "--kl-horizon-updates", "25", *common]) == 0
    capsys.readouterr()
    meta = json.loads((out / "checkpoint.json").read_text())
    del meta["config"]["kl_horizon_updates"]
    meta["config"]["kl_horizon"] = 100.0  # episodes, as saved before: 25 updates of 4
    (out / "checkpoint.json").write_text(json.dumps(meta))
    state = torch.load(out / "trainer.pt", weights_only=True)
    state["kl_controller"]["horizon"] = state["kl_controller"].pop("horizon_updates") * 4
    torch.save(state, out / "trainer.pt")

    assert main(["policy", "train", "--steps", "2", "--resume", *common]) == 0
    printed = capsys.readouterr().out
    assert "KL horizon of 100 episodes to 25 PPO updates" in printed
    assert _last_json(printed)["steps"] == 2
    resaved = json.loads((out / "checkpoint.json").read_text())
    assert resaved["config"]["kl_horizon_updates"] == 25.0
    assert "kl_horizon" not in resaved["config"]
