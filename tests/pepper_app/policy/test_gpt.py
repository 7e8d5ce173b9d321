"""The GPT policy: prompt, pad-free sampling, truncation, seeds, candidates, learning."""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from pepper_app.core.affect_types import EMOTIONS, Affect, FusedAffect
from pepper_app.core.dialogue import DialogueTurn, PolicyContext
from pepper_app.policy.config import PolicyConfig
from pepper_app.policy.corpus import generate_corpus, load_corpus, write_corpus
from pepper_app.policy.gpt import GptPolicy, user_slug
from pepper_app.policy.lm import LMLoadError, load_lm
from pepper_app.policy.preference import PREFERENCE_FILE
from pepper_app.policy.prompting import ROBOT, emotion_tag, truncate_response
from pepper_app.training.pretrain import PretrainConfig, pretrain

TINY = PretrainConfig(
    steps=40,
    batch_size=16,
    lr=3e-3,
    warmup_steps=2,
    vocab_size=400,
    n_layer=1,
    n_embd=64,
    n_head=2,
    n_positions=128,
    threads=1,
)


@pytest.fixture(scope="module")
def tiny_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("gpt")
    exchanges = [
        replace(e, split="held_out" if i % 10 == 0 else "train")
        for i, e in enumerate(generate_corpus(300, seed=4))
    ]
    write_corpus(root / "corpus.jsonl", exchanges)
    pretrain(root / "corpus.jsonl", root / "model", TINY, progress=False)
    return root / "model"


def _affect(emotion: str, confidence: float = 0.9) -> FusedAffect:
    probs = tuple(1.0 if e == emotion else 0.0 for e in EMOTIONS)
    return FusedAffect(fused=Affect(probs, 0.5, 0.5, confidence))


def _ctx(text: str = "I just adopted a puppy!", user: str = "alice", **kw: object) -> PolicyContext:
    return PolicyContext(user_id=user, topic="pets", user_text=text, **kw)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("raw", "expected"),
    [
        ("That sounds lovely! What is his na", "That sounds lovely!"),
        (" Nice.\nUser: thanks", "Nice."),
        ("Great! Really? Yes. And th", "Great! Really? Yes."),
        ("Sure thing", "Sure thing"),
        ("Wow... that's a lot Robot: more", "Wow..."),
        ('He said "hi." Then', 'He said "hi."'),
        ("", ""),
        ("  \n  ", ""),
    ],
)
def test_truncation_at_a_sentence_end(raw: str, expected: str) -> None:
    assert truncate_response(raw) == expected


def test_emotion_tag_ignores_unconfident_fusion() -> None:
    assert emotion_tag(None) == "neutral"
    assert emotion_tag(_affect("sadness")) == "sadness"
    assert emotion_tag(_affect("sadness", confidence=0.05)) == "neutral"


def test_respond_builds_the_prompt_and_names_its_source(tiny_dir: Path) -> None:
    policy = GptPolicy(load_lm(tiny_dir, device="cpu"), seed=0, personalise=False)
    history = (DialogueTurn("robot", "Do you have a pet?"),)
    response = policy.respond(_ctx(history=history, affect=_affect("joy")))
    assert response.source == "gpt"
    assert response.query.splitlines() == [
        "[topic: pets] [mood: joy]",
        "Robot: Do you have a pet?",
        "User: I just adopted a puppy!",
        ROBOT,
    ]
    assert response.latency_s > 0.0
    assert "\n" not in response.text
    assert response.predicted_reward is None


def test_the_pad_token_is_never_sampled(tiny_dir: Path) -> None:
    lm = load_lm(tiny_dir, device="cpu")
    pad = lm.tokenizer.pad_token_id
    with torch.no_grad():
        # Make pad by far the most likely next token everywhere: the hidden state the
        # head sees becomes a large multiple of pad's (tied) embedding.
        wte = lm.model.transformer.wte.weight
        wte[pad] = 10.0 * wte[pad] / wte[pad].norm()
        lm.model.transformer.ln_f.weight.zero_()
        lm.model.transformer.ln_f.bias.copy_(5.0 * wte[pad])
    policy = GptPolicy(lm, seed=0, personalise=False)
    _, ids = policy.prompt_ids(_ctx())
    logits = lm.model(input_ids=torch.tensor([ids])).logits[0, -1]
    assert torch.softmax(logits, dim=-1)[pad] > 0.99
    rows = policy.sample_ids(ids, 8)
    assert rows and all(pad not in row for row in rows)
    assert sum(len(row) for row in rows) > 0


def test_candidates_share_one_prompt_pass_and_decode_as_without_a_cache(tiny_dir: Path) -> None:
    """The prompt runs once and its cache is copied to every row: the logits of the first
    decoding step must be those of a plain forward pass over prompt + that row's token."""
    lm = load_lm(tiny_dir, device="cpu")
    policy = GptPolicy(lm, seed=3, personalise=False)
    _, ids = policy.prompt_ids(_ctx())
    seen: list[torch.Tensor] = []
    hook = lm.model.register_forward_hook(
        lambda _m, _a, out: seen.append(out.logits[:, -1].detach().clone())
    )
    try:
        rows = policy.sample_ids(ids, 4)
    finally:
        hook.remove()
    assert seen[0].shape[0] == 1 and len(seen) >= 2  # one prompt pass, then decoding
    assert len({tuple(r) for r in rows}) > 1  # four samples, not one copied
    assert any(rows)
    with torch.no_grad():
        for j, row in enumerate(rows):
            if not row:
                continue
            plain = lm.model(input_ids=torch.tensor([[*ids, row[0]]])).logits[0, -1]
            assert torch.allclose(seen[1][j], plain, atol=1e-4), j


def test_same_seed_same_responses(tiny_dir: Path) -> None:
    lm = load_lm(tiny_dir, device="cpu")
    contexts = [_ctx(t) for t in ("My cat is sick.", "I love my dog!", "I have a rabbit.")]
    policies = [GptPolicy(lm, seed=s, personalise=False) for s in (7, 7, 8)]
    runs = [[p.respond(ctx).text for ctx in contexts * 3] for p in policies]
    assert runs[0] == runs[1]
    assert runs[0] != runs[2]


def test_candidates_are_ranked_by_the_scorer(tiny_dir: Path) -> None:
    seen: list[list[str]] = []

    def longest(texts: list[str]) -> list[float]:
        seen.append(list(texts))
        return [float(len(t)) for t in texts]

    lm = load_lm(tiny_dir, device="cpu")
    policy = GptPolicy(lm, seed=1, candidates=6, scorer=longest, personalise=False)
    response = policy.respond(_ctx())
    assert len(seen) == 1 and 1 <= len(seen[0]) <= 6
    assert response.text == max(seen[0], key=len)
    assert response.predicted_reward == float(len(response.text))
    assert response.extras["candidates"] == len(seen[0])
    scores = [s for _, s in response.alternatives]
    assert scores == sorted(scores, reverse=True)
    assert all(s is not None and s <= len(response.text) for s in scores)
    assert {t for t, _ in response.alternatives} == set(seen[0]) - {response.text}


def test_long_histories_are_cut_to_fit_the_context(tiny_dir: Path) -> None:
    policy = GptPolicy(load_lm(tiny_dir, device="cpu"), seed=0, personalise=False)
    long_turn = "I really love talking about my pets and my garden and my family. " * 4
    history = tuple(DialogueTurn("user" if i % 2 else "robot", long_turn) for i in range(12))
    prompt, ids = policy.prompt_ids(_ctx(history=history))
    assert len(ids) <= 128 - policy.max_new_tokens
    assert prompt.endswith(ROBOT)
    assert policy.respond(_ctx(history=history)).source == "gpt"


def test_learning_is_per_user_and_survives_save_and_load(tiny_dir: Path, tmp_path: Path) -> None:
    pytest.importorskip("pepper_app.policy.online")
    lm = load_lm(tiny_dir, device="cpu")
    base = {k: v.clone() for k, v in lm.model.state_dict().items()}
    policy = GptPolicy(lm, seed=0, users_dir=tmp_path / "users")
    stats = []
    for i in range(8):
        ctx = _ctx(f"I walk my dog {i} times a day.")
        stats.append(policy.learn(ctx, policy.respond(ctx), score=1.0 if i % 2 else -1.0))
    assert [s.updated for s in stats] == [False] * 7 + [True]
    assert stats[-1].buffer_size == 8
    policy.save_user("alice")
    assert (tmp_path / "users" / user_slug("alice")).is_dir()

    def changed() -> bool:
        state = policy.lm.model.state_dict()
        return any(not torch.equal(state[k], v) for k, v in base.items() if k in state)

    assert changed()
    alice = {k: v.clone() for k, v in policy.lm.model.state_dict().items()}
    policy.load_user("bob")
    assert not changed()
    assert policy.respond(_ctx(user="bob")).source == "gpt"
    policy.load_user("alice")
    state = policy.lm.model.state_dict()
    assert all(torch.equal(state[k], v) for k, v in alice.items())


def test_rules_about_what_learn_ignores(tiny_dir: Path) -> None:
    policy = GptPolicy(load_lm(tiny_dir, device="cpu"), seed=0, personalise=False)
    ctx = _ctx()
    assert not policy.learn(ctx, policy.respond(ctx), 1.0).updated


def test_from_config_samples_a_small_lm_with_one_thread(tiny_dir: Path) -> None:
    before = torch.get_num_threads()
    try:
        torch.set_num_threads(2)
        GptPolicy.from_config(PolicyConfig(lm=str(tiny_dir), device="cpu"), seed=0)
        assert torch.get_num_threads() == 1
    finally:
        torch.set_num_threads(before)


def test_from_config_rejects_a_missing_model(tmp_path: Path) -> None:
    with pytest.raises(LMLoadError, match="no such model directory"):
        GptPolicy.from_config(PolicyConfig(kind="gpt", lm=str(tmp_path / "nope")), seed=0)


_WORD = re.compile(r"[A-Za-z']+")


def test_the_embedded_model_writes_english() -> None:
    policy = GptPolicy.from_config(PolicyConfig(kind="gpt", device="cpu"), seed=0)
    vocabulary = {w.lower() for e in load_corpus() for w in _WORD.findall(f"{e.user} {e.robot}")}
    contexts = [
        PolicyContext(
            "u", "travel", "I just got back from Rome and it was amazing!", affect=_affect("joy")
        ),
        PolicyContext("u", "work", "I lost my job last week.", affect=_affect("sadness")),
        PolicyContext("u", "music", "I play the guitar sometimes."),
        PolicyContext(
            "u", "weather", "The storm last night kept me awake.", affect=_affect("fear")
        ),
    ]
    texts = [policy.respond(ctx).text for ctx in contexts * 2]
    assert all(texts), texts
    assert sum(t[-1] in ".!?" for t in texts) >= 6, texts
    words = [w.lower() for t in texts for w in _WORD.findall(t)]
    assert len(words) >= 16
    assert sum(w in vocabulary for w in words) / len(words) > 0.9


def test_the_factory_and_run_lm_flag_reach_the_gpt_policy(tiny_dir: Path, tmp_path: Path) -> None:
    from pepper_app.cli.main import main
    from pepper_app.policy.factory import build_policy

    policy = build_policy(PolicyConfig(lm=str(tiny_dir)), seed=0, user_id="u")
    assert isinstance(policy, GptPolicy) and policy.lm.name == str(tiny_dir)
    # A generous deadline: the point is which policy answers, not how fast a busy CI box is.
    config = tmp_path / "slow_ok.toml"
    config.write_text("[policy]\ndeadline_ms = 5000\n", encoding="utf-8")
    argv = ["run", "--backend", "sim", "--turns", "2", "--seed", "1", "--config", str(config)]
    argv += ["--db", str(tmp_path / "s.sqlite"), "--no-record", "--quiet", "--lm", str(tiny_dir)]
    assert main(argv) == 0
    from pepper_app.record.store import SessionStore

    store = SessionStore(tmp_path / "s.sqlite")
    try:
        (session,) = store.list_sessions()
        assert {t.response_source for t in store.turns(session.id)} <= {"gpt", "rules"}
        assert any(t.response_source == "gpt" for t in store.turns(session.id))
    finally:
        store.close()
    assert main([*argv[:-2], "--lm", str(tmp_path / "missing"), "--quiet"]) == LMLoadError.exit_code


def test_a_session_shares_its_text_model_with_the_ranking(tiny_dir: Path, tmp_path: Path) -> None:
    from pepper_app.session.app_config import AppConfig
    from pepper_app.session.assembly import NO_RECORD, LaunchOptions, open_session

    config = AppConfig(policy=PolicyConfig(lm=str(tiny_dir), candidates=2))
    options = LaunchOptions(backend="sim", record=NO_RECORD, db=tmp_path / "s.sqlite")
    with open_session(config, options) as runtime:
        policy = runtime.services.policy
        assert isinstance(policy, GptPolicy) and policy.scorer is not None
        text_model = runtime.services.estimator.text_model  # type: ignore[attr-defined]
        assert policy.scorer.__self__.model is text_model  # type: ignore[attr-defined]


def _fake_embed(texts: Sequence[str]) -> np.ndarray:
    """Deterministic 'embedding': whether a text has '!' and its length (a real function;
    the preference model reads nothing but the embedding, so length must be in it at a
    scale its ridge does not shrink away)."""
    return np.array([[float("!" in t), len(t) / 10.0] for t in texts])


def test_the_gpt_policy_ranks_by_preference_once_ready(tiny_dir: Path, tmp_path: Path) -> None:
    lm = load_lm(tiny_dir, device="cpu")
    policy = GptPolicy(
        lm,
        seed=3,
        candidates=6,
        scorer=lambda texts: [float(len(t)) for t in texts],
        users_dir=tmp_path / "users",
        embed=_fake_embed,
    )
    assert policy.preference is not None
    ctx = _ctx("I have a cat.", user="ann")
    first = policy.respond(ctx)
    assert first.extras["ranked_by_preference"] == 0.0
    for i in range(6):
        response = policy.respond(ctx)
        # This person dislikes long responses: the shorter, the better.
        policy.learn(ctx, response, score=-len(response.text) / 50.0 + 0.01 * i)
    assert policy.preference.ready
    ranked: list[list[str]] = []
    predict = policy.preference.predict

    def recording(texts: Sequence[str]) -> list[float]:
        ranked.append(list(texts))
        return predict(texts)

    policy.preference.predict = recording  # type: ignore[method-assign]
    picked = policy.respond(ctx)
    assert picked.extras["ranked_by_preference"] == 1.0
    (candidates,) = ranked
    predicted = predict(candidates)
    assert picked.text == candidates[predicted.index(max(predicted))]
    assert picked.predicted_reward == pytest.approx(max(predicted))
    # The global scorer would have spoken the longest; this person's taste is the opposite.
    assert len(picked.text) == min(len(t) for t in candidates) or len(set(candidates)) == 1
    policy.save_user("ann")
    assert (tmp_path / "users" / user_slug("ann") / PREFERENCE_FILE).is_file()
    policy.load_user("bob")
    assert not policy.preference.ready
    policy.load_user("ann")
    assert policy.preference.ready and policy.preference.n == 6


def test_for_user_copies_share_the_base_model_until_they_learn(
    tiny_dir: Path, tmp_path: Path
) -> None:
    pytest.importorskip("pepper_app.policy.online")
    template = GptPolicy(load_lm(tiny_dir, device="cpu"), seed=0, users_dir=tmp_path / "users")
    shared = template.base_model
    before = {k: v.clone() for k, v in shared.state_dict().items()}
    ann, bob = template.for_user("ann"), template.for_user("bob")
    assert ann.samples_from(shared) and bob.samples_from(shared)
    assert ann.users_dir() == bob.users_dir() == template.users_dir()
    ctx = _ctx(user="ann")
    for i in range(8):
        ann.learn(ctx, ann.respond(ctx), score=1.0 if i % 2 else -1.0)
    assert ann.learner is not None and not ann.samples_from(shared)
    assert bob.samples_from(shared) and bob.learner is None
    assert all(torch.equal(shared.state_dict()[k], v) for k, v in before.items())
    ann.save_user("ann")
    again = template.for_user("ann")  # what ann saved is restored, on a model of its own
    assert again.learner is not None and not again.samples_from(shared)


def test_a_batch_draw_then_respond_is_reseed_then_respond(tiny_dir: Path) -> None:
    lm = load_lm(tiny_dir, device="cpu")
    template = GptPolicy(
        lm, seed=0, candidates=3, scorer=lambda t: [float(len(x)) for x in t], personalise=False
    )
    policies = [template.for_user(u) for u in ("ann", "bob", "cy")]
    texts = ("My cat is sick.", "I love my dog!", "I have a rabbit.", "Fish are quiet.")
    # The same policy twice in one batch: each request has its own seed.
    requests = [(policies[i % 3], _ctx(t, user=f"u{i % 3}"), 40 + i) for i, t in enumerate(texts)]

    def turn(policy: GptPolicy, response: str) -> tuple[str, list[str]]:
        return response, policy.sample([1, 2, 3], 2)  # and where the sampler went on from

    expected = []
    for policy, ctx, seed in requests:
        policy.reseed(seed)
        expected.append(turn(policy, policy.respond(ctx).text))
    draws = GptPolicy.draw_batch(requests)
    got = [turn(p, p.respond(c, d).text) for (p, c, _), d in zip(requests, draws, strict=True)]
    assert got == expected
    assert len({text for text, _ in expected}) > 1
    elsewhere = GptPolicy(load_lm(tiny_dir, device="cpu"), seed=0, personalise=False)
    with pytest.raises(ValueError, match="one model"):
        GptPolicy.draw_batch([*requests[:1], (elsewhere, _ctx(), 1)])
