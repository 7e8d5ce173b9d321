"""A tuned policy against its reference LM on held-out contexts: reward gain and KL.

Both models answer the same held-out prompts (the corpus' held-out split, or
MELD dev) with the same sampling (top_k=0, top_p=1, pad never sampled); the
reward model scores every response (an empty one scores
`pepper_app.policy.ppo.EMPTY_RESPONSE_SCORE`, as in training). KL is k1 on the
policy's own samples, sum over tokens of log p_policy - log p_ref, averaged over
responses (nats).

A LoRA run's output is evaluated as it trained: the base loaded once, its
saved adapters on it as the policy and the same model with them off as the
reference (one copy of the base in memory).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from pepper_app.core.errors import UsageError
from pepper_app.policy.adapters import AdapterDisabled, load_lora
from pepper_app.policy.contexts import load_contexts, parse_contexts
from pepper_app.policy.lm import LoadedLM, default_lm_dir, load_lm
from pepper_app.policy.ppo import PPOConfig, Sampler, masked_mean, score_rollout
from pepper_app.policy.reward_spec import build_reward


@dataclass(frozen=True)
class PolicyEval:
    """What `evaluate_policy` measured; `rows` holds every context's two answers and rewards."""

    lm: str
    contexts: str
    reward: str
    rows: list[dict[str, Any]]
    mean_reward: float
    ref_mean_reward: float
    reward_gain_ci95: float
    kl: float
    entropy: float

    @property
    def reward_gain(self) -> float:
        """Mean reward of the policy minus the reference's."""
        return self.mean_reward - self.ref_mean_reward


def read_policy_meta(model_dir: Path) -> tuple[Path, dict[str, Any]]:
    """(policy directory, training metadata or {}) for a checkpoint or a bare model dir.

    Raises:
        UsageError: `model_dir` is neither a `policy train` output nor a model directory.
    """
    if (model_dir / "checkpoint.json").is_file():
        from pepper_app.policy.checkpoint import POLICY_DIR, read_checkpoint

        return model_dir / POLICY_DIR, dict(read_checkpoint(model_dir).meta)
    if (model_dir / "config.json").is_file():
        return model_dir, {}
    raise UsageError(
        f"--model {model_dir}: neither a `policy train` output (checkpoint.json) "
        "nor a model directory (config.json)"
    )


def ci95(diffs: list[float]) -> float:
    """Half-width of the normal 95% interval of the mean of `diffs` (NaN below 2)."""
    n = len(diffs)
    if n < 2:
        return float("nan")
    mean = sum(diffs) / n
    var = sum((d - mean) ** 2 for d in diffs) / (n - 1)
    return 1.96 * math.sqrt(var / n)


def _user_line(prompt: str) -> str:
    """The person's last line of a prompt in the corpus ("User:") or few-shot ("Person") format."""
    lines = [ln for ln in prompt.splitlines() if ln.startswith(("User:", "Person"))]
    return lines[-1].split(":", 1)[1].strip() if lines else prompt.splitlines()[-1]


def _sampling_config(trained: dict[str, Any], response_length: int | None) -> PPOConfig:
    return PPOConfig(
        response_length=response_length or int(trained.get("response_length", 16)),
        temperature=float(trained.get("temperature", 1.0)),
        stop_at_sentence_end=bool(trained.get("stop_at_sentence_end", True)),
        stop_at_line_break=bool(trained.get("stop_at_line_break", True)),
    )


def _models(
    base: LoadedLM, policy_dir: Path, meta: dict[str, Any], device: str
) -> tuple[Any, Any, Any]:
    """(policy, reference, the policy's tokenizer) for a run's output.

    A LoRA run: its adapters on `base` and `base` with them off (one copy);
    otherwise the saved policy directory and `base`.
    """
    if meta.get("adapter") == "lora":
        from pepper_app.policy.checkpoint import ADAPTER_DIR

        policy = load_lora(base.model, policy_dir.parent / ADAPTER_DIR, trainable=False)
        return policy, AdapterDisabled(policy), base.tokenizer
    saved = load_lm(policy_dir, device=device)
    return saved.model, base.model, saved.tokenizer


def evaluate_policy(
    model: Path,
    *,
    lm: str | None = None,
    contexts: str | None = None,
    reward: str | None = None,
    n: int = 128,
    batch: int = 32,
    response_length: int | None = None,
    seed: int = 1,
    device: str = "auto",
) -> PolicyEval:
    """Compare the tuned policy in `model` with its reference LM on held-out contexts.

    Args:
        model: a `policy train` output directory or a bare model directory.
        lm: reference LM (None: the one the policy was trained from).
        contexts: 'corpus' or 'meld:DIR' (None: as trained); the held-out split is used.
        reward: 'minilm', 'lm' or 'lm:DIR' (None: as trained).
        n: held-out contexts to answer (a seeded random pick).
        batch: contexts per sampling batch.
        response_length: max response tokens (None: as trained).
        seed: picks the contexts and seeds both samplers.
        device: 'auto', 'cpu' or 'cuda'.

    Raises:
        UsageError: `model` is neither kind of directory, a spec is malformed, or
            `lm`'s vocabulary differs from the policy's.
    """
    policy_dir, meta = read_policy_meta(model)
    contexts_spec = contexts or str(meta.get("contexts", "corpus"))
    parse_contexts(contexts_spec)
    reward_spec = reward or str(meta.get("reward", "minilm"))
    if reward_spec == "lm":
        reward_spec = f"lm:{model / 'reward_lm'}"
    lm_name = lm or str(meta.get("lm", default_lm_dir()))
    config = _sampling_config(dict(meta.get("config", {})), response_length)
    prompts = load_contexts(
        contexts_spec, held_out=True, style=str(meta.get("prompt_style", "corpus"))
    )
    picker = torch.Generator().manual_seed(seed)
    order = torch.randperm(len(prompts), generator=picker)[:n].tolist()
    prompts = [prompts[i] for i in order]

    ref = load_lm(lm_name, device=device)
    policy_model, ref_model, tokenizer = _models(ref, policy_dir, meta, device)
    if len(tokenizer) != len(ref.tokenizer):
        raise UsageError(
            f"--lm {lm_name}: its vocabulary ({len(ref.tokenizer)}) differs from the policy's "
            f"({len(tokenizer)}); expected the LM the policy was trained from"
        )
    scorer = build_reward(reward_spec, None, None, ref_model, ref.tokenizer, lm_name)
    vocab = int(policy_model.get_output_embeddings().weight.shape[0])
    sampler = Sampler(tokenizer, config, vocab)
    gen_policy = torch.Generator().manual_seed(seed)
    gen_ref = torch.Generator().manual_seed(seed + 1)
    rows: list[dict[str, Any]] = []
    kls: list[float] = []
    entropies: list[float] = []
    for start in range(0, len(prompts), batch):
        chunk = prompts[start : start + batch]
        ours = sampler.generate(policy_model, chunk, gen_policy)
        theirs = sampler.generate(ref_model, chunk, gen_ref)
        with torch.no_grad():
            fwd = sampler.forward(policy_model, ours)
            lp_ref = sampler.forward(ref_model, ours, entropy=False).logprobs
        mask = ours.response_mask
        kls.extend(((fwd.logprobs - lp_ref) * mask).sum(dim=1).tolist())
        assert fwd.entropy is not None
        entropies.append(float(masked_mean(fwd.entropy, mask)))
        r_ours, _ = score_rollout(ours, scorer, None)
        r_theirs, _ = score_rollout(theirs, scorer, None)
        for i, prompt in enumerate(chunk):
            rows.append(
                {
                    "user": _user_line(prompt),
                    "policy": ours.responses[i],
                    "reference": theirs.responses[i],
                    "policy_reward": r_ours[i],
                    "ref_reward": r_theirs[i],
                }
            )
    count = len(rows)
    return PolicyEval(
        lm=lm_name,
        contexts=contexts_spec,
        reward=reward_spec,
        rows=rows,
        mean_reward=sum(r["policy_reward"] for r in rows) / count,
        ref_mean_reward=sum(r["ref_reward"] for r in rows) / count,
        reward_gain_ci95=ci95([r["policy_reward"] - r["ref_reward"] for r in rows]),
        kl=sum(kls) / count,
        entropy=sum(entropies) / len(entropies),
    )
