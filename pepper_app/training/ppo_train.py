"""A PPO run of the GPT policy on the psychological reward, checkpointed and resumable.

`train_ppo` is what `pepper-app policy train` runs: it starts a run in `out` (or
continues the checkpoint there up to `steps` in all, taking exactly the steps an
uninterrupted run would have), logs reward, KL, beta, entropy and value loss to
OUT/train.rrd and OUT/train.png, checkpoints to OUT (the policy in OUT/policy)
and writes OUT/MODEL_CARD.md saying what the run optimised.

A large base (a pretrained LM such as gemma-3-270m: `run.adapter` 'auto' picks
LoRA above `pepper_app.policy.adapters.LORA_ABOVE_PARAMS` parameters) is tuned
through LoRA adapters on the loaded model itself: the frozen reference is the
same model with its adapters off, so the run holds one copy of the base.
OUT/adapter keeps the adapters (what `--resume` continues) and OUT/policy the
merged model, an ordinary model directory for `--lm OUT/policy` and the
CTranslate2 converter. A small base (the embedded GPT) is tuned whole on a
copy, as before.
"""

from __future__ import annotations

import copy
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import torch

from pepper_app.core.errors import UsageError
from pepper_app.core.model_card import CardSection, bullets, write_model_card
from pepper_app.policy.adapters import AdapterDisabled, load_lora, resolve_mode, wrap_lora
from pepper_app.policy.checkpoint import (
    ADAPTER_DIR,
    Checkpoint,
    read_checkpoint,
    restore,
    save_checkpoint,
)
from pepper_app.policy.coherence_reward import CoherenceRewardConfig
from pepper_app.policy.contexts import load_contexts
from pepper_app.policy.lm import LoadedLM, default_lm_dir, load_lm, parameter_count
from pepper_app.policy.ppo import PPOConfig, PPOTrainer
from pepper_app.policy.pretrain_mix import PretrainMix, PretrainMixConfig
from pepper_app.policy.reward_spec import build_coherence, build_reward
from pepper_app.record.recording import Viz

PLOTTED = ("reward", "kl", "beta", "entropy", "value_loss")
GEMMA_MODEL_TYPES = frozenset({"gemma3_text", "gemma3"})


@dataclass(frozen=True)
class PPORun:
    """What a run trains: base LM, contexts, reward, PPO settings, coherence term, mix.

    `lm` None is the embedded LM. `adapter` is 'auto', 'full' (the whole model
    learns, on a copy) or 'lora' (`pepper_app.policy.adapters`). A resumed run
    takes all of these from its checkpoint (`contexts` and `reward` from here
    only where an old checkpoint lacks them; a checkpoint without `adapter` was
    trained whole).
    """

    lm: str | None
    contexts: str
    reward: str
    config: PPOConfig
    coherence: CoherenceRewardConfig
    pretrain_mix: PretrainMixConfig
    adapter: str = "auto"


def build_pretrain_mix(config: PretrainMixConfig, model: Any, tokenizer: Any) -> PretrainMix | None:
    """The pre-training mix on the shipped corpus's training split (None when off)."""
    if not config.active:
        return None
    from pepper_app.policy.ppo import resolve_pad_id
    from pepper_app.policy.pretrain_mix import corpus_texts

    eos = tokenizer.eos_token or ""
    max_tokens = int(getattr(model.config, "n_positions", 0) or tokenizer.model_max_length)
    return PretrainMix(
        config,
        corpus_texts(eos),
        tokenizer,
        pad_id=resolve_pad_id(tokenizer),
        max_tokens=min(max_tokens, 1024),
    )


def _coherence_line(coherence: dict[str, Any]) -> str:
    if coherence["weight"] == 0.0:
        return "off: the score is the psychological reward alone"
    return (
        f"on: score = r + {coherence['weight']} * ({coherence['relevance']} * "
        f"min(cos(user line, response), {coherence['relevance_cap']}) - "
        f"{coherence['congruence']} * [stance does not fit the mood]) "
        "(pepper_app.policy.coherence_reward)"
    )


def _kl_line(cfg: dict[str, Any]) -> str:
    if cfg.get("kl") == "adaptive":
        return (
            f"adaptive: beta from {cfg['beta']:g} towards a KL of {cfg['kl_target']:g} nats, "
            f"horizon {cfg['kl_horizon_updates']:g} PPO updates"
        )
    return f"fixed: beta {cfg['beta']:g}"


def _adapter_line(meta: dict[str, Any]) -> str:
    if meta.get("adapter") != "lora":
        return "the whole model"
    from pepper_app.policy.adapters import LORA_ALPHA, LORA_RANK

    return (
        f"LoRA adapters (rank {LORA_RANK}, alpha {LORA_ALPHA}, "
        f"{meta.get('adapter_parameters', 0):,} parameters) in `adapter/`; `policy/` is the base "
        "with them merged; the KL reference is the base with the adapters off"
    )


def write_card(out: Path, meta: dict[str, Any], summary: dict[str, Any]) -> Path:
    """OUT/MODEL_CARD.md: what the run optimised, how, and where its training ended."""
    ptx = meta["pretrain_mix"]
    mix = (
        "off"
        if ptx["coef"] == 0.0
        else f"on: each update's loss + {ptx['coef']} * the LM loss on {ptx['batch_size']} "
        "corpus training examples (pepper_app.policy.pretrain_mix)"
    )
    cfg = meta["config"]
    whole = not cfg.get("stop_at_sentence_end", True)
    rollouts = (
        "whole replies (to end of text or a line break)" if whole else "to the first sentence end"
    )
    lines = [
        f"base LM: `{meta['lm']}`",
        f"tuned: {_adapter_line(meta)}",
        f"contexts: `{meta['contexts']}` (train split), prompted "
        f"{meta.get('prompt_style', 'corpus')} (as the live policy prompts this LM)",
        f"reward: `{meta['reward']}` (the psychological reward r)",
        f"coherence term: {_coherence_line(meta['coherence_reward'])}",
        f"pre-training mix: {mix}",
        f"rollouts: {rollouts}, at most {cfg['response_length']} tokens",
        f"KL penalty: {_kl_line(cfg)}",
        f"steps: {summary['steps']} of batch {summary['batch']}, "
        f"{summary['seconds']:.0f} s this run",
        f"score PPO maximised, mean of the first/last {summary['window_steps']} steps: "
        f"{summary['reward_first']:.3f} +- {summary['reward_first_ci95']:.3f} -> "
        f"{summary['reward_last']:.3f} +- {summary['reward_last_ci95']:.3f} (95% CI)",
    ]
    if summary.get("psych_reward_last") is not None:
        lines.append(
            f"r alone, last: {summary['psych_reward_last']:.3f}; term, last: "
            f"{summary['bonus_last']:.3f}"
        )
    lines.append(
        f"KL to the reference, last: {summary['kl_last']:.2f} nats; beta {summary['beta']:.4f}"
    )
    if meta.get("base_model_type") in GEMMA_MODEL_TYPES:
        lines.append(
            "licence: a derivative of google/gemma-3-270m, so the Gemma Terms of Use apply "
            "(not an OSI licence); the embedded GPT or SmolLM2 (Apache-2.0) avoid them"
        )
    reproduce = (
        f"    {meta['command']}\n\n"
        'Load it with `--lm OUT/policy` (or `[policy] lm = "OUT/policy"`); score it with '
        "`pepper-app policy eval --model OUT` and "
        "`python benchmarks/bench_dialogue.py --ppo OUT`."
    )
    return write_model_card(
        out, "PPO-tuned GPT policy", bullets(lines), [CardSection("Reproduce", reproduce)]
    )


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


def window_ci95(steps: Sequence[dict[str, float]], batch: int) -> float:
    """Half-width of the normal 95% interval of the mean reward over these steps' episodes.

    Each step records its batch's mean and sample sd ("reward_sd"); the episodes of
    the window pool both the spread within steps and between them. NaN when a
    step lacks its sd (saved before it was recorded) or there are under 2 episodes.
    """
    n = batch * len(steps)
    if n < 2 or any("reward_sd" not in h for h in steps):
        return float("nan")
    mean = _mean([h["reward"] for h in steps])
    within = sum(h["reward_sd"] ** 2 * (batch - 1) for h in steps)
    between = sum(batch * (h["reward"] - mean) ** 2 for h in steps)
    variance = (within + between) / (n - 1)
    return 1.96 * math.sqrt(variance / n)


def _resumed(
    out: Path, steps: int, given: PPORun, say: Callable[[str], None]
) -> tuple[PPORun, Checkpoint]:
    """The run recorded in `out`'s checkpoint (refused when it is already at `steps`)."""
    ckpt = read_checkpoint(out)
    config = PPOConfig.from_dict(ckpt.meta["config"])
    if "kl_horizon" in ckpt.meta["config"] and config.kl == "adaptive":
        say(
            f"converted the checkpoint's KL horizon of {ckpt.meta['config']['kl_horizon']:g} "
            f"episodes to {config.kl_horizon_updates:g} PPO updates (batch "
            f"{config.batch_size}): the same beta law"
        )
    run = PPORun(
        lm=str(ckpt.meta["lm"]),
        contexts=str(ckpt.meta.get("contexts", given.contexts)),
        reward=str(ckpt.meta.get("reward", given.reward)),
        config=config,
        coherence=CoherenceRewardConfig.from_dict(ckpt.meta.get("coherence_reward")),
        pretrain_mix=PretrainMixConfig.from_dict(ckpt.meta.get("pretrain_mix")),
        adapter=str(ckpt.meta.get("adapter", "full")),
    )
    if ckpt.step >= steps:
        raise UsageError(
            f"--resume --steps {steps}: the checkpoint in {out} is already at step "
            f"{ckpt.step}; expected a larger total --steps"
        )
    return run, ckpt


def _summary(
    out: Path,
    run: PPORun,
    trainer: PPOTrainer,
    history: Sequence[dict[str, float]],
    steps_this_run: int,
    seconds: float,
) -> dict[str, Any]:
    window = max(1, min(5, len(history) // 4))
    last = history[-window:]
    split = all("psych_reward" in h for h in last)
    with_mix = all("ptx_loss" in h for h in last)
    return {
        "verb": "policy train",
        "out": str(out),
        "lm": run.lm,
        "steps": trainer.global_step,
        "steps_this_run": steps_this_run,
        "batch": run.config.batch_size,
        "reward_first": _mean([h["reward"] for h in history[:window]]),
        "reward_first_ci95": window_ci95(history[:window], run.config.batch_size),
        "reward_last": _mean([h["reward"] for h in last]),
        "reward_last_ci95": window_ci95(last, run.config.batch_size),
        "window_steps": window,
        "kl_last": _mean([h["kl"] for h in last]),
        "psych_reward_last": _mean([h["psych_reward"] for h in last]) if split else None,
        "bonus_last": _mean([h["bonus"] for h in last]) if split else None,
        "coherence_reward": run.coherence.to_dict(),
        "pretrain_mix": run.pretrain_mix.to_dict(),
        "ptx_loss_last": _mean([h["ptx_loss"] for h in last]) if with_mix else None,
        "beta": trainer.kl_ctl.value,
        "seconds": seconds,
        "recording": str(out / "train.rrd"),
        "plot": str(out / "train.png"),
        "model_card": str(out / "MODEL_CARD.md"),
    }


class _Logger:
    """Each step's statistics to the run's rerun recording."""

    def __init__(self, out: Path) -> None:
        self.viz = Viz(
            out / "train.rrd", recording_id=f"ppo-{out.name}", application_id="pepper-app-ppo"
        )

    def __call__(self, stats: dict[str, float]) -> None:
        self.viz.set_time(stats["step"], int(stats["step"]))
        for key in (*PLOTTED, "policy_loss", "clipfrac", "response_length"):
            self.viz.log_scalar(f"ppo/{key}", stats[key])
        for key in ("psych_reward", "bonus", "ptx_loss"):
            if key in stats:
                self.viz.log_scalar(f"ppo/{key}", stats[key])


def context_style(lm: LoadedLM) -> str:
    """The prompt style PPO trains `lm` on: few-shot for a base the live policy prompts so.

    The live policy's own choice (`pepper_app.policy.gpt.prompt_style`); a chat
    model, which PPO has no chat contexts for, trains on the corpus format.
    """
    from pepper_app.policy.gpt import prompt_style

    return "fewshot" if prompt_style(lm) == "fewshot" else "corpus"


def _policy_and_reference(
    base: LoadedLM, mode: str, resume_from: Path | None, device: str
) -> tuple[Any, Any]:
    """(policy, frozen reference) for `mode`, fresh or as saved in `resume_from`.

    LoRA: the adapters go onto the loaded base itself and the reference is that
    model with them off. Full: the policy is a copy of the base (or the saved
    policy), the reference the base.
    """
    if mode == "lora":
        policy = (
            wrap_lora(base.model)
            if resume_from is None
            else load_lora(base.model, resume_from / ADAPTER_DIR, trainable=True)
        )
        return policy, AdapterDisabled(policy)
    if resume_from is None:
        return copy.deepcopy(base.model), base.model
    return load_lm(resume_from / "policy", device=device).model, base.model


def train_ppo(
    out: Path,
    steps: int,
    run: PPORun,
    *,
    resume: bool = False,
    command: str = "train_ppo()",
    meld: Path | None = None,
    save_every: int = 10,
    device: str = "auto",
    progress: bool = True,
    say: Callable[[str], None] = print,
) -> dict[str, Any]:
    """Run PPO on the policy up to `steps` in all; save checkpoints, history, plot and card.

    Args:
        out: the run's directory (checkpoint, policy, recording, plot, card).
        steps: the run's total PPO steps (a resumed run takes only the rest).
        run: what a fresh run trains (`resume` reads it from the checkpoint instead).
        resume: continue the checkpoint in `out`.
        command: the command line the card and checkpoint record as the way to reproduce it.
        meld: MELD directory to fit an LM reward head from (`run.reward` 'lm').
        save_every: checkpoint every this many steps (and at the end).
        device: 'auto', 'cpu' or 'cuda'.
        progress: show a progress bar.
        say: where progress lines go.

    Returns:
        The run's summary (the `--json` line of `pepper-app policy train`).

    Raises:
        UsageError: `out` holds a checkpoint and `resume` is off, or the checkpoint is
            already at `steps`; `run.reward` 'lm' with no head yet and no `meld`.
        ConfigError: the PPO settings are out of range.
        KeyboardInterrupt: after saving a checkpoint at the step reached.
    """
    history: list[dict[str, float]] = []
    ckpt: Checkpoint | None = None
    if resume:
        run, ckpt = _resumed(out, steps, run, say)
        history = list(ckpt.meta.get("history", []))
    elif (out / "checkpoint.json").exists():
        raise UsageError(
            f"--out {out}: holds a checkpoint already; pass --resume to continue it "
            "or choose another --out"
        )
    else:
        run = replace(run, lm=run.lm if run.lm is not None else str(default_lm_dir()))
    assert run.lm is not None
    run.config.validate()
    torch.manual_seed(run.config.seed)
    base = load_lm(run.lm, device=device)
    style = (
        str(ckpt.meta.get("prompt_style", "corpus")) if ckpt is not None else context_style(base)
    )
    contexts = load_contexts(run.contexts, held_out=False, style=style)
    mode = resolve_mode(run.adapter, parameter_count(base.model))
    policy, ref = _policy_and_reference(base, mode, out if ckpt is not None else None, device)
    reward = build_reward(run.reward, out, meld, ref, base.tokenizer, run.lm, say=say)
    coherence = build_coherence(run.coherence, reward)
    mix = build_pretrain_mix(run.pretrain_mix, policy, base.tokenizer)
    trainer = PPOTrainer(policy, ref, base.tokenizer, run.config, pretrain_mix=mix)
    trained = sum(p.numel() for p in policy.parameters() if p.requires_grad)
    if ckpt is not None:
        restore(trainer, ckpt)
        say(f"resumed {out} at step {trainer.global_step}")
    meta: dict[str, Any] = {
        "lm": run.lm,
        "contexts": run.contexts,
        "reward": run.reward,
        "coherence_reward": run.coherence.to_dict(),
        "pretrain_mix": run.pretrain_mix.to_dict(),
        "config": run.config.to_dict(),
        "command": command,
        "adapter": mode,
        "prompt_style": style,
        "base_model_type": getattr(base.model.config, "model_type", None),
        "adapter_parameters": trained if mode == "lora" else 0,
    }
    out.mkdir(parents=True, exist_ok=True)
    log = _Logger(out)
    start = time.perf_counter()
    for past in history:
        log(past)

    def save() -> None:
        save_checkpoint(trainer, out, {**meta, "history": history})

    def on_step(step: int, stats: dict[str, float], rollout: Any) -> None:
        history.append(stats)
        log(stats)
        log.viz.log_transcript("policy", rollout.responses[0])
        if step % save_every == 0:
            save()

    remaining = steps - trainer.global_step
    try:
        trainer.train(
            contexts,
            reward,
            remaining,
            on_step=on_step,
            progress=progress,
            bonus=None if coherence is None else coherence.bonus,
        )
    except KeyboardInterrupt:
        save()
        log.viz.close()
        say(f"interrupted: checkpoint at step {trainer.global_step} saved in {out}")
        raise
    save()
    log.viz.close()
    plot_history(history, out / "train.png")
    summary = _summary(out, run, trainer, history, remaining, time.perf_counter() - start)
    write_card(out, meta, summary)
    return summary
