r"""`pepper-app policy train`: stage-1 PPO of the GPT policy on the psychological reward.

Examples::

    nice pepper-app policy train --steps 60 --batch 16 --out runs/ppo --json
    pepper-app policy train --steps 120 --out runs/ppo --resume
    pepper-app policy train --lm gpt2 --contexts meld:../shared/data/meld \
        --kl fixed --beta 0.05 --reward lm --meld ../shared/data/meld --out runs/ppo-gpt2

Contexts are prompts in the corpus format (`corpus`: the shipped dialogue
corpus' train split; `meld:DIR`: MELD train utterances as the user's line). The
policy samples a response to each, the reward model scores the response, and PPO
(lm-human-preferences) updates the policy against the frozen reference LM.
`--steps` is the run's total: with `--resume` the run continues from the
checkpoint in `--out` up to that many steps, taking exactly the steps an
uninterrupted run would have. Reward, KL, beta, entropy and value loss go to
OUT/train.rrd (rerun) and OUT/train.png; checkpoints to OUT (policy in
OUT/policy, loadable with `--lm OUT/policy`) with OUT/MODEL_CARD.md saying what
the run optimised.

`--coherence-weight W` (0 = off) adds the coherence term of
`pepper_app.policy.coherence_reward` beside the psychological reward:
W * (relevance * capped cos(user line, response) - congruence * [stance misfits
the mood]), the parts weighted by `--coherence-relevance` and
`--coherence-congruence`. The checkpoint records the weights, and `--resume`
keeps them.

`--ptx-coef G` (0 = off) mixes the pre-training loss into every PPO update
(`pepper_app.policy.pretrain_mix`, "PPO-ptx"): G times the next-token loss on
`--ptx-batch` examples of the shipped corpus's training split, which keeps the
tuned policy's replies whole and fluent. The score PPO maximises is unchanged.
The checkpoint records the mix, and `--resume` keeps it.

`--kl adaptive` moves beta towards `--kl-target` after every PPO update by at most
a factor 1 +- 0.2/H, H = `--kl-horizon-updates` (`pepper_app.policy.kl`). The
horizon counts PPO updates (steps), not episodes; `--resume` converts a
checkpoint saved with the old episode horizon (`kl_horizon`) to updates by its
batch size, keeping that run's beta law.

A pretrained base (`--lm gemma3-270m`, the default live base; `--lm smollm2`)
is tuned through LoRA adapters (`--adapter auto` picks them above 50 M
parameters; `full` or `lora` forces one): the KL reference is the same model
with the adapters off, so memory holds one copy. OUT/adapter keeps the adapters
(what `--resume` continues); OUT/policy is the base with them merged, an
ordinary model directory that `--lm OUT/policy` or `[policy] lm =
"OUT/policy"` loads and the CTranslate2 converter turns into the fast engine.
Rollouts are sampled in torch from the policy being trained (on-policy), not by
the CTranslate2 engine. Example (2 CPU cores)::

    nice pepper-app policy train --lm gemma3-270m --steps 16 --batch 8 --epochs 2 \
        --lr 3e-4 --out runs/ppo-gemma

Rollouts stop at the first sentence end (lm-human-preferences' truncation);
`--whole-reply` samples to the end of text or the first line break (the next
turn) instead, so PPO trains every sentence the live policy says (give a
`--response-length` as long as the live reply, 24 tokens for the embedded model).
"""

from __future__ import annotations

import argparse
import math
import shlex
from pathlib import Path
from typing import Any

from pepper_app.core.errors import UsageError
from pepper_app.policy.kl import DEFAULT_HORIZON_UPDATES, MIN_HORIZON_UPDATES


def add_parser(sub: Any) -> None:
    """Register `pepper-app policy train` and its options on the sub-parsers `sub`."""
    parser = sub.add_parser(
        "train",
        help="PPO-tune the GPT policy on the psychological reward (KL-penalised)",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "--lm", default=None, help="base LM: hub id or directory (default: embedded)"
    )
    parser.add_argument(
        "--adapter",
        choices=("auto", "full", "lora"),
        default="auto",
        help="how the policy learns: LoRA adapters ('auto': for a base above 50 M parameters) "
        "or the whole model",
    )
    parser.add_argument(
        "--contexts", default="corpus", help="'corpus' (default) or 'meld:DIR' (MELD CSVs in DIR)"
    )
    parser.add_argument("--steps", type=int, default=60, help="total PPO steps of the run")
    parser.add_argument("--batch", type=int, default=16, help="rollouts per PPO step")
    parser.add_argument("--minibatches", type=int, default=1, help="minibatches per PPO epoch")
    parser.add_argument("--epochs", type=int, default=4, help="PPO epochs over each batch")
    parser.add_argument("--response-length", type=int, default=16, help="max response tokens")
    parser.add_argument(
        "--whole-reply",
        action="store_true",
        help="sample whole replies (to end of text or a line break, as the live policy says "
        "them) rather than stopping at the first sentence end",
    )
    parser.add_argument("--lr", type=float, default=None, help="Adam learning rate (1e-4)")
    parser.add_argument("--kl", choices=("fixed", "adaptive"), default="adaptive")
    parser.add_argument("--beta", type=float, default=0.15, help="initial KL coefficient")
    parser.add_argument("--kl-target", type=float, default=6.0, help="adaptive KL target (nats)")
    parser.add_argument(
        "--kl-horizon-updates",
        type=float,
        default=DEFAULT_HORIZON_UPDATES,
        help="adaptive horizon in PPO updates: beta moves by at most 0.2/H per update "
        f"(default {DEFAULT_HORIZON_UPDATES:g})",
    )
    # The old flag counted episodes; it stays only to refuse it (an argparse prefix
    # match would otherwise read an episode count as updates).
    parser.add_argument("--kl-horizon", type=float, default=None, help=argparse.SUPPRESS)
    parser.add_argument(
        "--reward",
        default="minilm",
        help="'minilm' (default), 'lm' (Algorithm 1 head in OUT/reward_lm, fit from --meld "
        "if absent) or 'lm:DIR' (a saved head)",
    )
    parser.add_argument("--meld", type=Path, default=None, help="MELD directory for --reward lm")
    parser.add_argument(
        "--coherence-weight",
        type=float,
        default=0.0,
        help="weight of the coherence term beside the reward (0 = off, the paper's reward alone)",
    )
    parser.add_argument(
        "--coherence-relevance", type=float, default=1.0, help="relevance part of the term"
    )
    parser.add_argument(
        "--coherence-congruence", type=float, default=1.0, help="congruence part of the term"
    )
    parser.add_argument(
        "--ptx-coef",
        type=float,
        default=0.0,
        help="weight of the pre-training loss mixed into each update (0 = off; PPO-ptx)",
    )
    parser.add_argument(
        "--ptx-batch", type=int, default=16, help="corpus examples per update for --ptx-coef"
    )
    parser.add_argument("--out", type=Path, required=True, help="checkpoint directory")
    parser.add_argument("--resume", action="store_true", help="continue the checkpoint in --out")
    parser.add_argument("--save-every", type=int, default=10, help="checkpoint every N steps")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--device", choices=("auto", "cpu", "cuda"), default="auto")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--json", action="store_true", help="print a one-line JSON summary last")
    parser.set_defaults(handler=run)


def _check_args(args: argparse.Namespace) -> None:
    _check_counts(args)
    _check_kl(args)
    if args.lr is not None and not 0.0 < args.lr < 1.0:
        raise UsageError(f"--lr {args.lr}: expected a learning rate in (0, 1)")
    for name in ("coherence_weight", "coherence_relevance", "coherence_congruence", "ptx_coef"):
        value = getattr(args, name)
        if not 0.0 <= value <= 100.0:
            flag = "--" + name.replace("_", "-")
            raise UsageError(f"{flag} {value}: expected a number in [0, 100]")
    from pepper_app.policy.reward_spec import check_reward_spec

    check_reward_spec(args.reward)


def _check_counts(args: argparse.Namespace) -> None:
    for name, low in (
        ("steps", 1),
        ("batch", 1),
        ("minibatches", 1),
        ("epochs", 1),
        ("ptx_batch", 1),
    ):
        if getattr(args, name) < low:
            flag = "--" + name.replace("_", "-")
            raise UsageError(f"{flag} {getattr(args, name)}: expected an integer >= {low}")
    if args.response_length < 1:
        raise UsageError(f"--response-length {args.response_length}: expected an integer >= 1")
    if args.minibatches > args.batch:
        raise UsageError(f"--minibatches {args.minibatches}: expected at most --batch {args.batch}")
    if args.save_every < 1:
        raise UsageError(f"--save-every {args.save_every}: expected an integer >= 1")


def _check_kl(args: argparse.Namespace) -> None:
    if not args.beta >= 0.0:
        raise UsageError(f"--beta {args.beta}: expected a number >= 0")
    if not args.kl_target > 0.0:
        raise UsageError(f"--kl-target {args.kl_target}: expected a number of nats > 0")
    if args.kl_horizon is not None:
        raise UsageError(
            f"--kl-horizon {args.kl_horizon}: the horizon no longer counts episodes; give "
            f"--kl-horizon-updates {args.kl_horizon / max(args.batch, 1):g} "
            "(episodes / --batch) for the same beta law"
        )
    horizon = args.kl_horizon_updates
    if not (math.isfinite(horizon) and horizon >= MIN_HORIZON_UPDATES):
        raise UsageError(
            f"--kl-horizon-updates {horizon}: expected a finite number of PPO updates "
            f">= {MIN_HORIZON_UPDATES:g}"
        )
    if args.kl == "adaptive" and args.beta == 0.0:
        raise UsageError("--beta 0 with --kl adaptive: an adaptive beta must start above 0")


def run(args: argparse.Namespace) -> int:
    """Run PPO on the policy and save checkpoints, the history and its plot.

    Args:
        args: the parsed command line of `pepper-app policy train`.

    Returns:
        The process exit code: 0 on success.

    Raises:
        UsageError: a count or size out of range (module docstring).
        PepperAppError: from the libraries it drives; `main` prints it on one line
            and exits with its code.
    """
    _check_args(args)
    from pepper_app.policy.contexts import parse_contexts

    parse_contexts(args.contexts)
    from pepper_app.cli.output import emit_json
    from pepper_app.policy.coherence_reward import CoherenceRewardConfig
    from pepper_app.policy.ppo import PPOConfig
    from pepper_app.policy.pretrain_mix import PretrainMixConfig
    from pepper_app.training.ppo_train import PPORun, train_ppo

    overrides: dict[str, Any] = {} if args.lr is None else {"learning_rate": args.lr}
    run_spec = PPORun(
        lm=None if args.lm is None else str(args.lm),
        contexts=args.contexts,
        reward=args.reward,
        config=PPOConfig(
            batch_size=args.batch,
            minibatches=args.minibatches,
            ppo_epochs=args.epochs,
            response_length=args.response_length,
            stop_at_sentence_end=not args.whole_reply,
            kl=args.kl,
            beta=args.beta,
            kl_target=args.kl_target,
            kl_horizon_updates=args.kl_horizon_updates,
            seed=args.seed,
            **overrides,
        ),
        coherence=CoherenceRewardConfig(
            weight=args.coherence_weight,
            relevance=args.coherence_relevance,
            congruence=args.coherence_congruence,
        ),
        pretrain_mix=PretrainMixConfig(coef=args.ptx_coef, batch_size=args.ptx_batch),
        adapter=args.adapter,
    )
    command = " ".join(shlex.quote(a) for a in ["pepper-app", "policy", "train", *_argv(args)])
    out: Path = args.out
    summary = train_ppo(
        out,
        args.steps,
        run_spec,
        resume=args.resume,
        command=command,
        meld=args.meld,
        save_every=args.save_every,
        device=args.device,
        progress=not args.no_progress,
    )
    print(
        f"{summary['steps']} steps in {summary['seconds']:.0f} s: reward "
        f"{summary['reward_first']:.3f} +- {summary['reward_first_ci95']:.3f} -> "
        f"{summary['reward_last']:.3f} +- {summary['reward_last_ci95']:.3f} (mean of the "
        f"first/last {summary['window_steps']} steps, 95% CI), KL "
        f"{summary['kl_last']:.2f} nats, beta {summary['beta']:.4f}; checkpoint {out}, "
        f"plot {out / 'train.png'}"
    )
    if args.json:
        emit_json(summary)
    return 0


def _argv(args: argparse.Namespace) -> list[str]:
    parts = ["--contexts", args.contexts, "--steps", str(args.steps), "--batch", str(args.batch)]
    parts += ["--kl", args.kl, "--beta", str(args.beta), "--kl-target", str(args.kl_target)]
    if args.kl == "adaptive":
        parts += ["--kl-horizon-updates", f"{args.kl_horizon_updates:g}"]
    parts += ["--reward", args.reward, "--out", str(args.out), "--seed", str(args.seed)]
    if args.whole_reply:
        parts += ["--whole-reply", "--response-length", str(args.response_length)]
    if args.coherence_weight != 0.0:
        parts += ["--coherence-weight", str(args.coherence_weight)]
        parts += ["--coherence-relevance", str(args.coherence_relevance)]
        parts += ["--coherence-congruence", str(args.coherence_congruence)]
    if args.ptx_coef != 0.0:
        parts += ["--ptx-coef", str(args.ptx_coef), "--ptx-batch", str(args.ptx_batch)]
    if args.adapter != "auto":
        parts += ["--adapter", args.adapter]
    if args.lm is not None:
        parts = ["--lm", str(args.lm), *parts]
    return parts
