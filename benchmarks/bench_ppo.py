"""Our PPO step vs TRL 1.12's experimental PPOTrainer, side by side in one run; and the
online batch-1 update and the Respond latency with the embedded model.

    nice python benchmarks/bench_ppo.py            # installs TRL into benchmarks/.venv-trl
    nice python benchmarks/bench_ppo.py --online-only  # just the online update timings
    nice python benchmarks/bench_ppo.py --skip-trl --steps 4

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
    def score(self, texts: list[str]) -> list[float]:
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


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=6, help="PPO steps per trainer (1 warm-up)")
    parser.add_argument("--skip-trl", action="store_true", help="only our side (no TRL venv)")
    parser.add_argument("--repeats", type=int, default=20, help="online updates timed")
    parser.add_argument("--online-only", action="store_true", help="only the online update timings")
    parser.add_argument("--respond", type=int, default=60, help="Respond calls timed")
    parser.add_argument(
        "--threads",
        type=int,
        default=1,
        help="torch threads for both sides (default 1: shared box)",
    )
    args = parser.parse_args()
    if args.steps < 2:
        parser.error("--steps must be >= 2 (one warm-up step plus timed steps)")
    torch.set_num_threads(args.threads)
    threads = torch.get_num_threads()
    summary: dict[str, Any] = {"bench": "ppo", "threads": threads, "batch": BATCH}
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
    print(json.dumps(summary, sort_keys=True), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
