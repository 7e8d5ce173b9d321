r"""`pepper-app policy eval`: the tuned policy against its reference on held-out contexts.

Examples::

    pepper-app policy eval --model runs/ppo --json
    pepper-app policy eval --model runs/ppo/policy --lm pepper_app/policy/models/tiny-gpt \
        --contexts meld:../shared/data/meld --n 128

Both models answer the same held-out prompts (the corpus' held-out split, or
MELD dev) with the same sampling (top_k=0, top_p=1, pad never sampled); the
reward model scores every response. KL is k1 on the policy's own samples,
sum over tokens of log p_policy - log p_ref, averaged over responses (nats).
A few responses are printed side by side; the JSON summary holds
`mean_reward`, `ref_mean_reward`, `reward_gain` (with a 95% CI) and `kl`.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

from pepper_app.core.errors import UsageError


def add_parser(sub: Any) -> None:
    """Register `pepper-app policy eval` and its options on the sub-parsers `sub`."""
    parser = sub.add_parser(
        "eval",
        help="mean psychological reward and KL of a tuned policy vs its reference LM",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "--model", type=Path, required=True, help="a `policy train` --out DIR or a model directory"
    )
    parser.add_argument("--lm", default=None, help="reference LM (default: the one trained from)")
    parser.add_argument("--contexts", default=None, help="'corpus' or 'meld:DIR' (held-out split)")
    parser.add_argument("--n", type=int, default=128, help="held-out contexts to answer")
    parser.add_argument("--batch", type=int, default=32, help="contexts per sampling batch")
    parser.add_argument("--samples", type=int, default=6, help="responses shown side by side")
    parser.add_argument("--reward", default=None, help="'minilm', 'lm:DIR' (default: as trained)")
    parser.add_argument("--response-length", type=int, default=None, help="max response tokens")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--device", choices=("auto", "cpu", "cuda"), default="auto")
    parser.add_argument("--json", action="store_true", help="print a one-line JSON summary last")
    parser.set_defaults(handler=run)


def _read_meta(model_dir: Path) -> tuple[Path, dict[str, Any]]:
    """(policy directory, training metadata or {}) for a checkpoint or a bare model dir."""
    if (model_dir / "checkpoint.json").is_file():
        from pepper_app.policy.checkpoint import POLICY_DIR, read_checkpoint

        return model_dir / POLICY_DIR, dict(read_checkpoint(model_dir).meta)
    if (model_dir / "config.json").is_file():
        return model_dir, {}
    raise UsageError(
        f"--model {model_dir}: neither a `policy train` output (checkpoint.json) "
        "nor a model directory (config.json)"
    )


def _ci95(diffs: list[float]) -> float:
    n = len(diffs)
    if n < 2:
        return float("nan")
    mean = sum(diffs) / n
    var = sum((d - mean) ** 2 for d in diffs) / (n - 1)
    return 1.96 * math.sqrt(var / n)


def _user_line(prompt: str) -> str:
    lines = [ln for ln in prompt.splitlines() if ln.startswith("User:")]
    return lines[-1][5:].strip() if lines else prompt.splitlines()[-1]


def run(args: argparse.Namespace) -> int:
    """Compare the tuned policy with its reference LM on held-out contexts.

    Args:
        args: the parsed command line of `pepper-app policy eval`.

    Returns:
        The process exit code: 0 on success.

    Raises:
        UsageError: `--model` is neither a `policy train` output nor a model
            directory, or a count is out of range.
        PepperAppError: from the libraries it drives; `main` prints it on one line
            and exits with its code.
    """
    for name in ("n", "batch"):
        if getattr(args, name) < 1:
            raise UsageError(f"--{name} {getattr(args, name)}: expected an integer >= 1")
    if args.samples < 0:
        raise UsageError(f"--samples {args.samples}: expected an integer >= 0")
    policy_dir, meta = _read_meta(args.model)
    import torch

    from pepper_app.cli.output import emit_json
    from pepper_app.cli.policy_train import build_reward, load_contexts, parse_contexts
    from pepper_app.policy.lm import default_lm_dir, load_lm
    from pepper_app.policy.ppo import PPOConfig, Sampler, masked_mean

    contexts_spec = args.contexts or str(meta.get("contexts", "corpus"))
    parse_contexts(contexts_spec)
    reward_spec = args.reward or str(meta.get("reward", "minilm"))
    if reward_spec == "lm":
        reward_spec = f"lm:{args.model / 'reward_lm'}"
    lm_name = args.lm or str(meta.get("lm", default_lm_dir()))
    trained = dict(meta.get("config", {}))
    response_length = args.response_length or int(trained.get("response_length", 16))
    config = PPOConfig(
        response_length=response_length,
        temperature=float(trained.get("temperature", 1.0)),
        stop_at_sentence_end=bool(trained.get("stop_at_sentence_end", True)),
        stop_at_line_break=bool(trained.get("stop_at_line_break", True)),
    )
    contexts = load_contexts(contexts_spec, held_out=True)
    picker = torch.Generator().manual_seed(args.seed)
    order = torch.randperm(len(contexts), generator=picker)[: args.n].tolist()
    contexts = [contexts[i] for i in order]

    ref = load_lm(lm_name, device=args.device)
    policy = load_lm(policy_dir, device=args.device)
    if len(policy.tokenizer) != len(ref.tokenizer):
        raise UsageError(
            f"--lm {lm_name}: its vocabulary ({len(ref.tokenizer)}) differs from the policy's "
            f"({len(policy.tokenizer)}); expected the LM the policy was trained from"
        )
    reward = build_reward(reward_spec, None, None, ref.model, ref.tokenizer, lm_name)
    vocab = int(policy.model.get_output_embeddings().weight.shape[0])
    sampler = Sampler(policy.tokenizer, config, vocab)
    gen_policy = torch.Generator().manual_seed(args.seed)
    gen_ref = torch.Generator().manual_seed(args.seed + 1)
    rows: list[dict[str, Any]] = []
    kls: list[float] = []
    entropies: list[float] = []
    for start in range(0, len(contexts), args.batch):
        batch = contexts[start : start + args.batch]
        ours = sampler.generate(policy.model, batch, gen_policy)
        theirs = sampler.generate(ref.model, batch, gen_ref)
        with torch.no_grad():
            fwd = sampler.forward(policy.model, ours)
            lp_ref = sampler.forward(ref.model, ours).logprobs
        mask = ours.response_mask
        kls.extend(((fwd.logprobs - lp_ref) * mask).sum(dim=1).tolist())
        assert fwd.entropy is not None
        entropies.append(float(masked_mean(fwd.entropy, mask)))
        r_ours = reward.score(ours.responses)
        r_theirs = reward.score(theirs.responses)
        for i, prompt in enumerate(batch):
            rows.append(
                {
                    "user": _user_line(prompt),
                    "policy": ours.responses[i],
                    "reference": theirs.responses[i],
                    "policy_reward": r_ours[i],
                    "ref_reward": r_theirs[i],
                }
            )
    n = len(rows)
    mean_reward = sum(r["policy_reward"] for r in rows) / n
    ref_mean = sum(r["ref_reward"] for r in rows) / n
    diffs = [r["policy_reward"] - r["ref_reward"] for r in rows]
    kl = sum(kls) / n
    print(f"{'user said':<34} | {'policy (r)':<41} | reference (r)")
    for r in rows[: args.samples]:
        print(
            f"{r['user'][:34]:<34} | {r['policy'][:33]:<33} ({r['policy_reward']:+.2f}) | "
            f"{r['reference'][:33]} ({r['ref_reward']:+.2f})"
        )
    ci = _ci95(diffs)
    print(
        f"{n} held-out contexts: mean reward {mean_reward:.3f} vs reference {ref_mean:.3f} "
        f"(gain {mean_reward - ref_mean:+.3f} +- {ci:.3f}), KL {kl:.2f} nats"
    )
    if args.json:
        emit_json(
            {
                "verb": "policy eval",
                "model": str(args.model),
                "lm": lm_name,
                "contexts": contexts_spec,
                "reward": reward_spec,
                "n": n,
                "mean_reward": mean_reward,
                "ref_mean_reward": ref_mean,
                "reward_gain": mean_reward - ref_mean,
                "reward_gain_ci95": ci,
                "kl": kl,
                "entropy": sum(entropies) / len(entropies),
                "samples": rows[: args.samples],
            }
        )
    return 0
