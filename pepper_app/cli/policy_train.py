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

Rollouts stop at the first sentence end (lm-human-preferences' truncation);
`--whole-reply` samples to the end of text or the first line break (the next
turn) instead, so PPO trains every sentence the live policy says (give a
`--response-length` as long as the live reply, 24 tokens for the embedded model).
"""

from __future__ import annotations

import argparse
import copy
import math
import shlex
import time
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from pepper_app.core.errors import UsageError
from pepper_app.policy.kl import DEFAULT_HORIZON_UPDATES, MIN_HORIZON_UPDATES

if TYPE_CHECKING:
    from pepper_app.policy.coherence_reward import CoherenceReward, CoherenceRewardConfig
    from pepper_app.policy.pretrain_mix import PretrainMix, PretrainMixConfig
    from pepper_app.policy.reward import RewardModel

PLOTTED = ("reward", "kl", "beta", "entropy", "value_loss")
REWARDS = ("minilm", "lm")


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
    if args.lr is not None and not 0.0 < args.lr < 1.0:
        raise UsageError(f"--lr {args.lr}: expected a learning rate in (0, 1)")
    for name in ("coherence_weight", "coherence_relevance", "coherence_congruence", "ptx_coef"):
        value = getattr(args, name)
        if not 0.0 <= value <= 100.0:
            flag = "--" + name.replace("_", "-")
            raise UsageError(f"{flag} {value}: expected a number in [0, 100]")
    reward_kind = args.reward.split(":", 1)[0]
    if reward_kind not in REWARDS or (reward_kind == "minilm" and args.reward != "minilm"):
        raise UsageError(f"--reward {args.reward!r}: expected 'minilm', 'lm' or 'lm:DIR'")


def parse_contexts(spec: str) -> tuple[str, Path | None]:
    """'corpus' or 'meld:DIR' -> (kind, directory)."""
    if spec == "corpus":
        return "corpus", None
    if spec.startswith("meld:") and len(spec) > 5:
        return "meld", Path(spec[5:])
    raise UsageError(f"--contexts {spec!r}: expected 'corpus' or 'meld:DIR'")


def load_contexts(spec: str, *, held_out: bool) -> list[str]:
    """Prompts in the corpus format: the training split, or the held-out one for eval."""
    from pepper_app.core.dialogue import DialogueTurn
    from pepper_app.policy.prompting import format_prompt

    kind, directory = parse_contexts(spec)
    if kind == "corpus":
        from pepper_app.policy.corpus import load_corpus

        return [e.prompt() for e in load_corpus(split="held_out" if held_out else "train")]
    from pepper_app.affect.meld import dialogue_contexts, load_meld, split_path

    assert directory is not None
    utterances = load_meld(split_path(directory, "dev" if held_out else "train"))
    previous = dialogue_contexts(utterances, 1)
    return [
        format_prompt(
            "chat",
            u.text,
            u.emotion,
            tuple(DialogueTurn("robot", text) for text in before),
        )
        for u, before in zip(utterances, previous, strict=True)
    ]


def build_reward(
    spec: str, out: Path | None, meld: Path | None, lm: Any, tokenizer: Any, lm_name: str
) -> RewardModel:
    """The reward model named by --reward (an LM head is fit on MELD once, then reused)."""
    from pepper_app.policy.reward import LMRewardModel, MiniLMRewardModel

    if spec == "minilm":
        return MiniLMRewardModel()
    if spec.startswith("lm:"):
        return LMRewardModel.load(Path(spec[3:]), lm, tokenizer)
    head_dir = None if out is None else out / "reward_lm"
    if head_dir is not None and head_dir.is_dir():
        return LMRewardModel.load(head_dir, lm, tokenizer)
    if meld is None:
        raise UsageError(
            "--reward lm: no reward head yet; give --meld DIR (MELD train/dev CSVs) to fit one, "
            "or --reward lm:DIR for a saved head"
        )
    from pepper_app.affect.meld import load_meld, split_path

    train = load_meld(split_path(meld, "train"))
    dev = load_meld(split_path(meld, "dev"))
    print(f"fitting the LM reward head on MELD ({len(train)} train, {len(dev)} dev) ...")
    model, report = LMRewardModel.fit(lm, tokenizer, train, dev)
    print(
        f"reward head: dev weighted-F1 {report.dev_weighted_f1:.3f}, accuracy "
        f"{report.dev_accuracy:.3f}, (V, A) MSE {report.dev_va_mse:.3f}"
    )
    if head_dir is not None:
        model.save(head_dir, lm_name=lm_name, report=report)
    return model


def build_coherence(config: CoherenceRewardConfig, reward: RewardModel) -> CoherenceReward | None:
    """The training coherence term (None when off), reading stances with the text model.

    The MiniLM reward's text model is reused; with an LM reward head the packaged
    text model is loaded for the stance.
    """
    if not config.active:
        return None
    from pepper_app.policy.coherence_reward import CoherenceReward
    from pepper_app.policy.reward import MiniLMRewardModel

    if isinstance(reward, MiniLMRewardModel):
        text_model = reward.model
    else:
        from pepper_app.affect.text import TextAffectModel

        text_model = TextAffectModel.load_default()

    def emotions(texts: Sequence[str]) -> Any:
        return text_model.predict_arrays(list(texts))[0]

    return CoherenceReward(config, emotions=emotions)


def build_pretrain_mix(config: PretrainMixConfig, model: Any, tokenizer: Any) -> PretrainMix | None:
    """The pre-training mix on the shipped corpus's training split (None when off)."""
    if not config.active:
        return None
    from pepper_app.policy.ppo import resolve_pad_id
    from pepper_app.policy.pretrain_mix import PretrainMix, corpus_texts

    eos = tokenizer.eos_token or ""
    max_tokens = int(getattr(model.config, "n_positions", 0) or tokenizer.model_max_length)
    return PretrainMix(
        config,
        corpus_texts(eos),
        tokenizer,
        pad_id=resolve_pad_id(tokenizer),
        max_tokens=min(max_tokens, 1024),
    )


def model_card(meta: dict[str, Any], summary: dict[str, Any]) -> str:
    """OUT/MODEL_CARD.md: what the run optimised, how, and where its training ended."""
    coherence = meta["coherence_reward"]
    if coherence["weight"] == 0.0:
        term = "off: the score is the psychological reward alone"
    else:
        term = (
            f"on: score = r + {coherence['weight']} * ({coherence['relevance']} * "
            f"min(cos(user line, response), {coherence['relevance_cap']}) - "
            f"{coherence['congruence']} * [stance does not fit the mood]) "
            "(pepper_app.policy.coherence_reward)"
        )
    ptx = meta["pretrain_mix"]
    mix = (
        "off"
        if ptx["coef"] == 0.0
        else f"on: each update's loss + {ptx['coef']} * the LM loss on {ptx['batch_size']} "
        "corpus training examples (pepper_app.policy.pretrain_mix)"
    )
    whole = not meta["config"].get("stop_at_sentence_end", True)
    rollouts = (
        "whole replies (to end of text or a line break)" if whole else "to the first sentence end"
    )
    cfg = meta["config"]
    if cfg.get("kl") == "adaptive":
        kl = (
            f"adaptive: beta from {cfg['beta']:g} towards a KL of {cfg['kl_target']:g} nats, "
            f"horizon {cfg['kl_horizon_updates']:g} PPO updates"
        )
    else:
        kl = f"fixed: beta {cfg['beta']:g}"
    lines = [
        "# PPO-tuned GPT policy",
        "",
        f"- base LM: `{meta['lm']}`",
        f"- contexts: `{meta['contexts']}` (train split)",
        f"- reward: `{meta['reward']}` (the psychological reward r)",
        f"- coherence term: {term}",
        f"- pre-training mix: {mix}",
        f"- rollouts: {rollouts}, at most {meta['config']['response_length']} tokens",
        f"- KL penalty: {kl}",
        f"- steps: {summary['steps']} of batch {summary['batch']}, "
        f"{summary['seconds']:.0f} s this run",
        f"- score PPO maximised, first/last steps: {summary['reward_first']:.3f} -> "
        f"{summary['reward_last']:.3f}",
    ]
    if summary.get("psych_reward_last") is not None:
        lines.append(
            f"- r alone, last: {summary['psych_reward_last']:.3f}; term, last: "
            f"{summary['bonus_last']:.3f}"
        )
    lines += [
        f"- KL to the reference, last: {summary['kl_last']:.2f} nats; beta {summary['beta']:.4f}",
        "",
        "Reproduce:",
        "",
        f"    {meta['command']}",
        "",
        "Load it with `--lm OUT/policy`; score it with "
        "`python benchmarks/bench_dialogue.py --ppo OUT`.",
        "",
    ]
    return "\n".join(lines)


def plot_history(history: Sequence[dict[str, float]], path: Path) -> None:
    """Plot each `PLOTTED` statistic against the PPO step into the PNG at `path`."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(PLOTTED), 1, figsize=(7, 2.0 * len(PLOTTED)), sharex=True)
    steps = [h["step"] for h in history]
    for ax, key in zip(axes, PLOTTED, strict=True):
        ax.plot(steps, [h[key] for h in history], lw=1.2)
        ax.set_ylabel(key)
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("PPO step")
    fig.suptitle("PPO training (lm-human-preferences)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _mean(values: Sequence[float]) -> float:
    return sum(values) / len(values) if values else float("nan")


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
    parse_contexts(args.contexts)
    import torch

    from pepper_app.cli.output import emit_json
    from pepper_app.core.atomic import write_text
    from pepper_app.policy.checkpoint import read_checkpoint, restore, save_checkpoint
    from pepper_app.policy.coherence_reward import CoherenceRewardConfig
    from pepper_app.policy.lm import default_lm_dir, load_lm
    from pepper_app.policy.ppo import PPOConfig, PPOTrainer
    from pepper_app.policy.pretrain_mix import PretrainMixConfig
    from pepper_app.record.recording import Viz

    out: Path = args.out
    history: list[dict[str, float]] = []
    if args.resume:
        ckpt = read_checkpoint(out)
        lm_name = str(ckpt.meta["lm"])
        config = PPOConfig.from_dict(ckpt.meta["config"])
        if "kl_horizon" in ckpt.meta["config"] and config.kl == "adaptive":
            print(
                f"converted the checkpoint's KL horizon of {ckpt.meta['config']['kl_horizon']:g} "
                f"episodes to {config.kl_horizon_updates:g} PPO updates (batch "
                f"{config.batch_size}): the same beta law"
            )
        history = list(ckpt.meta.get("history", []))
        contexts_spec = str(ckpt.meta.get("contexts", args.contexts))
        reward_spec = str(ckpt.meta.get("reward", args.reward))
        coherence_config = CoherenceRewardConfig.from_dict(ckpt.meta.get("coherence_reward"))
        mix_config = PretrainMixConfig.from_dict(ckpt.meta.get("pretrain_mix"))
        if ckpt.step >= args.steps:
            raise UsageError(
                f"--resume --steps {args.steps}: the checkpoint in {out} is already at step "
                f"{ckpt.step}; expected a larger total --steps"
            )
    else:
        if (out / "checkpoint.json").exists():
            raise UsageError(
                f"--out {out}: holds a checkpoint already; pass --resume to continue it "
                "or choose another --out"
            )
        lm_name = str(args.lm) if args.lm is not None else str(default_lm_dir())
        overrides: dict[str, Any] = {} if args.lr is None else {"learning_rate": args.lr}
        config = PPOConfig(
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
        )
        contexts_spec, reward_spec = args.contexts, args.reward
        coherence_config = CoherenceRewardConfig(
            weight=args.coherence_weight,
            relevance=args.coherence_relevance,
            congruence=args.coherence_congruence,
        )
        mix_config = PretrainMixConfig(coef=args.ptx_coef, batch_size=args.ptx_batch)
    config.validate()
    torch.manual_seed(config.seed)
    contexts = load_contexts(contexts_spec, held_out=False)
    base = load_lm(lm_name, device=args.device)
    if args.resume:
        policy = load_lm(out / "policy", device=args.device).model
    else:
        policy = copy.deepcopy(base.model)
    reward = build_reward(reward_spec, out, args.meld, base.model, base.tokenizer, lm_name)
    coherence = build_coherence(coherence_config, reward)
    mix = build_pretrain_mix(mix_config, policy, base.tokenizer)
    trainer = PPOTrainer(policy, base.model, base.tokenizer, config, pretrain_mix=mix)
    if args.resume:
        restore(trainer, ckpt)
        print(f"resumed {out} at step {trainer.global_step}")
    command = " ".join(shlex.quote(a) for a in ["pepper-app", "policy", "train", *_argv(args)])
    meta: dict[str, Any] = {
        "lm": lm_name,
        "contexts": contexts_spec,
        "reward": reward_spec,
        "coherence_reward": coherence_config.to_dict(),
        "pretrain_mix": mix_config.to_dict(),
        "config": config.to_dict(),
        "command": command,
    }
    out.mkdir(parents=True, exist_ok=True)
    viz = Viz(out / "train.rrd", recording_id=f"ppo-{out.name}", application_id="pepper-app-ppo")
    start = time.perf_counter()

    def log(stats: dict[str, float]) -> None:
        viz.set_time(stats["step"], int(stats["step"]))
        for key in (*PLOTTED, "policy_loss", "clipfrac", "response_length"):
            viz.log_scalar(f"ppo/{key}", stats[key])
        for key in ("psych_reward", "bonus", "ptx_loss"):
            if key in stats:
                viz.log_scalar(f"ppo/{key}", stats[key])

    for past in history:
        log(past)

    def on_step(step: int, stats: dict[str, float], rollout: Any) -> None:
        history.append(stats)
        log(stats)
        viz.log_transcript("policy", rollout.responses[0])
        if step % args.save_every == 0:
            save_checkpoint(trainer, out, {**meta, "history": history})

    remaining = args.steps - trainer.global_step
    try:
        trainer.train(
            contexts,
            reward,
            remaining,
            on_step=on_step,
            progress=not args.no_progress,
            bonus=None if coherence is None else coherence.bonus,
        )
    except KeyboardInterrupt:
        save_checkpoint(trainer, out, {**meta, "history": history})
        viz.close()
        print(f"interrupted: checkpoint at step {trainer.global_step} saved in {out}")
        raise
    save_checkpoint(trainer, out, {**meta, "history": history})
    viz.close()
    plot_history(history, out / "train.png")
    seconds = time.perf_counter() - start
    window = max(1, min(5, len(history) // 4))
    last = history[-window:]
    split = all("psych_reward" in h for h in last)
    with_mix = all("ptx_loss" in h for h in last)
    summary = {
        "verb": "policy train",
        "out": str(out),
        "lm": lm_name,
        "steps": trainer.global_step,
        "steps_this_run": remaining,
        "batch": config.batch_size,
        "reward_first": _mean([h["reward"] for h in history[:window]]),
        "reward_last": _mean([h["reward"] for h in history[-window:]]),
        "kl_last": _mean([h["kl"] for h in history[-window:]]),
        "psych_reward_last": _mean([h["psych_reward"] for h in last]) if split else None,
        "bonus_last": _mean([h["bonus"] for h in last]) if split else None,
        "coherence_reward": coherence_config.to_dict(),
        "pretrain_mix": mix_config.to_dict(),
        "ptx_loss_last": _mean([h["ptx_loss"] for h in last]) if with_mix else None,
        "beta": trainer.kl_ctl.value,
        "seconds": seconds,
        "recording": str(out / "train.rrd"),
        "plot": str(out / "train.png"),
        "model_card": str(out / "MODEL_CARD.md"),
    }
    write_text(out / "MODEL_CARD.md", model_card(meta, summary))
    print(
        f"{trainer.global_step} steps in {seconds:.0f} s: reward {summary['reward_first']:.3f} -> "
        f"{summary['reward_last']:.3f}, KL {summary['kl_last']:.2f} nats, "
        f"beta {summary['beta']:.4f}; checkpoint {out}, plot {out / 'train.png'}"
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
    if args.lm is not None:
        parts = ["--lm", str(args.lm), *parts]
    return parts
