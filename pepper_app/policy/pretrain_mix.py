"""The pre-training mix of PPO ("PPO-ptx"): keep the tuned policy fluent on its own corpus.

A separate, switchable training term (`pepper-app policy train --ptx-coef G`),
after InstructGPT (Ouyang et al. 2022, eq. 2): each PPO update's loss gains

    G * NLL(corpus examples)

the next-token loss the LM was pre-trained with, on a fresh minibatch of the
shipped corpus's training examples (prompt, the robot's reply, end of text;
`pepper_app.policy.prompting.training_text`). Why beside the KL penalty: the KL
is summed over a response's tokens, so its cheapest answer to a reward that
likes a stance is a short, generic one ("Fair enough."), which costs fluency and
relevance the KL does not charge for; the mixed-in loss keeps the probability of
whole, topical replies where pre-training put it. The score PPO maximises is
unchanged (the psychological reward, plus the coherence term if asked for);
`coef` 0 switches the mix off and leaves the update exactly lm-human-preferences'.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import torch

from pepper_app.core.errors import ConfigError, DataError
from pepper_app.policy.logprobs import token_logprobs

if TYPE_CHECKING:
    from pepper_app.policy.corpus import Exchange


@dataclass(frozen=True)
class PretrainMixConfig:
    """The mix's settings (`policy train --ptx-coef / --ptx-batch`).

    Attributes:
        coef: the weight G of the pre-training loss in each update; 0 switches it off.
        batch_size: corpus examples per update.
    """

    coef: float = 0.0
    batch_size: int = 16

    @property
    def active(self) -> bool:
        return self.coef != 0.0

    def validate(self) -> None:
        """Raises ConfigError naming the field when a setting is out of range."""
        if not (isinstance(self.coef, int | float) and 0.0 <= self.coef <= 100.0):
            raise ConfigError("pre-training mix", "coef", self.coef, "a number in [0, 100]")
        if not (isinstance(self.batch_size, int) and 1 <= self.batch_size <= 4096):
            raise ConfigError(
                "pre-training mix", "batch_size", self.batch_size, "an integer in [1, 4096]"
            )

    def to_dict(self) -> dict[str, Any]:
        return {"coef": self.coef, "batch_size": self.batch_size}

    @classmethod
    def from_dict(cls, data: dict[str, Any] | None) -> PretrainMixConfig:
        """The inverse of `to_dict`; None (a checkpoint from before the mix) is off."""
        if not data:
            return cls()
        return cls(coef=float(data["coef"]), batch_size=int(data["batch_size"]))


class PretrainMix:
    """Draws corpus minibatches and computes their LM loss; not thread-safe.

    Args:
        config: the weight and batch size.
        texts: whole training examples (prompt, reply, end-of-text token).
        tokenizer: the policy's tokenizer.
        pad_id: the id that pads a batch (never a label).
        max_tokens: examples longer than this keep their last tokens (the reply
            and end of text are what matters).

    Raises:
        ConfigError: a setting is out of range.
        DataError: `texts` is empty or an example encodes to fewer than two tokens.
    """

    def __init__(
        self,
        config: PretrainMixConfig,
        texts: Sequence[str],
        tokenizer: Any,
        *,
        pad_id: int,
        max_tokens: int,
    ) -> None:
        config.validate()
        if not texts:
            raise DataError("pre-training mix: no corpus examples given; expected at least one")
        if max_tokens < 2:
            raise ConfigError("pre-training mix", "max_tokens", max_tokens, "an integer >= 2")
        rows = encode_examples(tokenizer, texts, max_tokens)
        short = next((i for i, row in enumerate(rows) if len(row) < 2), None)
        if short is not None:
            raise DataError(
                f"pre-training mix: example {short} ({texts[short]!r}) has fewer than two "
                "tokens; expected a prompt and a reply"
            )
        self.config = config
        self.pad_id = pad_id
        self.rows: list[list[int]] = rows

    def loss(self, model: Any, generator: torch.Generator) -> torch.Tensor:
        """The mean next-token loss (nats) of `model` on a minibatch drawn with `generator`.

        The mean over the real (non-pad) next tokens of -log p, computed from the
        last hidden states a few positions at a time
        (`pepper_app.policy.logprobs`), so a 262k-token vocabulary never
        materialises the batch's full logits.
        """
        picks = torch.randint(len(self.rows), (self.config.batch_size,), generator=generator)
        ids, mask, labels = lm_batch([self.rows[i] for i in picks.tolist()], self.pad_id)
        device = next(model.parameters()).device
        out = model(
            input_ids=ids.to(device),
            attention_mask=mask.to(device),
            output_hidden_states=True,
            logits_to_keep=1,
        )
        targets = labels[:, 1:].to(device)
        real = (targets != -100).to(torch.float32)
        logp, _ = token_logprobs(
            model, out.hidden_states[-1][:, :-1], targets.clamp(min=0), _as_float
        )
        loss: torch.Tensor = -(logp * real).sum() / real.sum().clamp(min=1.0)
        return loss


def _as_float(logits: torch.Tensor) -> torch.Tensor:
    """The LM's own distribution: the logits in float32, nothing masked."""
    return logits.float()


def example_texts(exchanges: Sequence[Exchange], eos: str) -> list[str]:
    """Pre-training examples: each exchange's prompt, the robot's reply, end of text."""
    from pepper_app.policy.prompting import training_text

    return [training_text(e.prompt(), e.robot, eos) for e in exchanges]


def corpus_texts(eos: str) -> list[str]:
    """The shipped corpus's training examples, as the embedded LM was pre-trained on them."""
    from pepper_app.policy.corpus import load_corpus

    return example_texts(load_corpus(split="train"), eos)


def encode_examples(tokenizer: Any, texts: Sequence[str], max_tokens: int) -> list[list[int]]:
    """Token ids of each example, left-truncated to `max_tokens`.

    The end of an example (the reply and end of text) is what matters.
    """
    return [ids[-max_tokens:] for ids in tokenizer(list(texts))["input_ids"]]


def lm_batch(
    rows: Sequence[list[int]], pad_id: int
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(input ids, attention mask, labels) of right-padded rows; padding is never a label."""
    width = max(len(r) for r in rows)
    ids = torch.full((len(rows), width), pad_id, dtype=torch.long)
    mask = torch.zeros((len(rows), width), dtype=torch.long)
    for i, row in enumerate(rows):
        ids[i, : len(row)] = torch.tensor(row)
        mask[i, : len(row)] = 1
    return ids, mask, ids.masked_fill(mask == 0, -100)
