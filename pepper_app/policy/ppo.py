"""PPO for a causal LM as in lm-human-preferences (Ziegler et al. 2019).

The pieces follow that paper's `train_policy.py` exactly, with one refinement taken
from TRL: a response that ends early (at a sentence end) is masked after its last
token, and the score is added at that last real token rather than at the fixed
last column.

- sampling with top_k=0, top_p=1 (temperature only), the pad token never sampled,
  so the KL estimate is honest (`pepper_app.policy.sampling`, the loop the live
  policy decodes with too);
- per-token reward -beta * (logp - ref_logp) (k1 on the sampled tokens) plus the
  score at the last token;
- a zero-initialised scalar value head on the policy trunk (one forward pass);
- GAE with gamma=1, lambda=0.95, whitened advantages;
- clipped policy and value losses, several epochs over shuffled minibatches,
  gradient-norm clipping, Adam with eps 1e-5; dropout stays off (eval mode) so the
  old and new log-probabilities agree before the first update.

`PPOTrainer.train()` is the offline loop (rollouts on contexts, a reward model on
the responses); `PPOTrainer.step(queries, responses, scores)` is the same update on
given text, used online by `OnlineLearner`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, fields
from typing import TYPE_CHECKING, Any, Literal

import torch
from torch import nn
from tqdm import tqdm

from pepper_app.core.errors import ConfigError, DataError
from pepper_app.core.tables import check_range
from pepper_app.policy.kl import (
    DEFAULT_HORIZON_UPDATES,
    AdaptiveKLController,
    FixedKLController,
    KLController,
    check_horizon,
    upgrade_state,
)
from pepper_app.policy.lm import fuse_activations
from pepper_app.policy.logprobs import token_logprobs
from pepper_app.policy.sampling import Decoding, Step, left_pad, process_logits, sample_tokens
from pepper_app.policy.value_head import ValueHead

if TYPE_CHECKING:
    from pepper_app.policy.pretrain_mix import PretrainMix
    from pepper_app.policy.reward import RewardModel

SENTENCE_ENDS: tuple[str, ...] = (".", "!", "?")
EMPTY_RESPONSE_SCORE = -1.0
"""The score of a rollout that said nothing (it ended on its first token).

lm-human-preferences' `penalty_reward_value`: the bottom of the psychological
reward's range, and no reward model is asked to read an empty text.
"""


@dataclass(frozen=True)
class PPOConfig:
    """Hyper-parameters; defaults are lm-human-preferences' except lr and the KL horizon.

    The learning rate suits tiny models; the KL horizon counts PPO updates
    (`pepper_app.policy.kl`) so that an adaptive beta moves within this project's
    short runs.
    """

    learning_rate: float = 1e-4
    batch_size: int = 16
    minibatches: int = 1
    ppo_epochs: int = 4
    response_length: int = 16
    query_length: int = 64
    temperature: float = 1.0
    kl: Literal["fixed", "adaptive"] = "adaptive"
    beta: float = 0.15
    kl_target: float = 6.0
    kl_horizon_updates: float = DEFAULT_HORIZON_UPDATES
    gamma: float = 1.0
    lam: float = 0.95
    cliprange: float = 0.2
    cliprange_value: float = 0.2
    vf_coef: float = 0.1
    max_grad_norm: float = 1.0
    adam_eps: float = 1e-5
    stop_at_sentence_end: bool = True
    stop_at_line_break: bool = True
    seed: int = 0

    def validate(self) -> None:
        where = "PPOConfig"
        check_range(where, "learning_rate", self.learning_rate, 0.0, 1.0)
        check_range(where, "batch_size", self.batch_size, 1, 4096)
        check_range(where, "minibatches", self.minibatches, 1, self.batch_size)
        check_range(where, "ppo_epochs", self.ppo_epochs, 1, 100)
        check_range(where, "response_length", self.response_length, 1, 1024)
        check_range(where, "query_length", self.query_length, 1, 8192)
        check_range(where, "temperature", self.temperature, 1e-3, 100.0)
        if self.kl not in ("fixed", "adaptive"):
            raise ConfigError(where, "kl", self.kl, "'fixed' or 'adaptive'")
        check_range(where, "beta", self.beta, 0.0, 100.0)
        check_range(where, "kl_target", self.kl_target, 1e-6, 1e6)
        check_horizon(where, "kl_horizon_updates", self.kl_horizon_updates)
        check_range(where, "gamma", self.gamma, 0.0, 1.0)
        check_range(where, "lam", self.lam, 0.0, 1.0)
        check_range(where, "cliprange", self.cliprange, 0.0, 10.0)
        check_range(where, "cliprange_value", self.cliprange_value, 0.0, 1e6)
        check_range(where, "vf_coef", self.vf_coef, 0.0, 1e3)
        check_range(where, "max_grad_norm", self.max_grad_norm, 1e-6, 1e6)

    @classmethod
    def online(cls, **overrides: Any) -> PPOConfig:
        """Per-user online steps: a small fixed beta, two epochs over the replay buffer.

        A user's score is a confidence-weighted affect reward with a small spread
        over a buffer, so the per-token KL term of the replayed (off-policy)
        samples must stay small beside it; the step must move the policy without
        collapsing it onto a few liked lines (which the safety filter then rejects
        as repetition). PPO alone does not personalise within a session, which is
        why candidates are ranked by the user's preference model
        (`pepper_app.policy.preference`) and PPO adapts the generator underneath.
        How these defaults were chosen is in CHANGELOG.md.

        Args:
            **overrides: `PPOConfig` fields that replace these defaults.
        """
        base: dict[str, Any] = {
            "kl": "fixed",
            "beta": 0.02,
            "ppo_epochs": 2,
            "minibatches": 1,
            "batch_size": 16,
            "learning_rate": 2e-4,
        }
        base.update(overrides)
        return cls(**base)

    def to_dict(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in fields(self)}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> PPOConfig:
        """The config `to_dict` gave, converting one saved with an episode horizon.

        A config saved before the KL horizon counted PPO updates holds `kl_horizon`
        in episodes; it becomes `kl_horizon_updates` = kl_horizon / batch_size, the
        same beta law (one update sees batch_size episodes).

        Raises:
            ConfigError: a field this config does not have, or both horizons given.
        """
        values = dict(data)
        if "kl_horizon" in values:
            if "kl_horizon_updates" in values:
                raise ConfigError(
                    "PPOConfig",
                    "kl_horizon",
                    values["kl_horizon"],
                    "absent beside kl_horizon_updates (episodes were replaced by updates)",
                )
            episodes = float(values.pop("kl_horizon"))
            batch = int(values.get("batch_size", cls.batch_size))
            values["kl_horizon_updates"] = episodes / max(batch, 1)
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ConfigError("PPOConfig", unknown[0], values[unknown[0]], "a PPOConfig field")
        return cls(**values)


def make_kl_controller(config: PPOConfig) -> KLController:
    """The KL controller `config.kl` names, started at `config.beta`."""
    if config.kl == "fixed":
        return FixedKLController(config.beta)
    return AdaptiveKLController(config.beta, config.kl_target, config.kl_horizon_updates)


def masked_mean(x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """The mean of `x` over the entries where `mask` is 1 (0 for an empty mask)."""
    return (x * mask).sum() / mask.sum().clamp(min=1)


def whiten(x: torch.Tensor, mask: torch.Tensor, shift_mean: bool = True) -> torch.Tensor:
    """(x - mean) / sqrt(var + 1e-8) over the masked entries (population variance)."""
    mean = masked_mean(x, mask)
    var = masked_mean((x - mean) ** 2, mask)
    out = (x - mean) * torch.rsqrt(var + 1e-8)
    if not shift_mean:
        out = out + mean
    return out * mask


def per_token_rewards(
    logprobs: torch.Tensor,
    ref_logprobs: torch.Tensor,
    mask: torch.Tensor,
    scores: torch.Tensor,
    beta: float,
) -> tuple[torch.Tensor, torch.Tensor]:
    """-beta*(logp - ref_logp) per token, the score added at each row's last real token.

    Returns (rewards, kl) with kl the per-token k1 estimate, both zero where masked.
    """
    kl = (logprobs - ref_logprobs) * mask
    rewards = -beta * kl
    last = mask.sum(dim=1).long().clamp(min=1) - 1
    rows = torch.arange(rewards.shape[0], device=rewards.device)
    rewards[rows, last] += scores.to(rewards.dtype)
    return rewards, kl


def gae(
    rewards: torch.Tensor,
    values: torch.Tensor,
    mask: torch.Tensor,
    gamma: float,
    lam: float,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Generalised advantage estimation; the value after the last token is 0.

    Masked positions (after a response's end) carry zero reward and zero value, so
    the real tokens see exactly the episode's own rewards.
    """
    values = values * mask
    rewards = rewards * mask
    length = rewards.shape[1]
    last_gae = torch.zeros_like(rewards[:, 0])
    reversed_adv = []
    for t in reversed(range(length)):
        next_value = values[:, t + 1] if t < length - 1 else torch.zeros_like(values[:, 0])
        delta = rewards[:, t] + gamma * next_value - values[:, t]
        last_gae = delta + gamma * lam * last_gae
        reversed_adv.append(last_gae)
    advantages = torch.stack(reversed_adv[::-1], dim=1) * mask
    returns = advantages + values
    return advantages, returns


def policy_loss(
    logprobs: torch.Tensor,
    old_logprobs: torch.Tensor,
    advantages: torch.Tensor,
    mask: torch.Tensor,
    cliprange: float,
) -> tuple[torch.Tensor, torch.Tensor]:
    """PPO's clipped surrogate; returns (loss, fraction of tokens where clipping bit)."""
    ratio = torch.exp(logprobs - old_logprobs)
    unclipped = -advantages * ratio
    clipped = -advantages * torch.clamp(ratio, 1.0 - cliprange, 1.0 + cliprange)
    loss = masked_mean(torch.maximum(unclipped, clipped), mask)
    clipfrac = masked_mean((clipped > unclipped).float(), mask)
    return loss, clipfrac


def value_loss(
    values: torch.Tensor,
    old_values: torch.Tensor,
    returns: torch.Tensor,
    mask: torch.Tensor,
    cliprange_value: float,
) -> tuple[torch.Tensor, torch.Tensor]:
    """0.5 * max((v - R)^2, (clip(v, v_old +- c) - R)^2); returns (loss, clip fraction)."""
    clipped_values = torch.clamp(values, old_values - cliprange_value, old_values + cliprange_value)
    loss_unclipped = (values - returns) ** 2
    loss_clipped = (clipped_values - returns) ** 2
    loss = 0.5 * masked_mean(torch.maximum(loss_unclipped, loss_clipped), mask)
    clipfrac = masked_mean((loss_clipped > loss_unclipped).float(), mask)
    return loss, clipfrac


@dataclass
class Rollout:
    """Queries (left-padded) followed by responses (masked after their end)."""

    input_ids: torch.Tensor
    attention_mask: torch.Tensor
    query_length: int
    response_mask: torch.Tensor
    queries: list[str]
    responses: list[str]
    sampled: Forward | None = None

    @property
    def response_ids(self) -> torch.Tensor:
        return self.input_ids[:, self.query_length :]

    def select(self, index: torch.Tensor) -> Rollout:
        idx = index.tolist()
        return Rollout(
            input_ids=self.input_ids[index],
            attention_mask=self.attention_mask[index],
            query_length=self.query_length,
            response_mask=self.response_mask[index],
            queries=[self.queries[i] for i in idx],
            responses=[self.responses[i] for i in idx],
        )


@dataclass
class Forward:
    """Per response token: log-probability of the sampled token, entropy, value."""

    logprobs: torch.Tensor
    entropy: torch.Tensor | None
    values: torch.Tensor | None


def resolve_pad_id(tokenizer: Any) -> int:
    """The pad id (GPT-2 tokenizers have none: their eos doubles as pad).

    Raises:
        ConfigError: the tokenizer has neither a pad nor an eos token.
    """
    pad = tokenizer.pad_token_id
    if pad is None:
        pad = tokenizer.eos_token_id
    if pad is None:
        raise ConfigError("tokenizer", "pad_token_id", None, "a pad or eos token id")
    return int(pad)


def response_text_as_sampled(query: str, response: str) -> str:
    """The response as the LM produced it after `query`: with its leading space.

    A spoken response is stripped, but after a prompt ending "Robot:" the LM
    sampled " Great", not "Great"; a BPE tokenizer encodes the two as different
    tokens ("Great" -> "G", "reat"), so updating on the stripped text would
    train tokens the policy never samples and leave its real samples untouched.
    """
    if query and not query[-1].isspace() and response and not response[0].isspace():
        return " " + response
    return response


class Sampler:
    """Tokenises, samples and scores log-probabilities the same way everywhere.

    Training, evaluation and the online step all go through here so the pad mask,
    temperature and response masking are identical in every forward pass.
    """

    def __init__(self, tokenizer: Any, config: PPOConfig, vocab_size: int) -> None:
        self.tokenizer = tokenizer
        self.config = config
        self.pad_id = resolve_pad_id(tokenizer)
        self.vocab_size = vocab_size
        self.bos_id = int(
            tokenizer.bos_token_id if tokenizer.bos_token_id is not None else self.pad_id
        )
        self._ends = self._end_table(vocab_size)
        # A rollout's tokens after its end are masked, never pad: an ended row keeps drawing.
        self.decoding = Decoding(
            pad_id=self.pad_id,
            stops=self._ends,
            max_new_tokens=config.response_length,
            temperature=config.temperature,
            pad_ended=False,
        )

    def _end_table(self, vocab_size: int) -> torch.Tensor:
        """Tokens that end a response: eos, a line break (the next turn), a sentence end.

        The last two as the config asks: a sample that runs past a line break
        would be scored on the next turn's text as well.
        """
        table = torch.zeros(vocab_size, dtype=torch.bool)
        sentence, line = self.config.stop_at_sentence_end, self.config.stop_at_line_break
        if sentence or line:
            n = min(vocab_size, len(self.tokenizer))
            pieces = self.tokenizer.batch_decode([[i] for i in range(n)])
            for i, piece in enumerate(pieces):
                if (line and "\n" in piece) or (
                    sentence and piece.rstrip().endswith(SENTENCE_ENDS)
                ):
                    table[i] = True
        eos = self.tokenizer.eos_token_id
        if eos is not None and eos != self.pad_id and eos < vocab_size:
            table[eos] = True
        return table

    def query_rows(self, queries: Sequence[str]) -> list[list[int]]:
        """Each query's last `query_length` token ids (bos for an empty one).

        A tokenizer that starts every text with bos (Gemma, Llama) keeps it when
        the query is cut on the left: such a base answers nonsense without it.
        """
        rows = []
        limit = self.config.query_length
        for q in queries:
            ids = self.tokenizer(q)["input_ids"]
            if len(ids) > limit:
                keep_bos = ids[0] == self.bos_id != self.pad_id
                ids = [self.bos_id, *ids[len(ids) - limit + 1 :]] if keep_bos else ids[-limit:]
            rows.append(ids or [self.bos_id])
        return rows

    def encode_queries(self, queries: Sequence[str], device: torch.device) -> torch.Tensor:
        """(ids, attention mask) of the queries, left-padded, stacked on `device`."""
        out, mask = left_pad(self.query_rows(queries), self.pad_id)
        return torch.stack([out, mask]).to(device)

    def _response_mask(self, response_ids: torch.Tensor) -> torch.Tensor:
        ends = self._ends.to(response_ids.device)[response_ids]
        after_end = (ends.long().cumsum(dim=1) - ends.long()) > 0
        return (~after_end).float()

    def decode(self, response_ids: torch.Tensor, mask: torch.Tensor) -> list[str]:
        texts = []
        for ids, m in zip(response_ids.tolist(), mask.tolist(), strict=True):
            kept = [t for t, keep in zip(ids, m, strict=True) if keep > 0]
            texts.append(self.tokenizer.decode(kept, skip_special_tokens=True).strip())
        return texts

    def mask_logits(self, logits: torch.Tensor) -> torch.Tensor:
        """The logits sampled from (temperature, pad masked), as the sampling loop has them."""
        return process_logits(logits, self.decoding)

    @torch.no_grad()
    def generate(
        self,
        model: nn.Module,
        queries: Sequence[str],
        generator: torch.Generator,
        value_head: ValueHead | None = None,
    ) -> Rollout:
        """Sample responses from the full distribution (top_k=0, top_p=1), pad excluded.

        With `value_head`, the rollout also carries the sampling pass's log-probs,
        entropies and values (`sampled`), as in lm-human-preferences, which saves
        the update one forward pass.
        """
        device = next(model.parameters()).device
        rows = self.query_rows(queries)
        query_ids, query_mask = (t.to(device) for t in left_pad(rows, self.pad_id))
        keep = value_head is not None
        logprobs: list[torch.Tensor] = []
        entropies: list[torch.Tensor] = []
        values: list[torch.Tensor] = []

        def record(step: Step) -> None:
            if value_head is None:
                return
            logp = torch.log_softmax(step.logits, dim=-1)
            logprobs.append(torch.gather(logp, 1, step.token))
            entropies.append(-(logp.exp() * logp).sum(dim=-1, keepdim=True))
            values.append(value_head(step.output.hidden_states[-1][:, -1:]))

        decoded = sample_tokens(
            model,
            rows,
            self.decoding,
            generator,
            device=device,
            on_step=record,
            model_kwargs={"output_hidden_states": keep},
        )
        response_ids = decoded.tokens.to(device)
        response_mask = self._response_mask(response_ids)
        sampled = None
        if value_head is not None:
            sampled = Forward(
                logprobs=torch.cat(logprobs, dim=1),
                entropy=torch.cat(entropies, dim=1),
                values=torch.cat(values, dim=1),
            )
        return Rollout(
            input_ids=torch.cat([query_ids, response_ids], dim=1),
            attention_mask=torch.cat([query_mask, torch.ones_like(response_ids)], dim=1),
            query_length=query_ids.shape[1],
            response_mask=response_mask,
            queries=list(queries),
            responses=self.decode(response_ids, response_mask),
            sampled=sampled,
        )

    def from_text(
        self, queries: Sequence[str], responses: Sequence[str], device: torch.device
    ) -> Rollout:
        """Build a rollout from given text (the online case: the robot already spoke).

        Raises:
            DataError: queries and responses differ in number, or a response has no tokens.
        """
        if len(queries) != len(responses):
            raise DataError(
                f"PPO step: {len(queries)} queries but {len(responses)} responses; "
                "expected one response per query"
            )
        query_ids, query_mask = self.encode_queries(queries, device)
        rows = []
        for i, (query, text) in enumerate(zip(queries, responses, strict=True)):
            ids = self.tokenizer(response_text_as_sampled(query, text), add_special_tokens=False)[
                "input_ids"
            ]
            ids = [t for t in ids if t != self.pad_id and t < self.vocab_size]
            if not ids:
                raise DataError(
                    f"PPO step: response {i} ({text!r}) has no tokens; expected non-empty text"
                )
            rows.append(ids[: self.config.response_length])
        width = max(len(r) for r in rows)
        filler = self.bos_id if self.bos_id != self.pad_id else 0
        response_ids = torch.full((len(rows), width), filler, dtype=torch.long)
        response_mask = torch.zeros((len(rows), width))
        for i, r in enumerate(rows):
            response_ids[i, : len(r)] = torch.tensor(r, dtype=torch.long)
            response_mask[i, : len(r)] = 1.0
        response_ids = response_ids.to(device)
        return Rollout(
            input_ids=torch.cat([query_ids, response_ids], dim=1),
            attention_mask=torch.cat([query_mask, torch.ones_like(response_ids)], dim=1),
            query_length=query_ids.shape[1],
            response_mask=response_mask.to(device),
            queries=list(queries),
            responses=[str(r) for r in responses],
        )

    def forward(
        self,
        model: nn.Module,
        rollout: Rollout,
        value_head: ValueHead | None = None,
        *,
        entropy: bool = True,
    ) -> Forward:
        """Log-probabilities of the response tokens (and values from the trunk).

        The LM head runs over the response positions in chunks
        (`pepper_app.policy.logprobs`): only each sampled token's log-probability
        is kept, never the (batch, tokens, vocabulary) logits.
        """
        position = (rollout.attention_mask.cumsum(dim=1) - 1).clamp(min=0)
        out = model(
            input_ids=rollout.input_ids,
            attention_mask=rollout.attention_mask,
            position_ids=position,
            output_hidden_states=True,
            logits_to_keep=1,
        )
        hidden = out.hidden_states[-1][:, rollout.query_length - 1 : -1]
        logprobs, ent = token_logprobs(
            model, hidden, rollout.response_ids, self.mask_logits, entropy=entropy
        )
        values = None if value_head is None else value_head(hidden)
        return Forward(logprobs=logprobs, entropy=ent, values=values)


StepCallback = Callable[[int, dict[str, float], Rollout], None]
# A term added to the reward model's score of each (query, response) pair.
ScoreBonus = Callable[[Sequence[str], Sequence[str]], Sequence[float]]


def score_rollout(
    rollout: Rollout, reward_model: RewardModel, bonus: ScoreBonus | None
) -> tuple[list[float], list[float] | None]:
    """(reward model scores, bonus terms or None) of a rollout's responses.

    Only the responses with text are read; an empty one scores
    `EMPTY_RESPONSE_SCORE` and a bonus of 0.
    """
    said = [i for i, text in enumerate(rollout.responses) if text.strip()]
    scores = [EMPTY_RESPONSE_SCORE] * len(rollout.responses)
    extra = None if bonus is None else [0.0] * len(rollout.responses)
    if said:
        texts = [rollout.responses[i] for i in said]
        for i, value in zip(said, reward_model.score(texts), strict=True):
            scores[i] = float(value)
        if bonus is not None and extra is not None:
            queries = [rollout.queries[i] for i in said]
            for i, value in zip(said, bonus(queries, texts), strict=True):
                extra[i] = float(value)
    return scores, extra


class PPOTrainer:
    """PPO on `model` (the policy) against a frozen `ref_model`.

    Args:
        model: the policy; its trainable parameters are updated.
        ref_model: the frozen reference the KL penalty is measured against: a
            copy of the base, or, for a LoRA policy, `AdapterDisabled(model)`
            (the same weights with the adapters off, no second copy).
        tokenizer: the policy's tokenizer.
        config: the hyper-parameters.
        pretrain_mix: adds its weighted pre-training loss to every update
            (`pepper_app.policy.pretrain_mix`); None is lm-human-preferences' update.
    """

    def __init__(
        self,
        model: nn.Module,
        ref_model: nn.Module,
        tokenizer: Any,
        config: PPOConfig,
        *,
        pretrain_mix: PretrainMix | None = None,
    ) -> None:
        config.validate()
        self.pretrain_mix = pretrain_mix
        fuse_activations(model)
        fuse_activations(ref_model)
        self.model: Any = model
        self.ref_model: Any = ref_model
        self.tokenizer = tokenizer
        self.config = config
        self.device = next(model.parameters()).device
        self.model.eval()
        self.ref_model.eval()
        # A LoRA policy's reference is a view of the policy itself: freezing it would
        # freeze the adapters (`pepper_app.policy.adapters.AdapterDisabled`).
        if not getattr(ref_model, "is_view", False):
            for p in self.ref_model.parameters():
                p.requires_grad_(False)
        hf: Any = model
        hidden = int(hf.config.hidden_size)
        self.value_head = ValueHead(hidden).to(self.device)
        vocab = int(hf.get_output_embeddings().weight.shape[0])
        self.sampler = Sampler(tokenizer, config, vocab)
        self.kl_ctl = make_kl_controller(config)
        if not any(p.requires_grad for p in self.model.parameters()):
            raise ConfigError(
                "PPOTrainer", "model", type(model).__name__, "a policy with trainable parameters"
            )
        self.optimizer = self._new_optimizer()
        self.generator = torch.Generator().manual_seed(config.seed)
        self.global_step = 0

    def _new_optimizer(self) -> torch.optim.Optimizer:
        """Adam; the fused kernel where torch has one (a third of an online step otherwise)."""
        params = self.trainable_parameters()
        lr, eps = self.config.learning_rate, self.config.adam_eps
        try:
            return torch.optim.Adam(params, lr=lr, eps=eps, fused=True)
        except (RuntimeError, ValueError):
            return torch.optim.Adam(params, lr=lr, eps=eps, foreach=True)

    def reset_learning_state(self) -> None:
        """Zero the value head, forget Adam's moments and restart beta (a new learner)."""
        nn.init.zeros_(self.value_head.linear.weight)
        nn.init.zeros_(self.value_head.linear.bias)
        self.optimizer = self._new_optimizer()
        self.kl_ctl = make_kl_controller(self.config)
        self.global_step = 0

    def trainable_parameters(self) -> list[nn.Parameter]:
        params = [p for p in self.model.parameters() if p.requires_grad]
        return params + list(self.value_head.parameters())

    def rollout(self, queries: Sequence[str]) -> Rollout:
        return self.sampler.generate(self.model, queries, self.generator, self.value_head)

    def step(
        self, queries: Sequence[str], responses: Sequence[str], scores: Sequence[float]
    ) -> dict[str, float]:
        """One PPO update on given (query, response, score) triples.

        Raises:
            DataError: scores and queries differ in number, or a score is not finite.
        """
        if len(scores) != len(queries):
            raise DataError(
                f"PPO step: {len(queries)} queries but {len(scores)} scores; "
                "expected one score per query"
            )
        rollout = self.sampler.from_text(queries, responses, self.device)
        return self.update(rollout, scores)

    @torch.no_grad()
    def ref_logprobs(self, rollout: Rollout) -> torch.Tensor:
        """The frozen reference model's log-probs of the response tokens."""
        return self.sampler.forward(self.ref_model, rollout, entropy=False).logprobs

    def update(
        self,
        rollout: Rollout,
        scores: Sequence[float],
        ref_logprobs: torch.Tensor | None = None,
    ) -> dict[str, float]:
        """The PPO update of lm-human-preferences on one batch of rollouts.

        `ref_logprobs` (as `ref_logprobs(rollout)` gives) spares the reference
        forward pass: the reference is frozen, so a replayed sample's never change.

        Raises:
            DataError: a score is not a finite number.
        """
        cfg = self.config
        mask = rollout.response_mask
        score_t = torch.tensor([float(s) for s in scores], device=self.device)
        if not torch.isfinite(score_t).all():
            raise DataError(f"PPO step: scores {list(scores)} must all be finite numbers")
        # With one minibatch, the first epoch's forward pass runs on the old policy:
        # its detached outputs are the old log-probs and values (one pass saved).
        first: Forward | None = None
        if rollout.sampled is not None:
            old = rollout.sampled
        elif cfg.minibatches == 1:
            first = self.sampler.forward(self.model, rollout, self.value_head)
            assert first.values is not None and first.entropy is not None
            old = Forward(first.logprobs.detach(), first.entropy.detach(), first.values.detach())
        else:
            with torch.no_grad():
                old = self.sampler.forward(self.model, rollout, self.value_head)
        with torch.no_grad():
            ref_lp = self.ref_logprobs(rollout) if ref_logprobs is None else ref_logprobs
            assert old.values is not None and old.entropy is not None
            old_values = old.values * mask
            beta = self.kl_ctl.value
            rewards, kl = per_token_rewards(old.logprobs, ref_lp, mask, score_t, beta)
            advantages, returns = gae(rewards, old_values, mask, cfg.gamma, cfg.lam)
            advantages = whiten(advantages, mask)
        n = rollout.input_ids.shape[0]
        everything = torch.arange(n, device=self.device)
        totals = {"policy_loss": 0.0, "value_loss": 0.0, "clipfrac": 0.0, "approxkl": 0.0}
        if self.pretrain_mix is not None:
            totals["ptx_loss"] = 0.0
        n_updates = 0
        for epoch in range(cfg.ppo_epochs):
            if cfg.minibatches == 1:
                batches = [everything]
            else:
                order = torch.randperm(n, generator=self.generator).to(self.device)
                batches = list(torch.tensor_split(order, min(cfg.minibatches, n)))
            for index in batches:
                mb = rollout if index is everything else rollout.select(index)
                m = mask[index]
                if first is not None and epoch == 0:
                    new = first
                else:
                    new = self.sampler.forward(self.model, mb, self.value_head, entropy=False)
                assert new.values is not None
                pg, clipfrac = policy_loss(
                    new.logprobs, old.logprobs[index], advantages[index], m, cfg.cliprange
                )
                vf, _ = value_loss(
                    new.values, old_values[index], returns[index], m, cfg.cliprange_value
                )
                loss = pg + cfg.vf_coef * vf
                if self.pretrain_mix is not None:
                    ptx = self.pretrain_mix.loss(self.model, self.generator)
                    loss = loss + self.pretrain_mix.config.coef * ptx
                    totals["ptx_loss"] += ptx.item()
                self.optimizer.zero_grad(set_to_none=True)
                loss.backward()
                nn.utils.clip_grad_norm_(self.trainable_parameters(), cfg.max_grad_norm)
                self.optimizer.step()
                with torch.no_grad():
                    diff = new.logprobs - old.logprobs[index]
                    totals["approxkl"] += float(0.5 * masked_mean(diff**2, m))
                totals["policy_loss"] += pg.item()
                totals["value_loss"] += vf.item()
                totals["clipfrac"] += clipfrac.item()
                n_updates += 1
        mean_kl = float(kl.sum(dim=1).mean())
        self.kl_ctl.update(mean_kl)
        self.global_step += 1
        stats = {k: v / n_updates for k, v in totals.items()}
        stats.update(
            {
                "step": float(self.global_step),
                "reward": float(score_t.mean()),
                "reward_sd": float(score_t.std()) if len(scores) > 1 else 0.0,
                "kl": mean_kl,
                "beta": beta,
                "entropy": float(masked_mean(old.entropy, mask)),
                "non_score_reward": float((-beta * kl).sum(dim=1).mean()),
                "response_length": float(mask.sum(dim=1).mean()),
                "loss": stats["policy_loss"] + cfg.vf_coef * stats["value_loss"],
            }
        )
        return stats

    def train(
        self,
        contexts: Sequence[str],
        reward_model: RewardModel,
        steps: int,
        *,
        on_step: StepCallback | None = None,
        progress: bool = True,
        bonus: ScoreBonus | None = None,
    ) -> list[dict[str, float]]:
        """`steps` PPO steps on batches of contexts drawn with the trainer's generator.

        Args:
            contexts: the prompts rollouts are sampled from.
            reward_model: scores each response (the psychological reward).
            steps: how many PPO steps to take.
            on_step: called after each step with the step, its stats and the rollout.
            progress: show a progress bar.
            bonus: a separate term added to each response's score given its query
                (`pepper_app.policy.coherence_reward`); the step's stats then keep
                "psych_reward" and "bonus" apart, "reward" being their sum.

        Raises:
            DataError: `contexts` is empty.
        """
        if not contexts:
            raise DataError("PPO train: no contexts given; expected at least one query")
        history: list[dict[str, float]] = []
        bar = tqdm(total=steps, desc="ppo", unit="step", disable=not progress)
        for _ in range(steps):
            picks = torch.randint(
                len(contexts), (self.config.batch_size,), generator=self.generator
            )
            queries = [contexts[i] for i in picks.tolist()]
            rollout = self.rollout(queries)
            scores, extra = score_rollout(rollout, reward_model, bonus)
            total = scores if extra is None else [s + b for s, b in zip(scores, extra, strict=True)]
            stats = self.update(rollout, total)
            if extra is not None:
                stats["psych_reward"] = sum(scores) / len(scores)
                stats["bonus"] = sum(extra) / len(extra)
            history.append(stats)
            bar.update(1)
            bar.set_postfix(reward=f"{stats['reward']:.3f}", kl=f"{stats['kl']:.2f}")
            if on_step is not None:
                on_step(self.global_step, stats, rollout)
        bar.close()
        return history

    def state_dict(self) -> dict[str, Any]:
        """Everything but the policy weights (the checkpoint saves those as a model dir)."""
        return {
            "value_head": self.value_head.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "kl_controller": self.kl_ctl.state_dict(),
            "generator": self.generator.get_state(),
            "global_step": self.global_step,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore a `state_dict`, converting an episode-horizon KL controller state.

        The conversion uses this trainer's batch size (`pepper_app.policy.kl.upgrade_state`).
        """
        self.value_head.load_state_dict(state["value_head"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.kl_ctl.load_state_dict(upgrade_state(state["kl_controller"], self.config.batch_size))
        self.generator.set_state(state["generator"])
        self.global_step = int(state["global_step"])
