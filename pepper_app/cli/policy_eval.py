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
    from pepper_app.cli.output import emit_json
    from pepper_app.training.ppo_eval import evaluate_policy

    result = evaluate_policy(
        args.model,
        lm=args.lm,
        contexts=args.contexts,
        reward=args.reward,
        n=args.n,
        batch=args.batch,
        response_length=args.response_length,
        seed=args.seed,
        device=args.device,
    )
    rows = result.rows
    print(f"{'user said':<34} | {'policy (r)':<41} | reference (r)")
    for r in rows[: args.samples]:
        print(
            f"{r['user'][:34]:<34} | {r['policy'][:33]:<33} ({r['policy_reward']:+.2f}) | "
            f"{r['reference'][:33]} ({r['ref_reward']:+.2f})"
        )
    print(
        f"{len(rows)} held-out contexts: mean reward {result.mean_reward:.3f} vs reference "
        f"{result.ref_mean_reward:.3f} (gain {result.reward_gain:+.3f} +- "
        f"{result.reward_gain_ci95:.3f}), KL {result.kl:.2f} nats"
    )
    if args.json:
        emit_json(
            {
                "verb": "policy eval",
                "model": str(args.model),
                "lm": result.lm,
                "contexts": result.contexts,
                "reward": result.reward,
                "n": len(rows),
                "mean_reward": result.mean_reward,
                "ref_mean_reward": result.ref_mean_reward,
                "reward_gain": result.reward_gain,
                "reward_gain_ci95": result.reward_gain_ci95,
                "kl": result.kl,
                "entropy": result.entropy,
                "samples": rows[: args.samples],
            }
        )
    return 0
