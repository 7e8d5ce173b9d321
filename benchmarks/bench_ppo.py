"""Our PPO step vs TRL 1.12's experimental PPOTrainer, side by side in one run; the
online batch-1 update and the Respond latency with the embedded model; and the paper's
PPO and the online LoRA update on a pretrained base (gemma-3-270m).

    nice python benchmarks/bench_ppo.py            # installs TRL into benchmarks/.venv-trl
    nice python benchmarks/bench_ppo.py --online-only  # just the online update timings
    nice python benchmarks/bench_ppo.py --skip-trl --steps 4
    OMP_NUM_THREADS=1 nice python benchmarks/bench_ppo.py --base-only --base-lm gemma3-270m \
        --base-ppo-out runs/ppo-gemma --base-ppo-steps 12 --base-eval 48

`--base-lm` runs the pretrained-base part (`--base-only`: nothing else): PPO through
LoRA for `--base-ppo-steps` updates into `--base-ppo-out` (continued, or only read,
when that directory already holds a run), its reward over the first and last steps
with 95% CIs, KL and beta, then `policy eval` on `--base-eval` held-out contexts (the
tuned policy vs its reference, the same base with the adapters off: the paired reward
gain with its CI), and the online learner's LoRA update on that base, timed.

Both trainers get the same tiny GPT-2 (2 layers, 128 wide, a BPE vocabulary trained
here on the shipped corpus), the same prompts, batch 16, 16-token responses, 4 PPO
epochs over one minibatch, temperature 1, and a GPT-2 sequence classifier of the same
size as the reward model. TRL runs in its own venv (benchmarks/.venv-trl) that sees
this project's packages through a .pth file, so torch is not downloaded again (the
script checks `pip install trl==1.12.0 --dry-run` first) and TRL never becomes a
dependency. Timings are per PPO step (rollout + reward + 4 epochs), median over the
timed steps after one warm-up step, both on the same machine and thread count.
The one-line JSON summary is the last line.
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import site
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import torch

REPO = Path(__file__).resolve().parents[1]
VENV = REPO / "benchmarks" / ".venv-trl"
TRL_SPEC = "trl==1.12.0"
BATCH, RESPONSE, EPOCHS = 16, 16, 4

TRL_WORKER = r"""
import json, sys, time
import torch
from datasets import Dataset
from transformers import (AutoModelForCausalLM, AutoModelForSequenceClassification,
                          AutoTokenizer, TrainerCallback)
from trl.experimental.ppo import PPOConfig, PPOTrainer

model_dir, reward_dir, prompts_file, steps, threads, out = sys.argv[1:7]
steps, threads = int(steps), int(threads)
BATCH, RESPONSE, EPOCHS = (int(x) for x in sys.argv[7:10])
torch.set_num_threads(threads)
torch.manual_seed(0)
tok = AutoTokenizer.from_pretrained(model_dir)
tok.padding_side = "left"
prompts = json.loads(open(prompts_file).read())
ids = [tok(p)["input_ids"][-64:] for p in prompts]
data = Dataset.from_dict({"input_ids": ids})
policy = AutoModelForCausalLM.from_pretrained(model_dir)
ref = AutoModelForCausalLM.from_pretrained(model_dir)
reward = AutoModelForSequenceClassification.from_pretrained(reward_dir, num_labels=1)
value = AutoModelForSequenceClassification.from_pretrained(reward_dir, num_labels=1)
for m in (reward, value):
    m.config.pad_token_id = tok.pad_token_id
args = PPOConfig(
    output_dir=out + "/trl-out", per_device_train_batch_size=BATCH,
    gradient_accumulation_steps=1, num_mini_batches=1, num_ppo_epochs=EPOCHS,
    response_length=RESPONSE, total_episodes=BATCH * steps, temperature=1.0,
    local_rollout_forward_batch_size=BATCH, num_sample_generations=0,
    stop_token=None, missing_eos_penalty=None, report_to="none", save_strategy="no",
    logging_steps=1000, use_cpu=True, bf16=False, fp16=False, seed=0, learning_rate=1e-4,
    disable_tqdm=True,
)
stamps = []
class Stamp(TrainerCallback):
    def on_step_end(self, args, state, control, **kw):
        stamps.append(time.perf_counter())
trainer = PPOTrainer(args=args, processing_class=tok, model=policy, ref_model=ref,
                     reward_model=reward, train_dataset=data, value_model=value,
                     callbacks=[Stamp()])
start = time.perf_counter()
trainer.train()
times = [b - a for a, b in zip([start] + stamps[:-1], stamps)]
json.dump({"step_s": times}, open(out + "/trl.json", "w"))
"""


def log(msg: str) -> None:
    print(msg, flush=True)


def build_models(workdir: Path) -> tuple[Path, Path, list[str]]:
    """A BPE tokenizer + tiny GPT-2 (policy) + a same-sized GPT-2 classifier (reward)."""
    from tokenizers import Tokenizer, decoders, models, pre_tokenizers, trainers
    from transformers import (
        GPT2Config,
        GPT2ForSequenceClassification,
        GPT2LMHeadModel,
        PreTrainedTokenizerFast,
    )

    from pepper_app.policy.corpus import load_corpus

    exchanges = load_corpus(split="train")
    prompts = [e.prompt() for e in exchanges]
    bpe = Tokenizer(models.BPE())
    bpe.pre_tokenizer = pre_tokenizers.ByteLevel(add_prefix_space=False)
    bpe.decoder = decoders.ByteLevel()
    trainer = trainers.BpeTrainer(
        vocab_size=2000,
        special_tokens=["<|endoftext|>", "<pad>"],
        initial_alphabet=pre_tokenizers.ByteLevel.alphabet(),
        show_progress=False,
    )
    bpe.train_from_iterator([f"{e.prompt()} {e.robot}" for e in exchanges], trainer)
    tok = PreTrainedTokenizerFast(
        tokenizer_object=bpe,
        eos_token="<|endoftext|>",
        bos_token="<|endoftext|>",
        pad_token="<pad>",
    )
    config = GPT2Config(
        n_layer=2,
        n_embd=128,
        n_head=4,
        n_positions=256,
        vocab_size=len(tok),
        bos_token_id=tok.eos_token_id,
        eos_token_id=tok.eos_token_id,
        pad_token_id=tok.pad_token_id,
    )
    torch.manual_seed(0)
    model_dir, reward_dir = workdir / "policy", workdir / "reward"
    GPT2LMHeadModel(config).save_pretrained(model_dir)
    tok.save_pretrained(model_dir)
    torch.manual_seed(1)
    cls_config = copy.deepcopy(config)
    cls_config.num_labels = 1
    GPT2ForSequenceClassification(cls_config).save_pretrained(reward_dir)
    tok.save_pretrained(reward_dir)
    return model_dir, reward_dir, prompts


class SeqClsReward:
    """The same classifier TRL gets, as our RewardModel (scores the response text)."""

    def __init__(self, reward_dir: Path) -> None:
        from transformers import AutoTokenizer, GPT2ForSequenceClassification

        self.tok = AutoTokenizer.from_pretrained(reward_dir)
        self.tok.padding_side = "right"
        self.model = GPT2ForSequenceClassification.from_pretrained(reward_dir).eval()

    @torch.no_grad()
    def score(self, texts: Sequence[str]) -> list[float]:
        batch = self.tok([t or "." for t in texts], return_tensors="pt", padding=True)
        return self.model(**batch).logits[:, 0].tolist()


def bench_ours(model_dir: Path, reward_dir: Path, prompts: list[str], steps: int) -> list[float]:
    from transformers import AutoTokenizer, GPT2LMHeadModel

    from pepper_app.policy.ppo import PPOConfig, PPOTrainer

    tok = AutoTokenizer.from_pretrained(model_dir)
    policy = GPT2LMHeadModel.from_pretrained(model_dir)
    ref = GPT2LMHeadModel.from_pretrained(model_dir)
    config = PPOConfig(
        batch_size=BATCH,
        response_length=RESPONSE,
        ppo_epochs=EPOCHS,
        minibatches=1,
        stop_at_sentence_end=False,
        stop_at_line_break=False,
        learning_rate=1e-4,
    )
    trainer = PPOTrainer(policy, ref, tok, config)
    reward = SeqClsReward(reward_dir)
    stamps: list[float] = []
    start = time.perf_counter()
    trainer.train(
        prompts,
        reward,
        steps,
        on_step=lambda *_: stamps.append(time.perf_counter()),
        progress=False,
    )
    return [b - a for a, b in zip([start, *stamps[:-1]], stamps, strict=True)]


def ensure_trl_venv() -> Path:
    """benchmarks/.venv-trl with trl==1.12.0 on top of this venv's packages (same torch)."""
    python = VENV / "bin" / "python"
    if python.exists():
        probe = subprocess.run(
            [python, "-c", "import trl; print(trl.__version__)"], text=True, capture_output=True
        )
        if probe.returncode == 0 and probe.stdout.strip() == "1.12.0":
            return python
    log(f"creating {VENV} (sees this venv's packages; installs {TRL_SPEC} only) ...")
    subprocess.run([sys.executable, "-m", "venv", "--clear", str(VENV)], check=True)
    out = subprocess.run(
        [python, "-c", "import site; print(site.getsitepackages()[0])"],
        check=True,
        text=True,
        capture_output=True,
    )
    parents = "\n".join(site.getsitepackages())
    (Path(out.stdout.strip()) / "_pepper_app_parent.pth").write_text(parents + "\n")
    report = subprocess.run(
        [python, "-m", "pip", "install", TRL_SPEC, "--dry-run", "--quiet", "--report", "-"],
        check=True,
        text=True,
        capture_output=True,
    )
    names = [i["metadata"]["name"].lower() for i in json.loads(report.stdout)["install"]]
    if any(n.startswith(("torch", "nvidia")) for n in names):
        raise SystemExit(f"refusing: {TRL_SPEC} would install {names} (another torch)")
    log(f"installing {', '.join(names)}")
    subprocess.run([python, "-m", "pip", "install", "--quiet", TRL_SPEC], check=True)
    return python


def bench_trl(
    model_dir: Path, reward_dir: Path, prompts: list[str], steps: int, workdir: Path
) -> list[float]:
    python = ensure_trl_venv()
    (workdir / "prompts.json").write_text(json.dumps(prompts[:512]))
    (workdir / "trl_worker.py").write_text(TRL_WORKER)
    env = {**os.environ, "TOKENIZERS_PARALLELISM": "false", "HF_HUB_OFFLINE": "1"}
    subprocess.run(
        [
            python,
            workdir / "trl_worker.py",
            model_dir,
            reward_dir,
            workdir / "prompts.json",
            str(steps),
            str(torch.get_num_threads()),
            workdir,
            str(BATCH),
            str(RESPONSE),
            str(EPOCHS),
        ],
        check=True,
        env=env,
        cwd=workdir,
    )
    return list(json.loads((workdir / "trl.json").read_text())["step_s"])


def _median_ms(times: list[float]) -> float:
    timed = times[1:] if len(times) > 1 else times
    return 1000.0 * statistics.median(timed)


def _p95(values: list[float]) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, round(0.95 * (len(ordered) - 1)))]


def bench_online(repeats: int) -> dict[str, Any]:
    """Online update latency on the embedded model: one sample, and a full 16-buffer."""
    from pepper_app.policy.corpus import load_corpus
    from pepper_app.policy.lm import default_lm_dir, load_lm
    from pepper_app.policy.online import OnlineLearner
    from pepper_app.policy.ppo import PPOConfig

    if not (default_lm_dir() / "config.json").is_file():
        return {"online_model": None}
    lm = load_lm(default_lm_dir(), device="cpu")
    ref = copy.deepcopy(lm.model)
    exchanges = load_corpus(split="held_out")[:16]
    # The trainer as the online learner sets it up (the top blocks learn), fed one sample.
    single = OnlineLearner(
        copy.deepcopy(lm.model), ref, lm.tokenizer, config=PPOConfig.online()
    ).trainer
    one: list[float] = []
    for i in range(repeats + 1):
        e = exchanges[i % len(exchanges)]
        t = time.perf_counter()
        single.step([e.prompt()], [e.robot], [0.5])
        one.append(time.perf_counter() - t)
    learner = OnlineLearner(copy.deepcopy(lm.model), ref, lm.tokenizer, config=PPOConfig.online())
    buffered: list[float] = []
    for i in range(16 + repeats):
        e = exchanges[i % len(exchanges)]
        t = time.perf_counter()
        stats = learner.step(e.prompt(), e.robot, 0.5 if i % 2 else -0.5)
        if stats.updated and stats.buffer_size == 16:
            buffered.append(time.perf_counter() - t)
    return {
        "online_model": str(default_lm_dir()),
        "online_batch1_ms": _median_ms(one),
        "online_buffer16_ms": _median_ms(buffered),
    }


def bench_respond(n: int) -> dict[str, Any]:
    from pepper_app.policy.config import PolicyConfig
    from pepper_app.policy.corpus import load_corpus
    from pepper_app.policy.gpt import GptPolicy
    from pepper_app.policy.lm import default_lm_dir

    if not (default_lm_dir() / "config.json").is_file():
        return {"respond_model": None}
    policy = GptPolicy.from_config(PolicyConfig(kind="gpt", device="cpu"), seed=0)
    contexts = [e.context() for e in load_corpus(split="held_out")[: n + 1]]
    latencies = []
    for ctx in contexts:
        t = time.perf_counter()
        policy.respond(ctx)
        latencies.append(time.perf_counter() - t)
    latencies = latencies[1:]
    return {
        "respond_model": str(default_lm_dir()),
        "respond_p50_ms": 1000.0 * statistics.median(latencies),
        "respond_p95_ms": 1000.0 * _p95(latencies),
    }


BASE_BATCH, BASE_EPOCHS, BASE_RESPONSE, BASE_LR = 8, 2, 16, 5e-4


def bench_base_ppo(lm: str, out: Path, steps: int, eval_n: int) -> dict[str, Any]:
    """The paper's PPO (MiniLM psychological reward, adaptive KL) on `lm` through LoRA."""
    from pepper_app.policy.checkpoint import read_checkpoint
    from pepper_app.policy.coherence_reward import CoherenceRewardConfig
    from pepper_app.policy.ppo import PPOConfig
    from pepper_app.policy.pretrain_mix import PretrainMixConfig
    from pepper_app.training.ppo_eval import evaluate_policy
    from pepper_app.training.ppo_train import PPORun, train_ppo, window_ci95

    config = PPOConfig(
        batch_size=BASE_BATCH,
        ppo_epochs=BASE_EPOCHS,
        response_length=BASE_RESPONSE,
        learning_rate=BASE_LR,
    )
    run = PPORun(
        lm=lm,
        contexts="corpus",
        reward="minilm",
        config=config,
        coherence=CoherenceRewardConfig(),
        pretrain_mix=PretrainMixConfig(),
    )
    started = (out / "checkpoint.json").is_file()
    trained: dict[str, Any] | None = None
    if not started or read_checkpoint(out).step < steps:
        command = f"benchmarks/bench_ppo.py --base-lm {lm} --base-ppo-steps {steps}"
        trained = train_ppo(out, steps, run, resume=started, command=command)
    meta = read_checkpoint(out).meta
    history: list[dict[str, float]] = meta["history"]
    batch = int(meta["config"]["batch_size"])
    window = max(1, min(5, len(history) // 4))
    first, last = history[:window], history[-window:]
    summary: dict[str, Any] = {
        "base_lm": lm,
        "base_ppo_out": str(out),
        "base_ppo_steps": len(history),
        "base_ppo_batch": batch,
        "base_ppo_adapter": meta.get("adapter"),
        "base_ppo_window_steps": window,
        "base_reward_first": statistics.mean(h["reward"] for h in first),
        "base_reward_first_ci95": window_ci95(first, batch),
        "base_reward_last": statistics.mean(h["reward"] for h in last),
        "base_reward_last_ci95": window_ci95(last, batch),
        "base_kl_last": statistics.mean(h["kl"] for h in last),
        "base_beta_last": history[-1]["beta"],
        "base_seconds_per_update": (
            None if trained is None else trained["seconds"] / max(1, trained["steps_this_run"])
        ),
    }
    log(
        f"PPO on {lm} ({meta.get('adapter')}, {len(history)} updates of {batch}): reward "
        f"{summary['base_reward_first']:.3f} +- {summary['base_reward_first_ci95']:.3f} -> "
        f"{summary['base_reward_last']:.3f} +- {summary['base_reward_last_ci95']:.3f} "
        f"(first/last {window} steps), KL {summary['base_kl_last']:.2f} nats, "
        f"beta {summary['base_beta_last']:.4f}"
    )
    if eval_n > 0:
        result = evaluate_policy(out, n=eval_n, batch=16, seed=1, device="cpu")
        summary.update(
            {
                "base_eval_n": len(result.rows),
                "base_eval_reward": result.mean_reward,
                "base_eval_ref_reward": result.ref_mean_reward,
                "base_eval_gain": result.reward_gain,
                "base_eval_gain_ci95": result.reward_gain_ci95,
                "base_eval_kl": result.kl,
            }
        )
        log(
            f"held out ({len(result.rows)} contexts): reward {result.mean_reward:.3f} vs "
            f"reference {result.ref_mean_reward:.3f}, gain {result.reward_gain:+.3f} +- "
            f"{result.reward_gain_ci95:.3f}, KL {result.kl:.2f} nats"
        )
    return summary


def bench_base_online(lm_name: str, repeats: int) -> dict[str, Any]:
    """The online learner's LoRA update on a pretrained base: first (8) and full (16) buffers."""
    from pepper_app.policy.corpus import load_corpus
    from pepper_app.policy.lm import load_lm
    from pepper_app.policy.online import MIN_SAMPLES, OnlineLearner
    from pepper_app.policy.ppo import PPOConfig

    lm = load_lm(lm_name, device="cpu")
    learner = OnlineLearner(lm.model, None, lm.tokenizer, config=PPOConfig.online(), adapter="lora")
    exchanges = load_corpus(split="held_out")[: 15 + repeats]

    def step(i: int) -> float:
        e = exchanges[i]
        t = time.perf_counter()
        learner.step(e.prompt(), e.robot, 0.5 if i % 2 else -0.5)
        return time.perf_counter() - t

    # The first update (at 8 samples), then the buffer topped up to 15 without
    # updating (the turns in between update as these do) and `repeats` full ones.
    first = [step(i) for i in range(MIN_SAMPLES)][-1]
    learner.buffer.extend(
        (e.prompt(), e.robot, 0.5 if i % 2 else -0.5)
        for i, e in enumerate(exchanges[MIN_SAMPLES:15], start=MIN_SAMPLES)
    )
    full = [step(i) for i in range(15, 15 + repeats)]
    with tempfile.TemporaryDirectory(prefix="bench-ppo-user-") as tmp:
        learner.save(Path(tmp))
        size = sum(p.stat().st_size for p in Path(tmp).iterdir())
        weights = (Path(tmp) / "weights.safetensors").stat().st_size
    summary = {
        "online_base_lm": lm_name,
        "online_base_buffer8_s": first,
        "online_base_buffer16_s": statistics.median(full),
        "online_base_updates_timed": len(full),
        "online_base_adapter_bytes": size,
        "online_base_adapter_weights_bytes": weights,
    }
    log(
        f"online LoRA update on {lm_name}: first (8 samples) "
        f"{summary['online_base_buffer8_s']:.1f} s, full 16-sample buffer median "
        f"{summary['online_base_buffer16_s']:.1f} s over "
        f"{len(full)}; the user's saved adapter {size / 1e6:.2f} MB "
        f"(LoRA weights {weights / 1e6:.2f} MB, the rest Adam state and buffer)"
    )
    return summary


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=6, help="PPO steps per trainer (1 warm-up)")
    parser.add_argument("--skip-trl", action="store_true", help="only our side (no TRL venv)")
    parser.add_argument("--repeats", type=int, default=20, help="online updates timed")
    parser.add_argument("--online-only", action="store_true", help="only the online update timings")
    parser.add_argument("--respond", type=int, default=60, help="Respond calls timed")
    parser.add_argument("--base-lm", default=None, help="pretrained base (e.g. gemma3-270m)")
    parser.add_argument("--base-only", action="store_true", help="only the pretrained-base part")
    parser.add_argument(
        "--base-ppo-out", type=Path, default=Path("runs/ppo-base"), help="the base PPO run's dir"
    )
    parser.add_argument("--base-ppo-steps", type=int, default=12, help="PPO updates on the base")
    parser.add_argument("--base-eval", type=int, default=48, help="held-out contexts (0: no eval)")
    parser.add_argument("--base-online", type=int, default=3, help="full-buffer updates timed")
    parser.add_argument(
        "--threads",
        type=int,
        default=1,
        help="torch threads for both sides (default 1: shared box)",
    )
    args = parser.parse_args()
    if args.steps < 2:
        parser.error("--steps must be >= 2 (one warm-up step plus timed steps)")
    if args.base_online < 0 or args.base_ppo_steps < 0 or args.base_eval < 0:
        parser.error("--base-online, --base-ppo-steps and --base-eval must be >= 0")
    torch.set_num_threads(args.threads)
    threads = torch.get_num_threads()
    summary: dict[str, Any] = {"bench": "ppo", "threads": threads, "batch": BATCH}
    summary["load_avg_start"] = os.getloadavg()[0]
    if args.base_lm is not None:
        if args.base_ppo_steps > 0:
            summary.update(
                bench_base_ppo(args.base_lm, args.base_ppo_out, args.base_ppo_steps, args.base_eval)
            )
        if args.base_online > 0:
            summary.update(bench_base_online(args.base_lm, args.base_online))
    if args.base_only:
        if args.base_lm is None:
            parser.error("--base-only needs --base-lm")
        summary["load_avg_end"] = os.getloadavg()[0]
        print(json.dumps(summary, sort_keys=True), flush=True)
        return 0
    if not args.online_only:
        with tempfile.TemporaryDirectory(prefix="bench-ppo-") as tmp:
            workdir = Path(tmp)
            model_dir, reward_dir, prompts = build_models(workdir)
            log(f"tiny GPT-2 in {model_dir}; {len(prompts)} prompts; {threads} torch threads")
            ours = bench_ours(model_dir, reward_dir, prompts, args.steps)
            summary["ours_step_ms"] = _median_ms(ours)
            log(f"ours: {summary['ours_step_ms']:.0f} ms per PPO step")
            if not args.skip_trl:
                trl = bench_trl(model_dir, reward_dir, prompts, args.steps, workdir)
                summary["trl_step_ms"] = _median_ms(trl)
                again = bench_ours(model_dir, reward_dir, prompts, args.steps)
                summary["ours_step_ms_after"] = _median_ms(again)
                ours_ms = statistics.median(
                    [summary["ours_step_ms"], summary["ours_step_ms_after"]]
                )
                summary["speedup_vs_trl"] = summary["trl_step_ms"] / ours_ms
                log(
                    f"TRL 1.12 experimental PPOTrainer: {summary['trl_step_ms']:.0f} ms per step; "
                    f"ours {ours_ms:.0f} ms -> {summary['speedup_vs_trl']:.2f}x faster "
                    "(target >= 3x)"
                )
    summary.update(bench_online(args.repeats))
    if summary.get("online_batch1_ms") is not None:
        log(
            f"online update: batch 1 {summary['online_batch1_ms']:.0f} ms (target <= 60), "
            f"full 16-sample buffer {summary['online_buffer16_ms']:.0f} ms"
        )
    if not args.online_only:
        summary.update(bench_respond(args.respond))
    if summary.get("respond_p95_ms") is not None:
        log(
            f"Respond with the embedded model: p50 {summary['respond_p50_ms']:.0f} ms, "
            f"p95 {summary['respond_p95_ms']:.0f} ms (target <= 250)"
        )
    summary["load_avg_end"] = os.getloadavg()[0]
    print(json.dumps(summary, sort_keys=True), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
