"""Pretrain the embedded default LM: a byte-level BPE tokenizer and a small GPT-2 on the corpus.

The result is a plain Hugging Face directory (config, safetensors weights,
tokenizer) that `load_lm` and `AutoModelForCausalLM`/`AutoTokenizer` read, plus
a MODEL_CARD.md saying what it was trained on, how, and how well it does on the
corpus's held-out split. The shipped `models/tiny-gpt/` comes from
`pepper-app policy pretrain`, which calls `pretrain()`.
"""

from __future__ import annotations

import json
import math
import random
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from datetime import UTC, datetime
from pathlib import Path

import torch
from tokenizers import Tokenizer, decoders, models, pre_tokenizers, processors, trainers
from tqdm import tqdm
from transformers import GPT2Config, GPT2LMHeadModel, PreTrainedTokenizerFast

from pepper_app.core.atomic import atomic_dir, write_text
from pepper_app.core.errors import DataError, UsageError
from pepper_app.core.model_card import CardSection, bullets, write_model_card
from pepper_app.policy.corpus import load_corpus
from pepper_app.policy.pretrain_mix import encode_examples, example_texts, lm_batch

EOS = "<|endoftext|>"
PAD = "<|pad|>"


@dataclass(frozen=True)
class PretrainConfig:
    """The model and optimisation settings; the defaults made the shipped model."""

    steps: int = 400
    batch_size: int = 32
    lr: float = 2e-3
    warmup_steps: int = 30
    weight_decay: float = 0.01
    vocab_size: int = 3000
    n_layer: int = 4
    n_embd: int = 256
    n_head: int = 4
    n_positions: int = 128
    seed: int = 0
    threads: int = 1

    def validate(self) -> None:
        checks = {
            "steps": self.steps >= 1,
            "batch_size": self.batch_size >= 1,
            "vocab_size": 300 <= self.vocab_size <= 50_000,
            "n_embd": self.n_embd % self.n_head == 0,
            "n_positions": self.n_positions >= 32,
        }
        for name, ok in checks.items():
            if not ok:
                raise UsageError(f"pretrain: {name} = {getattr(self, name)!r} is out of range")


@dataclass(frozen=True)
class PretrainResult:
    """What a pretraining run produced: where, its losses, sizes and time taken."""

    out_dir: Path
    steps: int
    first_loss: float
    final_loss: float
    held_out_loss: float
    held_out_perplexity: float
    train_examples: int
    held_out_examples: int
    parameters: int
    weights_bytes: int
    seconds: float
    cpu_seconds: float

    def summary(self) -> dict[str, object]:
        data = asdict(self)
        data["out_dir"] = str(self.out_dir)
        return data


def train_tokenizer(texts: Sequence[str], vocab_size: int) -> PreTrainedTokenizerFast:
    """A byte-level BPE (any text encodes; nothing maps to unknown) with distinct eos and pad."""
    tok = Tokenizer(models.BPE())
    tok.pre_tokenizer = pre_tokenizers.ByteLevel(add_prefix_space=False)
    tok.decoder = decoders.ByteLevel()
    tok.post_processor = processors.ByteLevel(trim_offsets=False)
    trainer = trainers.BpeTrainer(
        vocab_size=vocab_size,
        special_tokens=[EOS, PAD],
        initial_alphabet=pre_tokenizers.ByteLevel.alphabet(),
        show_progress=False,
    )
    tok.train_from_iterator(texts, trainer=trainer)
    return PreTrainedTokenizerFast(
        tokenizer_object=tok, eos_token=EOS, bos_token=EOS, unk_token=EOS, pad_token=PAD
    )


@torch.no_grad()
def _mean_loss(model: GPT2LMHeadModel, rows: Sequence[list[int]], pad_id: int, batch: int) -> float:
    """Token-weighted mean next-token loss (nats) over `rows`."""
    model.eval()
    total, count = 0.0, 0
    for start in range(0, len(rows), batch):
        ids, mask, labels = lm_batch(rows[start : start + batch], pad_id)
        tokens = int((labels[:, 1:] != -100).sum())
        total += float(model(input_ids=ids, attention_mask=mask, labels=labels).loss) * tokens
        count += tokens
    model.train()
    return total / max(count, 1)


def _lr_at(step: int, config: PretrainConfig) -> float:
    if step < config.warmup_steps:
        return config.lr * (step + 1) / config.warmup_steps
    progress = (step - config.warmup_steps) / max(1, config.steps - config.warmup_steps)
    return config.lr * (0.1 + 0.9 * 0.5 * (1.0 + math.cos(math.pi * progress)))


def _plot(losses: Sequence[float], held_out: float, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.plot(range(1, len(losses) + 1), losses, lw=1, label="train loss")
    ax.axhline(held_out, color="tab:red", ls="--", lw=1, label=f"held-out {held_out:.3f}")
    ax.set_xlabel("step")
    ax.set_ylabel("loss (nats/token)")
    ax.set_title("tiny-gpt pretraining")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _write_card(
    out_dir: Path, result: PretrainResult, config: PretrainConfig, corpus: Path, command: str
) -> None:
    lead = """A small GPT-2-architecture causal LM and its byte-level BPE tokenizer, trained by
the project from its own dialogue corpus so that `pepper-app run` works with no
download. It writes short chit-chat replies in the prompt format of
`pepper_app.policy.prompting` (topic, recent turns, the user's mood tag). It is a
stand-in for a real LM (`--lm gpt2`, DialoGPT, a small instruct model): fluent
within the corpus's ten topics and five styles, and nothing beyond them."""
    data = bullets(
        [
            f"Corpus: `{corpus.name}` ({result.train_examples} training exchanges,\n"
            f"  {result.held_out_examples} held out), generated by `pepper_app.policy.corpus`\n"
            "  from hand-written phrase banks (`pepper_app/policy/data/templates.json`).",
            f'Each example: prompt + " " + robot line + `{EOS}`; loss on every token.',
        ]
    )
    model = bullets(
        [
            f"GPT2LMHeadModel: {config.n_layer} layers, {config.n_embd} wide, "
            f"{config.n_head} heads,\n  context {config.n_positions}, vocabulary "
            f"{config.vocab_size} (byte-level BPE,\n  `tokenizers`), {result.parameters:,} "
            f"parameters, {result.weights_bytes / 1e6:.1f} MB safetensors.",
            f"Special tokens: eos/bos `{EOS}`, pad `{PAD}` (distinct from eos, never sampled).",
        ]
    )
    training = bullets(
        [
            f"Command: `{command}`",
            f"{result.steps} steps, batch {config.batch_size}, AdamW lr {config.lr} (warm-up\n"
            f"  {config.warmup_steps}, cosine to 10%), weight decay {config.weight_decay}, "
            f"seed {config.seed}.",
            f"Cost: {config.threads} CPU threads, {result.seconds:.0f} s wall,\n"
            f"  {result.cpu_seconds / 60:.1f} CPU minutes.",
            f"Train loss: {result.first_loss:.3f} at step 1 -> {result.final_loss:.3f} at the end.",
        ]
    )
    evaluation = bullets(
        [
            f"Loss {result.held_out_loss:.3f} nats/token, "
            f"perplexity {result.held_out_perplexity:.2f}."
        ]
    )
    limits = bullets(
        [
            "Template-generated text: it repeats the corpus's phrasings and knows no facts\n"
            "  beyond its fact banks. Responses still pass the runtime's safety filter."
        ]
    )
    write_model_card(
        out_dir,
        "tiny-gpt: the embedded default LM of pepper-app",
        lead,
        [
            CardSection("Data", data),
            CardSection("Model", model),
            CardSection("Training", training),
            CardSection("Evaluation (held-out split)", evaluation),
            CardSection("Limits", limits),
        ],
        footer=f"Date: {datetime.now(UTC).strftime('%Y-%m-%d %H:%M UTC')}",
    )


def pretrain(
    corpus: Path,
    out_dir: Path,
    config: PretrainConfig | None = None,
    *,
    command: str = "pretrain()",
    progress: bool = True,
) -> PretrainResult:
    """Train tokenizer and model on `corpus`'s train split; evaluate on its held-out split.

    Raises:
        DataError: the corpus lacks a 'train' or a 'held_out' split.
        UsageError: `out_dir` exists and is not a directory.
    """
    config = config or PretrainConfig()
    config.validate()
    exchanges = load_corpus(corpus)
    train = [e for e in exchanges if e.split == "train"]
    held = [e for e in exchanges if e.split == "held_out"]
    if not train or not held:
        raise DataError(f"{corpus}: needs both a 'train' and a 'held_out' split to pretrain on")
    if out_dir.exists() and not out_dir.is_dir():
        raise UsageError(f"--out {out_dir}: exists and is not a directory")

    torch.set_num_threads(config.threads)
    torch.manual_seed(config.seed)
    rng = random.Random(config.seed)
    start = time.perf_counter()
    cpu_start = time.process_time()

    train_texts = example_texts(train, EOS)
    tokenizer = train_tokenizer(train_texts, config.vocab_size)
    pad_id = tokenizer.pad_token_id
    train_rows = encode_examples(tokenizer, train_texts, config.n_positions)
    held_rows = encode_examples(tokenizer, example_texts(held, EOS), config.n_positions)
    model_config = GPT2Config(
        vocab_size=len(tokenizer),
        n_positions=config.n_positions,
        n_embd=config.n_embd,
        n_layer=config.n_layer,
        n_head=config.n_head,
        bos_token_id=tokenizer.eos_token_id,
        eos_token_id=tokenizer.eos_token_id,
        pad_token_id=pad_id,
        loss_type="ForCausalLM",  # type: ignore[call-arg]  # recorded in config.json
    )
    model = GPT2LMHeadModel(model_config)
    model.train()
    decay = [p for n, p in model.named_parameters() if p.dim() >= 2]
    no_decay = [p for n, p in model.named_parameters() if p.dim() < 2]
    optimiser = torch.optim.AdamW(
        [
            {"params": decay, "weight_decay": config.weight_decay},
            {"params": no_decay, "weight_decay": 0.0},
        ],
        lr=config.lr,
        betas=(0.9, 0.95),
    )

    order: list[int] = []
    losses: list[float] = []
    bar = tqdm(range(config.steps), desc="pretrain", unit="step", disable=not progress)
    for step in bar:
        if len(order) < config.batch_size:
            fresh = list(range(len(train_rows)))
            rng.shuffle(fresh)
            order.extend(fresh)
        picked, order = order[: config.batch_size], order[config.batch_size :]
        ids, mask, labels = lm_batch([train_rows[i] for i in picked], pad_id)
        for group in optimiser.param_groups:
            group["lr"] = _lr_at(step, config)
        loss = model(input_ids=ids, attention_mask=mask, labels=labels).loss
        optimiser.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        optimiser.step()
        losses.append(loss.item())
        bar.set_postfix(loss=f"{losses[-1]:.3f}")
    bar.close()

    held_loss = _mean_loss(model, held_rows, pad_id, 64)
    model.eval()
    model.generation_config.pad_token_id = pad_id
    model.generation_config.eos_token_id = tokenizer.eos_token_id
    model.generation_config.bos_token_id = tokenizer.eos_token_id
    tokenizer.padding_side = "left"
    with atomic_dir(out_dir) as tmp:
        model.save_pretrained(tmp)
        tokenizer.save_pretrained(tmp)
    weights = out_dir / "model.safetensors"
    tail = losses[-min(20, len(losses)) :]
    result = PretrainResult(
        out_dir=out_dir,
        steps=config.steps,
        first_loss=losses[0],
        final_loss=sum(tail) / len(tail),
        held_out_loss=held_loss,
        held_out_perplexity=math.exp(held_loss),
        train_examples=len(train),
        held_out_examples=len(held),
        parameters=sum(p.numel() for p in model.parameters()),
        weights_bytes=weights.stat().st_size if weights.exists() else 0,
        seconds=time.perf_counter() - start,
        cpu_seconds=time.process_time() - cpu_start,
    )
    _write_card(out_dir, result, config, corpus, command)
    write_text(
        out_dir / "training_log.json",
        json.dumps({"config": asdict(config), "losses": losses, **result.summary()}, indent=1),
    )
    _plot(losses, held_loss, out_dir / "loss.png")
    return result
