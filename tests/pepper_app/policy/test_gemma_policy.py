"""The default base through CTranslate2: seeds, stops, the kept vocabulary, the policy on it.

Every test shares the session's converted model and engine (`conftest.gemma_lm`,
`conftest.gemma_engine`); candidates are ranked by a cheap scorer here, the
MiniLM ranking is exercised by the CLI test at the end.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from pepper_app.cli.main import main
from pepper_app.core.affect_types import EMOTIONS, Affect, FusedAffect
from pepper_app.core.dialogue import DialogueTurn, PolicyContext
from pepper_app.core.errors import ConfigError
from pepper_app.policy.config import PolicyConfig
from pepper_app.policy.ct2_engine import SUBSET_FILE, Ct2Engine, SamplingSettings
from pepper_app.policy.gpt import GptPolicy, build_engine, echoed_lines, fresh
from pepper_app.policy.lm import LMLoadError, LoadedLM, load_lm
from pepper_app.policy.prompting import FEWSHOT_PREFIX, fewshot_turn, person_label

SETTINGS = SamplingSettings(max_new_tokens=16, temperature=0.8, top_k=40, top_p=0.95)
LINES = (
    "I just got back from my grandmother's funeral.",
    "I'm so nervous about my job interview tomorrow.",
    "My daughter took her first steps today!",
)


def _affect(emotion: str) -> FusedAffect:
    probs = tuple(1.0 if e == emotion else 0.0 for e in EMOTIONS)
    return FusedAffect(fused=Affect(probs, 0.5, 0.5, 0.9))


def _ids(lm: LoadedLM, text: str) -> list[int]:
    return list(lm.tokenizer(text)["input_ids"])


@pytest.fixture(scope="module")
def policy(gemma_lm: LoadedLM, gemma_engine: Ct2Engine) -> GptPolicy:
    return GptPolicy(
        gemma_lm,
        seed=5,
        candidates=3,
        max_new_tokens=16,
        scorer=lambda texts: [-abs(len(t) - 40.0) for t in texts],
        personalise=True,
        engine=gemma_engine,
    )


def test_the_fewshot_prompt_carries_the_mood_and_the_recent_turns() -> None:
    ctx = PolicyContext(
        user_id="u",
        topic="family",
        user_text="  My grandmother   died. ",
        history=(DialogueTurn("robot", "How is your family?"), DialogueTurn("user", "Not great.")),
        affect=_affect("sadness"),
    )
    assert fewshot_turn(ctx).splitlines() == [
        "Pepper: How is your family?",
        "Person: Not great.",
        "Person (sad): My grandmother died.",
        "Pepper:",
    ]
    assert fewshot_turn(ctx, max_turns=0).startswith("Person (sad):")
    assert person_label("neutral") == "Person:"
    with pytest.raises(ValueError, match="not one of"):
        person_label("bored")
    # The examples end with a blank line so the live exchange starts a new block.
    assert FEWSHOT_PREFIX.endswith("Pepper: Wow, what news! Did you see it coming?\n\n")


def test_a_candidate_that_repeats_a_line_it_read_is_not_fresh() -> None:
    ctx = PolicyContext(
        user_id="u",
        topic="pets",
        user_text="My dog learned a new trick today, it was great!",
        history=(DialogueTurn("robot", "Do you have any pets?"),),
    )
    seen = echoed_lines(ctx)
    assert not fresh("my dog learned a new trick today -- it was great", seen)
    assert not fresh("Do you have any pets?", seen)
    assert not fresh("I'm so sorry. He was lucky to have you.", seen)  # a prompt example
    assert not fresh("", seen)
    assert fresh("What trick did he learn?", seen)


def test_a_seed_repeats_its_candidates_and_another_seed_draws_others(
    gemma_lm: LoadedLM, gemma_engine: Ct2Engine
) -> None:
    prompt = _ids(gemma_lm, FEWSHOT_PREFIX + "Person (happy): We won the cup!\nPepper:")
    first = gemma_engine.sample([prompt], 3, SETTINGS, seed=11)
    again = gemma_engine.sample([prompt], 3, SETTINGS, seed=11)
    other = gemma_engine.sample([prompt], 3, SETTINGS, seed=12)
    assert [s.ids for s in first[0]] == [s.ids for s in again[0]]
    assert [s.ids for s in first[0]] != [s.ids for s in other[0]]
    assert all(s.logprob < 0.0 for s in first[0])


def test_candidates_stop_at_a_line_break_and_within_the_budget(
    gemma_lm: LoadedLM, gemma_engine: Ct2Engine
) -> None:
    # A list invites many lines; each candidate must end at the first line break.
    prompt = _ids(gemma_lm, "Shopping list:\n- eggs\n- milk\n-")
    groups = gemma_engine.sample([prompt, prompt[:-1]], 4, SETTINGS, seed=3)
    assert [len(g) for g in groups] == [4, 4]
    stops = set(gemma_engine.stop_ids)
    for sample in (s for g in groups for s in g):
        assert len(sample.ids) <= SETTINGS.max_new_tokens
        assert not stops & set(sample.ids)
        assert "\n" not in gemma_lm.tokenizer.decode(sample.ids)


def test_the_kept_vocabulary_is_english_and_spells_what_it_lacks(
    gemma_lm: LoadedLM, gemma_engine: Ct2Engine
) -> None:
    tokenizer = gemma_lm.tokenizer
    kept = json.loads((gemma_engine.model_dir / SUBSET_FILE).read_text(encoding="utf-8"))
    assert len(kept) < len(tokenizer) // 2
    assert set(gemma_engine.stop_ids) <= set(kept) and tokenizer.eos_token_id in kept
    english = _ids(gemma_lm, "I'm so nervous about my job interview tomorrow.")
    assert set(english) <= set(kept)
    (foreign,) = tokenizer("日本語", add_special_tokens=False)["input_ids"][:1]
    assert foreign not in set(kept)
    pieces = gemma_engine.tokens([foreign])
    assert pieces and all(p in gemma_engine._known for p in pieces)
    assert tokenizer.convert_tokens_to_string(pieces) == tokenizer.decode([foreign])


def test_the_policy_answers_plain_lines_reproducibly(policy: GptPolicy) -> None:
    assert policy.uses_engine() and policy.style == "fewshot"
    replies = []
    for i, line in enumerate(LINES):
        ctx = PolicyContext(user_id="u", topic="life", user_text=line, turn_index=i)
        policy.reseed(100 + i)
        response = policy.respond(ctx)
        policy.reseed(100 + i)
        assert policy.respond(ctx).text == response.text
        assert response.source == "gpt" and response.text.strip()
        assert "\n" not in response.text and "Person" not in response.text
        assert response.query.startswith(FEWSHOT_PREFIX)
        replies.append(response.text)
    assert len(set(replies)) == len(replies)


def test_a_batch_of_one_is_the_unbatched_turn_and_batches_share_one_call(
    policy: GptPolicy,
) -> None:
    ctxs = [
        PolicyContext(user_id=f"u{i}", topic="life", user_text=line, turn_index=i)
        for i, line in enumerate(LINES)
    ]
    (alone,) = GptPolicy.draw_batch([(policy, ctxs[0], 7)])
    policy.reseed(7)
    unbatched = policy.respond(ctxs[0])
    assert policy.respond(ctxs[0], alone).text == unbatched.text
    draws = GptPolicy.draw_batch([(policy, c, 7 + i) for i, c in enumerate(ctxs)])
    assert all(1 <= len(d.texts) <= policy.candidates for d in draws)
    for ctx, draw in zip(ctxs, draws, strict=True):
        assert draw.fluency and policy.respond(ctx, draw).text in draw.texts


def test_online_learning_under_the_engine_is_the_preference_ranking(
    gemma_lm: LoadedLM, gemma_engine: Ct2Engine, tmp_path: Path
) -> None:
    learner = GptPolicy(
        gemma_lm,
        seed=1,
        candidates=2,
        max_new_tokens=8,
        scorer=lambda texts: [0.0 for _ in texts],
        users_dir=tmp_path,
        embed=lambda texts: np.asarray([[float(len(t)), 1.0] for t in texts]),
        engine=gemma_engine,
    )
    ctx = PolicyContext(user_id="ann", topic="pets", user_text="I adopted a puppy!")
    response = learner.respond(ctx)
    stats = learner.learn(ctx, response, 0.5)
    assert not stats.updated and learner.learner is None and learner.uses_engine()
    assert learner.preference is not None and learner.preference.n == 1


def test_a_bad_engine_setting_is_one_clear_error(gemma_lm: LoadedLM) -> None:
    with pytest.raises(ConfigError, match="engine"):
        PolicyConfig(engine="onnx").validate()  # type: ignore[arg-type]
    tiny = load_lm("tiny", device="cpu")
    with pytest.raises(LMLoadError, match="engine = 'ctranslate2' is available for lm"):
        build_engine(tiny, PolicyConfig(engine="ctranslate2"))
    assert build_engine(tiny, PolicyConfig()) is None
    assert build_engine(gemma_lm, PolicyConfig(engine="torch")) is None


def test_policy_respond_on_the_default_base(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.delenv("PEPPER_APP_LM")  # the default LM, as a user gets it
    lines = tmp_path / "lines.txt"
    lines.write_text("\n".join(LINES[:2]) + "\n", encoding="utf-8")
    code = main(["policy", "respond", "--input", str(lines), "--candidates", "2", "--json"])
    out = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert code == 0
    assert [o["user"] for o in out[:2]] == list(LINES[:2])
    assert all(o["source"] == "gpt" and o["response"] for o in out[:2])


def test_policy_prepare_without_the_wheel_is_one_line_and_exit_3(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    from pepper_app.policy import gemma

    monkeypatch.setattr(gemma, "PACKAGE", "gemma3_not_installed_here")
    assert main(["policy", "prepare"]) == 3
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not installed" in err[0] and err[0].startswith("pepper-app")


def test_the_policy_server_batches_concurrent_requests_into_one_engine_call(
    policy: GptPolicy,
) -> None:
    import threading
    from concurrent.futures import Future

    from pepper_app.core.dialogue import PolicyResponse
    from pepper_app.serve.batch import Batcher
    from pepper_app.serve.policy import PolicyService, UserTable

    service = PolicyService(UserTable(policy.for_user, 8), seed=5, shared_model=policy.base_model)
    service.batcher = Batcher(service, max_batch=4, max_wait_ms=500.0)
    contexts = [
        PolicyContext(user_id=f"user{i}", topic="life", user_text=line, turn_index=i)
        for i, line in enumerate(LINES)
    ]
    futures: list[Future[PolicyResponse]] = []
    barrier = threading.Barrier(len(contexts))
    lock = threading.Lock()

    def submit(ctx: PolicyContext) -> None:
        barrier.wait()
        future = service.batcher.submit(ctx)  # type: ignore[union-attr]
        with lock:
            futures.append(future)

    threads = [threading.Thread(target=submit, args=(c,)) for c in contexts]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    replies = [f.result(timeout=120) for f in futures]
    stats = service.batcher.stats()
    service.batcher.close()
    assert stats["largest_batch"] > 1, stats
    assert all(r.source == "gpt" and r.text for r in replies)


def test_policy_prepare_on_a_complete_cache_names_both_directories(
    capsys: pytest.CaptureFixture[str],
) -> None:
    assert main(["policy", "prepare"]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["lm"] == "gemma3-270m"
    assert Path(summary["ctranslate2"], "model.bin").is_file()
    assert Path(summary["transformers"], "model.safetensors").is_file()


def test_a_corrupt_cache_makes_policy_respond_fail_with_one_line(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    from pepper_app.policy import gemma

    monkeypatch.setenv(gemma.CACHE_ENV, str(tmp_path / "cache"))
    directory = gemma.model_root() / "transformers"
    directory.mkdir(parents=True)
    (directory / "config.json").write_text('{"model_type": "gemma3_text"}', encoding="utf-8")
    (directory / "model.safetensors").write_bytes(b"\x00" * 64)
    gemma.write_manifest(directory, gemma.TRANSFORMERS_FORMAT)
    lines = tmp_path / "lines.txt"
    lines.write_text("Hello there.\n", encoding="utf-8")
    assert main(["policy", "respond", "--lm", "gemma3-270m", "--input", str(lines)]) == 3
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(directory) in err[0] and "policy prepare --rebuild" in err[0]
