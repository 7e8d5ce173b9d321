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
- judge PMI: how much knowing the utterance makes a judge LM expect the reply,
  per token: for each pair, [log P(reply | utterance) - log P(reply)] / the
  reply's token count, averaged over pairs (`judge_scores`, `JudgeScores.pmi`).
  `normalised` puts a figure on the scale where the human replies re-paired with
  other utterances (`derangement`) score 0 and the human replies 1.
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


def derangement(n: int, seed: int = 0) -> np.ndarray:
    """A seeded re-pairing of n items in which none keeps its place (a random n-cycle).

    `other[i]` is the item paired with i. Raises ValueError for n < 2.
    """
    if n < 2:
        raise ValueError(f"derangement: at least two items are needed, got {n}")
    order = np.random.default_rng(seed).permutation(n)
    other = np.empty(n, dtype=np.int64)
    other[order] = np.roll(order, -1)
    return other


def normalised(value: float, shuffled: float, human: float) -> float:
    """`value` on the scale where `shuffled` is 0 and `human` is 1.

    Raises:
        ValueError: `human` equals `shuffled` (the scale has no length).
    """
    if human == shuffled:
        raise ValueError(f"normalised: human and shuffled figures are equal ({human})")
    return (value - shuffled) / (human - shuffled)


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
    other = derangement(n, seed)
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


JUDGE_SYSTEM = "You are having a friendly conversation."
JUDGE_SPEAKERS = ("Person A:", "Person B:")


@dataclass(frozen=True)
class JudgeScores:
    """Per pair: the reply's total log-probability given the utterance and alone, in nats.

    `tokens` counts the scored reply tokens (the end-of-turn marker included).
    """

    conditional: tuple[float, ...]
    unconditional: tuple[float, ...]
    tokens: tuple[int, ...]

    def pmi(self) -> float:
        """Mean over pairs of the per-token pointwise mutual information."""
        return pmi(self.conditional, self.unconditional, self.tokens)

    def perplexity(self) -> float:
        """exp(total NLL of the reply tokens given the utterance / their count)."""
        return math.exp(-sum(self.conditional) / max(1, sum(self.tokens)))

    def repaired(self, conditional: Sequence[float]) -> JudgeScores:
        """The same replies (so the same unconditional scores) under other utterances."""
        return JudgeScores(tuple(conditional), self.unconditional, self.tokens)


def pmi(
    conditional: Sequence[float], unconditional: Sequence[float], tokens: Sequence[int]
) -> float:
    """mean_i (conditional_i - unconditional_i) / tokens_i.

    Raises:
        ValueError: the sequences differ in length, are empty, or a count is < 1.
    """
    if not (len(conditional) == len(unconditional) == len(tokens)) or not tokens:
        raise ValueError(
            f"pmi: {len(conditional)} conditional, {len(unconditional)} unconditional "
            f"scores and {len(tokens)} token counts: expected as many, at least one"
        )
    if min(tokens) < 1:
        raise ValueError("pmi: every reply needs at least one scored token")
    return float(
        np.mean([(c - u) / n for c, u, n in zip(conditional, unconditional, tokens, strict=True)])
    )


def judge_rows(
    tokenizer: Any, user: str, reply: str, *, system: str = JUDGE_SYSTEM
) -> tuple[list[int], list[int], list[int]]:
    r"""(context ids with the utterance, context ids without it, reply ids) for PMI.

    A tokenizer with a chat template gets `system` then `user` as chat turns, or
    `system` alone, and the assistant's header; the reply and its end-of-turn text
    are scored. One without gets 'Person A: {user}\nPerson B:' or 'Person B:' (after
    its bos token, when it has one) and ' {reply}\n' is scored. The reply ids are the
    same in both, so the two log-probabilities compare token for token.
    """
    template = getattr(tokenizer, "chat_template", None)
    if template:
        context_ids, reply_ids = judge_pairs(tokenizer, user, reply, system)
        alone = tokenizer.apply_chat_template(
            [{"role": "system", "content": system}], tokenize=False, add_generation_prompt=True
        )
        alone_ids = list(tokenizer(alone, add_special_tokens=False)["input_ids"])
        return context_ids, alone_ids, reply_ids
    bos = [tokenizer.bos_token_id] if getattr(tokenizer, "bos_token_id", None) is not None else []
    first, second = JUDGE_SPEAKERS
    encode = lambda text: list(tokenizer(text, add_special_tokens=False)["input_ids"])  # noqa: E731
    context_ids = bos + encode(f"{first} {user}\n{second}")
    alone_ids = bos + encode(second)
    return context_ids, alone_ids, encode(f" {reply}\n")


def reply_logprobs(
    model: Any,
    rows: Sequence[tuple[Sequence[int], Sequence[int]]],
    *,
    pad_id: int = 0,
    batch_size: int = 8,
) -> list[float]:
    """Total log-probability of each row's reply ids after its context ids, under `model`.

    Rows are batched by length, right-padded; where the model's forward takes
    `logits_to_keep` (transformers causal LMs), only the positions that predict
    reply tokens get logits, which matters for a 262k-token vocabulary.

    Raises:
        ValueError: a row with an empty context or an empty reply.
    """
    import inspect

    import torch

    for context, reply in rows:
        if not context or not reply:
            raise ValueError("reply_logprobs: every row needs context ids and reply ids")
    device = next(model.parameters()).device
    keeps = "logits_to_keep" in inspect.signature(model.forward).parameters
    order = sorted(range(len(rows)), key=lambda i: (len(rows[i][0]) + len(rows[i][1]), i))
    out = [0.0] * len(rows)
    for start in range(0, len(order), batch_size):
        batch = order[start : start + batch_size]
        seqs = [list(rows[i][0]) + list(rows[i][1]) for i in batch]
        width = max(len(s) for s in seqs)
        ids = torch.full((len(batch), width), pad_id, dtype=torch.long)
        mask = torch.zeros((len(batch), width), dtype=torch.long)
        for j, seq in enumerate(seqs):
            ids[j, : len(seq)] = torch.tensor(seq)
            mask[j, : len(seq)] = 1
        # logits at position t predict token t + 1; the first reply token is predicted
        # by the last context position
        first = min(len(rows[i][0]) for i in batch) - 1
        kwargs: dict[str, Any] = {"logits_to_keep": width - first} if keeps else {}
        with torch.no_grad():
            logits = model(input_ids=ids.to(device), attention_mask=mask.to(device), **kwargs)
            logits = logits.logits.float()
        offset = width - logits.shape[1]
        for j, i in enumerate(batch):
            context, reply = rows[i]
            where = torch.arange(len(context) - 1, len(context) - 1 + len(reply)) - offset
            picked = logits[j, where.to(logits.device)]
            target = torch.tensor(list(reply), device=picked.device)
            chosen = picked.gather(-1, target.unsqueeze(-1)).squeeze(-1)
            out[i] = float((chosen - torch.logsumexp(picked, dim=-1)).sum())
    return out


def judge_scores(
    model: Any,
    tokenizer: Any,
    users: Sequence[str],
    replies: Sequence[str],
    *,
    system: str = JUDGE_SYSTEM,
    batch_size: int = 8,
) -> JudgeScores:
    """The judge's log-probabilities of each reply with and without its utterance.

    Raises:
        ValueError: the two lists differ in length or are empty.
    """
    if len(users) != len(replies) or not replies:
        raise ValueError(f"judge_scores: {len(users)} utterances for {len(replies)} replies")
    rows = [judge_rows(tokenizer, u, r, system=system) for u, r in zip(users, replies, strict=True)]
    pad = tokenizer.pad_token_id if tokenizer.pad_token_id is not None else 0
    both = [(c, r) for c, _, r in rows] + [(a, r) for _, a, r in rows]
    scores = reply_logprobs(model, both, pad_id=pad, batch_size=batch_size)
    n = len(rows)
    return JudgeScores(tuple(scores[:n]), tuple(scores[n:]), tuple(len(r) for _, _, r in rows))


def conditional_logprobs(
    model: Any,
    tokenizer: Any,
    users: Sequence[str],
    replies: Sequence[str],
    *,
    system: str = JUDGE_SYSTEM,
    batch_size: int = 8,
) -> list[float]:
    """Only the with-utterance half of `judge_scores` (for re-paired replies)."""
    rows = [judge_rows(tokenizer, u, r, system=system) for u, r in zip(users, replies, strict=True)]
    pad = tokenizer.pad_token_id if tokenizer.pad_token_id is not None else 0
    return reply_logprobs(model, [(c, r) for c, _, r in rows], pad_id=pad, batch_size=batch_size)


def percentile(values: Sequence[float], q: float) -> float:
    """The q-th percentile (0..100, linear interpolation); nan for no values."""
    if not values:
        return float("nan")
    return float(np.percentile(np.asarray(values, dtype=np.float64), q))
