"""Dialogue-quality metrics: is what the robot says fluent, on point and in tune with the person?

Pure functions over texts, embeddings and emotion probabilities, so each has a
hand-checkable answer; the models that produce the inputs (a judge LM, the MiniLM
text model) are passed in. `benchmarks/bench_dialogue.py` reports them per policy
beside the corpus's human-written replies, and the GPT policy's coherence ranking
term (`pepper_app.policy.coherence`) uses `stance` and `congruent`.

- fluency: per-token perplexity of each reply under a judge LM, given the user's
  utterance as context (`judge_perplexity`): exp of the mean negative log-likelihood
  over all reply tokens of the set (token-weighted, the end-of-reply token included).
- relevance: mean cosine similarity between each utterance and its reply, against
  the same for the replies re-paired with other utterances (`relevance`); the margin
  is what the reply's fit to this utterance adds over a reply to any utterance.
- emotional congruence: a reply's stance (`stance`) is sympathy, cheer, mixed or
  neutral, read first from explicit phrases (`SYMPATHY_PHRASES`, `CHEER_PHRASES`;
  both present = mixed), else from the text emotion model's probabilities for the
  reply: negative emotions (anger, sadness, disgust, fear) >= `STANCE_THRESHOLD`
  = sympathy, joy + surprise >= `STANCE_THRESHOLD` = cheer, otherwise neutral.
  `congruent` then applies the rules: to joy or surprise, no sympathy and no mixed
  stance; to anger, sadness, disgust or fear, no cheer and no mixed stance; to a
  neutral remark, no sympathy and no mixed stance.
- variety: distinct-n (unique n-grams / all n-grams over the set) and repetition
  (share of replies that repeat an earlier reply of the set word for word).
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from pepper_app.core.affect_types import EMOTIONS

Stance = Literal["sympathy", "cheer", "mixed", "neutral"]
STANCE_THRESHOLD = 0.6
NEGATIVE_EMOTIONS: frozenset[str] = frozenset({"anger", "sadness", "disgust", "fear"})
POSITIVE_EMOTIONS: frozenset[str] = frozenset({"joy", "surprise"})

SYMPATHY_PHRASES: tuple[str, ...] = (
    "sorry",
    "sounds hard",
    "sounds difficult",
    "sounds tough",
    "must be tough",
    "must be hard",
    "must be difficult",
    "that's sad",
    "that is sad",
    "oh no",
    "oh dear",
    "frustrating",
    "annoys you",
    "annoying",
    "you're upset",
    "not fair",
    "cross too",
    "worrying",
    "sounds scary",
    "sounds frightening",
    "doesn't sound nice",
    "poor you",
    "that's awful",
    "sounds awful",
    "sounds terrible",
    "feel better",
    "gets better",
    "i can see why",
    "i can imagine",
    "don't worry",
    "it's okay to",
)
CHEER_PHRASES: tuple[str, ...] = (
    "wonderful",
    "fantastic",
    "great to hear",
    "sounds great",
    "that's great",
    "happy for you",
    "how lovely",
    "how nice",
    "brilliant",
    "amazing",
    "awesome",
    "congratulations",
    "yay",
    "made me smile",
    "how exciting",
    "so exciting",
    "what fun",
    "hooray",
    "delighted",
)

_WORD = re.compile(r"[a-z0-9']+")


def _phrase_hit(text: str, phrases: Sequence[str]) -> bool:
    return any(re.search(r"\b" + re.escape(p) + r"\b", text) for p in phrases)


def stance(text: str, probs: Sequence[float] | None = None) -> Stance:
    """The reply's stance: explicit phrases first, else the emotion model's reading.

    Args:
        text: the reply.
        probs: the text emotion model's probabilities for the reply, in `EMOTIONS`
            order; None reads phrases only.

    Returns:
        "mixed" when it has both sympathy and cheer phrases, "sympathy" or "cheer"
        for one kind, else the model's reading (see the module docstring).
    """
    lowered = text.lower().replace("’", "'")
    sympathy = _phrase_hit(lowered, SYMPATHY_PHRASES)
    cheer = _phrase_hit(lowered, CHEER_PHRASES)
    if sympathy and cheer:
        return "mixed"
    if sympathy:
        return "sympathy"
    if cheer:
        return "cheer"
    if probs is None:
        return "neutral"
    if len(probs) != len(EMOTIONS):
        raise ValueError(f"stance: expected {len(EMOTIONS)} probabilities, got {len(probs)}")
    by_name = dict(zip(EMOTIONS, probs, strict=True))
    if sum(by_name[e] for e in NEGATIVE_EMOTIONS) >= STANCE_THRESHOLD:
        return "sympathy"
    if sum(by_name[e] for e in POSITIVE_EMOTIONS) >= STANCE_THRESHOLD:
        return "cheer"
    return "neutral"


def congruent(user_emotion: str, reply_stance: Stance) -> bool:
    """Whether a reply of `reply_stance` fits a person feeling `user_emotion`.

    Raises:
        ValueError: `user_emotion` is not one of `EMOTIONS`.
    """
    if user_emotion not in EMOTIONS:
        raise ValueError(f"emotion {user_emotion!r} is not one of {', '.join(EMOTIONS)}")
    if reply_stance == "mixed":
        return False
    if user_emotion in NEGATIVE_EMOTIONS:
        return reply_stance != "cheer"
    return reply_stance != "sympathy"


def _words(text: str) -> list[str]:
    return _WORD.findall(text.lower().replace("’", "'"))


def distinct_n(texts: Sequence[str], n: int = 2) -> float:
    """Unique word n-grams over all word n-grams of the set (0.0 when there are none)."""
    if n < 1:
        raise ValueError(f"distinct_n: n must be >= 1, got {n}")
    grams = [
        tuple(words[i : i + n]) for words in map(_words, texts) for i in range(len(words) - n + 1)
    ]
    return len(set(grams)) / len(grams) if grams else 0.0


def repetition(texts: Sequence[str]) -> float:
    """Share of replies whose words repeat an earlier reply of the set exactly."""
    seen: set[tuple[str, ...]] = set()
    repeats = 0
    for text in texts:
        key = tuple(_words(text))
        repeats += key in seen
        seen.add(key)
    return repeats / len(texts) if texts else 0.0


@dataclass(frozen=True)
class Relevance:
    """Mean utterance/reply cosine for the true pairs, for re-paired ones, and the gap."""

    paired: float
    shuffled: float

    @property
    def margin(self) -> float:
        return self.paired - self.shuffled


def _unit(rows: np.ndarray) -> np.ndarray:
    norms = np.linalg.norm(rows, axis=1, keepdims=True)
    return np.asarray(rows / np.where(norms == 0.0, 1.0, norms), dtype=np.float64)


def relevance(utterances: np.ndarray, replies: np.ndarray, *, seed: int = 0) -> Relevance:
    """Cosine of each utterance with its reply, and with a reply to another utterance.

    The re-pairing is a seeded random cycle (no reply keeps its own utterance).

    Args:
        utterances: (n, d) embeddings of the user's utterances.
        replies: (n, d) embeddings of the replies, row i answering utterance i.
        seed: seeds the re-pairing.

    Raises:
        ValueError: the shapes differ or there are fewer than two pairs.
    """
    if utterances.shape != replies.shape or utterances.ndim != 2:
        raise ValueError(f"relevance: shapes {utterances.shape} and {replies.shape} differ")
    n = utterances.shape[0]
    if n < 2:
        raise ValueError("relevance: at least two pairs are needed to re-pair them")
    u, r = _unit(utterances), _unit(replies)
    order = np.random.default_rng(seed).permutation(n)
    other = np.empty(n, dtype=np.int64)
    other[order] = np.roll(order, -1)
    paired = float(np.mean(np.sum(u * r, axis=1)))
    shuffled = float(np.mean(np.sum(u * r[other], axis=1)))
    return Relevance(paired=paired, shuffled=shuffled)


def judge_pairs(tokenizer: Any, user: str, reply: str, system: str) -> tuple[list[int], list[int]]:
    r"""(context ids, reply ids) for scoring `reply` to `user` under a judge LM.

    A tokenizer with a chat template gets `system` and `user` as chat turns and the
    assistant's header as context, the reply and the end-of-turn text as the scored
    part; one without gets "User: ...\nRobot:" and the reply plus eos.
    """
    template = getattr(tokenizer, "chat_template", None)
    if template:
        messages = [{"role": "system", "content": system}, {"role": "user", "content": user}]
        context = tokenizer.apply_chat_template(
            messages, tokenize=False, add_generation_prompt=True
        )
        full = tokenizer.apply_chat_template(
            [*messages, {"role": "assistant", "content": reply}], tokenize=False
        )
        scored = full[len(context) :] if full.startswith(context) else reply
    else:
        context = f"User: {user}\nRobot:"
        scored = f" {reply}{tokenizer.eos_token or ''}"
    context_ids = tokenizer(context, add_special_tokens=False)["input_ids"]
    reply_ids = tokenizer(scored.rstrip("\n"), add_special_tokens=False)["input_ids"]
    return list(context_ids), list(reply_ids)


def judge_perplexity(
    model: Any,
    tokenizer: Any,
    users: Sequence[str],
    replies: Sequence[str],
    *,
    system: str = "You are Pepper, a friendly robot making small talk.",
    batch_size: int = 16,
) -> float:
    """Per-token perplexity of `replies` (each given its user utterance) under `model`.

    Args:
        model: a causal LM (transformers) on CPU or GPU, in eval mode.
        tokenizer: its tokenizer.
        users: the user utterances, one per reply.
        replies: the replies to score, pairwise with `users`.
        system: the judge's system turn when its tokenizer has a chat template.
        batch_size: pairs per forward pass.

    Returns:
        exp(total NLL of the reply tokens / their count), in nats per token.

    Raises:
        ValueError: the two lists differ in length or are empty.
    """
    import torch

    if len(users) != len(replies) or not replies:
        raise ValueError(f"judge_perplexity: {len(users)} utterances for {len(replies)} replies")
    device = next(model.parameters()).device
    pad = tokenizer.pad_token_id if tokenizer.pad_token_id is not None else 0
    rows = [judge_pairs(tokenizer, u, r, system) for u, r in zip(users, replies, strict=True)]
    total_nll, total_tokens = 0.0, 0
    for start in range(0, len(rows), batch_size):
        batch = rows[start : start + batch_size]
        width = max(len(c) + len(r) for c, r in batch)
        ids = torch.full((len(batch), width), pad, dtype=torch.long)
        mask = torch.zeros((len(batch), width), dtype=torch.long)
        labels = torch.full((len(batch), width), -100, dtype=torch.long)
        for i, (context, reply) in enumerate(batch):
            seq = context + reply
            ids[i, : len(seq)] = torch.tensor(seq)
            mask[i, : len(seq)] = 1
            labels[i, len(context) : len(seq)] = torch.tensor(reply)
        with torch.no_grad():
            logits = model(input_ids=ids.to(device), attention_mask=mask.to(device)).logits
        logp = torch.log_softmax(logits[:, :-1].float(), dim=-1).cpu()
        target = labels[:, 1:]
        keep = target != -100
        picked = logp.gather(-1, target.clamp(min=0).unsqueeze(-1)).squeeze(-1)
        total_nll -= float(picked[keep].sum())
        total_tokens += int(keep.sum())
    return math.exp(total_nll / max(1, total_tokens))


def percentile(values: Sequence[float], q: float) -> float:
    """The q-th percentile (0..100, linear interpolation); nan for no values."""
    if not values:
        return float("nan")
    return float(np.percentile(np.asarray(values, dtype=np.float64), q))
