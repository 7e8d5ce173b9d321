"""CTranslate2 int8 sampling for the GPT policy: the live engine of the default base.

torch decoding of gemma-3-270m on two CPU cores takes tens of seconds a turn;
CTranslate2's int8 kernels bring it within a conversational budget. The
transformers directory of the base (`pepper_app.policy.gemma.model_dir`) is
converted once into ``<model root>/ctranslate2-int8/`` (same cache contract as
`pepper_app.policy.gemma`: built in a temporary directory and renamed into place,
a manifest checked on every load, a lock against concurrent builds).

The export keeps an English subset of the 262,144-token vocabulary
(`english_subset`; its ids are saved beside the model as `SUBSET_FILE`): the
LM head over the whole vocabulary is most of each decoding step's work, and
sampling from the subset is sampling from the model's distribution conditioned
on an English token, which is where nearly all of its mass is on English
dialogue (CHANGELOG.md has the measurement). Prompt tokens outside the subset
are spelt with tokens inside it (`Ct2Engine.tokens`), never dropped.

`Ct2Engine` samples `n` candidates for each of several prompts in one
`ctranslate2.Generator.generate_batch` call (the policy server's batches use it
too). A prompt is split into a static prefix, whose state CTranslate2 caches
and reuses across calls, and the per-turn rest. A candidate stops at its first
stop token (eos, or any token holding a line break: the LM starting the next
turn), which is dropped; each comes with its mean log-probability per token
(the coherence term's fluency, at no extra pass).

Randomness: CTranslate2 has one process-wide sampling seed
(`ctranslate2.set_random_seed`); every `sample` call sets it from its `seed`
argument under the engine's lock, so a call's output is a function of its
prompts, `n`, settings and seed. Candidates drawn in a batch of several
prompts differ from those drawn for the prompt alone. Thread-safe: calls are
serialised by the engine's lock.
"""

from __future__ import annotations

import json
import threading
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pepper_app.core.errors import PepperAppError
from pepper_app.core.tables import check_range
from pepper_app.policy import gemma

CT2_FORMAT = "ctranslate2-int8-en"
COMPUTE_TYPE = "int8"
SUBSET_FILE = "vocabulary-subset.json"
# The casings and spacings in which each English word of the word list is tokenized.
_WORD_FORMS = ("{w}", " {w}", "{c}", " {c}", " {u}")
# The largest seed ctranslate2.set_random_seed takes (an unsigned 32-bit int).
MAX_SEED = 2**32 - 1


class EngineError(PepperAppError):
    """The CTranslate2 engine cannot be built or used for this LM."""

    exit_code = 3


@dataclass(frozen=True)
class Sampled:
    """One sampled continuation: its token ids (stop token dropped) and its fluency.

    `logprob` is the mean log-probability per token under the distribution it
    was drawn from (temperature applied), as CTranslate2 reports it.
    """

    ids: list[int]
    logprob: float


@dataclass(frozen=True)
class SamplingSettings:
    """How the engine draws tokens.

    Args:
        max_new_tokens: the most tokens a candidate draws.
        temperature: logits are divided by it before sampling.
        top_k: sample from the k most likely tokens (0: all of them).
        top_p: then keep the most likely tokens whose mass reaches top_p.

    Raises:
        ConfigError: a setting out of range.
    """

    max_new_tokens: int = 24
    temperature: float = 1.0
    top_k: int = 0
    top_p: float = 1.0

    def __post_init__(self) -> None:
        where = "SamplingSettings"
        check_range(where, "max_new_tokens", self.max_new_tokens, 1, 4096)
        check_range(where, "temperature", self.temperature, 1e-3, 100.0)
        check_range(where, "top_k", self.top_k, 0, None)
        check_range(where, "top_p", self.top_p, 1e-6, 1.0)


def _english_texts() -> list[str]:
    """English text the app ships: MiniLM's word list in several forms, the dialogue corpus."""
    from pepper_app.affect.text import packaged_encoder_dir
    from pepper_app.policy.corpus import default_corpus_path
    from pepper_app.policy.prompting import FEWSHOT_PREFIX

    texts = [FEWSHOT_PREFIX]
    for line in (packaged_encoder_dir() / "vocab.txt").read_text(encoding="utf-8").splitlines():
        word = line.strip().removeprefix("##")
        if not word or (word.startswith("[") and word.endswith("]")):
            continue
        forms = {"w": word, "c": word.capitalize(), "u": word.upper()}
        texts += [form.format(**forms) for form in _WORD_FORMS]
    texts += default_corpus_path().read_text(encoding="utf-8").splitlines()
    return texts


def english_subset(tokenizer: Any) -> list[int]:
    """The ids the export keeps, sorted: what English needs, and what any text falls back on.

    Every token of `_english_texts` tokenized, every single printable ASCII
    character (with and without the word-start marker), the 256 byte tokens,
    the special tokens and the stop tokens.
    """
    keep: set[int] = set()
    for ids in tokenizer(_english_texts(), add_special_tokens=False)["input_ids"]:
        keep.update(ids)
    for token, i in tokenizer.get_vocab().items():
        bare = token.replace("\u2581", "")
        ascii_char = len(bare) <= 1 and all(32 <= ord(c) < 127 for c in bare)
        if ascii_char or (token.startswith("<0x") and token.endswith(">") and len(token) == 6):
            keep.add(i)
    keep.update(int(i) for i in tokenizer.all_special_ids)
    keep.update(stop_token_ids(tokenizer))
    return sorted(keep)


def _convert(source: Path, out: Path) -> None:
    """Convert the transformers directory `source` to CTranslate2 int8 in `out`, vocabulary cut."""
    import shutil
    import tempfile

    import torch
    from ctranslate2.converters import TransformersConverter
    from transformers import AutoTokenizer

    subset = english_subset(AutoTokenizer.from_pretrained(str(source)))

    class SubsetConverter(TransformersConverter):
        """The stock converter, then the embedding (tied to the LM head) cut to `subset`."""

        def _load(self) -> Any:
            spec = super()._load()
            decoder = spec.decoder
            rows = torch.as_tensor(subset)
            kept = decoder.embeddings.weight.detach()[rows].clone()
            decoder.embeddings.weight = kept
            decoder.projection.weight = kept
            spec._vocabulary = [spec._vocabulary[i] for i in subset]
            return spec

    # The converter reads a GGUF `quantization_config` as its own and fails on it;
    # the de-quantized weights have none, so a copy of the config without it is used.
    with tempfile.TemporaryDirectory(prefix=".ct2-src-", dir=out) as staging:
        stage = Path(staging)
        for entry in source.iterdir():
            if entry.is_file() and entry.name != gemma.MANIFEST:
                (stage / entry.name).symlink_to(entry.resolve())
        config_path = stage / "config.json"
        config = json.loads(config_path.read_text(encoding="utf-8"))
        config.pop("quantization_config", None)
        config_path.unlink()
        config_path.write_text(json.dumps(config), encoding="utf-8")
        target = out / "model"
        SubsetConverter(str(stage), low_cpu_mem_usage=True).convert(
            str(target), quantization=COMPUTE_TYPE, force=True
        )
    for entry in target.iterdir():
        shutil.move(str(entry), out / entry.name)
    target.rmdir()
    (out / SUBSET_FILE).write_text(json.dumps(subset), encoding="utf-8")
    _write_card(out, len(subset))


def _write_card(out: Path, kept: int) -> None:
    """The converted model's card: what it is, where it came from, its licence, its use."""
    from pepper_app.core.model_card import CardSection, bullets, write_model_card

    write_model_card(
        out,
        f"{gemma.NAME}, CTranslate2 int8 (English vocabulary)",
        "google/gemma-3-270m, the pre-trained base model (not instruction-tuned), as the "
        "GPT policy's live engine. Converted on this machine by `pepper-app policy prepare` "
        "(or on first use); nothing was downloaded.",
        [
            CardSection(
                "Source",
                bullets(
                    [
                        f"The `{gemma.PACKAGE.replace('_', '-')}` wheel's Q4_K_M GGUF file "
                        f"(sha256 {gemma.source_sha256()}), joined from its four chunk wheels.",
                        "De-quantized to float32 by transformers' GGUF reader into "
                        "`../transformers/` (the torch copy: PPO, per-user adapters).",
                        "Converted by CTranslate2's TransformersConverter with int8 weights.",
                    ]
                ),
            ),
            CardSection(
                "Vocabulary",
                f"{kept} of the 262,144 tokens are kept (`{SUBSET_FILE}`, the tokenizer's "
                "ids): every token of the app's own English text (MiniLM's word list in five "
                "casings and spacings, the dialogue corpus, the few-shot prompt), single "
                "ASCII characters, the 256 byte tokens, the special and the stop tokens. "
                "Sampling is from the model's distribution conditioned on a kept token; "
                "a prompt token outside the set is spelt with kept ones.",
            ),
            CardSection(
                "Use",
                "Live candidates of `pepper_app.policy.gpt.GptPolicy` (few-shot "
                "`Person (mood): ... / Pepper:` prompt, truncated sampling, stop at a line "
                "break), ranked by the reward, the coherence term and the person's "
                "preference model. Latency and quality figures: CHANGELOG.md and "
                "`benchmarks/bench_respond.py`.",
            ),
            CardSection(
                "Licence",
                "Gemma Terms of Use (https://ai.google.dev/gemma/terms), which the wheel "
                "carries: not an OSI licence, with a prohibited-use policy. The Apache-2.0 "
                'options are `[policy] lm = "smollm2"` and the embedded `lm = "tiny"`.',
            ),
        ],
    )


def _cached_conversion(
    source: Path, target: Path, label: str, progress: gemma.Progress | None
) -> Path:
    say = progress or gemma.log.info

    def build(out: Path) -> None:
        say(f"{label}: converting to CTranslate2 int8 (English vocabulary)")
        try:
            _convert(source, out)
        except (ValueError, KeyError, RuntimeError, NotImplementedError) as exc:
            raise EngineError(f"{label}: the CTranslate2 conversion failed ({exc})") from exc

    return gemma.cached_build(target, CT2_FORMAT, build, progress)


def gemma_ct2_dir(*, progress: gemma.Progress | None = None) -> Path:
    """gemma-3-270m as a CTranslate2 int8 model directory, converted on first use.

    Raises:
        GemmaMissing: the wheel is not installed.
        ModelCacheError: the cache cannot be written.
        EngineError: the conversion failed.
    """
    source = gemma.model_dir(progress=progress)
    return _cached_conversion(source, gemma.model_root() / CT2_FORMAT, gemma.NAME, progress)


def local_ct2_dir(source: Path, *, progress: gemma.Progress | None = None) -> Path:
    """A gemma-3 model directory of its own (a PPO output's merged `policy/`), converted.

    The cache entry is named by the directory's path and its files' sizes and
    modification times, so a directory written again is converted again.

    Raises:
        ModelCacheError: the cache cannot be written.
        EngineError: the conversion failed.
    """
    import hashlib

    resolved = source.resolve()
    stamp = [str(resolved)] + [
        f"{p.name}:{p.stat().st_size}:{p.stat().st_mtime_ns}"
        for p in sorted(resolved.iterdir())
        if p.is_file()
    ]
    digest = hashlib.sha256("\n".join(stamp).encode("utf-8")).hexdigest()[:12]
    target = gemma.cache_root() / "models" / f"local-{digest}" / CT2_FORMAT
    return _cached_conversion(resolved, target, str(source), progress)


# How a line break can be spelt in a vocabulary: itself (SentencePiece), byte-level
# BPE's "Ċ" (GPT-2), or a byte-fallback token.
_NEWLINE_SPELLINGS = ("\n", "\u010a", "<0x0A>")


def stop_token_ids(tokenizer: Any) -> list[int]:
    """The ids that end a candidate: eos and every token whose text holds a line break.

    Only tokens whose vocabulary entry could spell a line break are decoded, so a
    262k-token vocabulary takes a fraction of a second, not a full decode.
    """
    maybe = sorted(
        i
        for token, i in tokenizer.get_vocab().items()
        if any(s in token for s in _NEWLINE_SPELLINGS)
    )
    pieces = tokenizer.batch_decode([[i] for i in maybe])
    stops = [i for i, piece in zip(maybe, pieces, strict=True) if "\n" in piece]
    eos = tokenizer.eos_token_id
    if eos is not None and eos not in stops:
        stops.append(int(eos))
    return sorted(stops)


class Ct2Engine:
    """A CTranslate2 generator over one converted model, with the LM's tokenizer.

    Args:
        model_dir: a CTranslate2 model directory (`gemma_ct2_dir`).
        tokenizer: the LM's Hugging Face tokenizer (ids to the model's tokens).
        stop_ids: the tokens that end a candidate (`stop_token_ids`).
        threads: CPU threads of the one generator.

    Raises:
        EngineError: the directory is not a loadable CTranslate2 model.
    """

    def __init__(
        self, model_dir: Path, tokenizer: Any, stop_ids: Sequence[int], *, threads: int = 2
    ) -> None:
        import ctranslate2

        self._ct2 = ctranslate2
        try:
            self.generator = ctranslate2.Generator(
                str(model_dir),
                device="cpu",
                compute_type=COMPUTE_TYPE,
                inter_threads=1,
                intra_threads=threads,
            )
        except (RuntimeError, ValueError, OSError) as exc:
            raise EngineError(
                f"CTranslate2 model {model_dir} cannot be loaded ({exc}); delete that "
                "directory or run `pepper-app policy prepare --rebuild`"
            ) from exc
        self.model_dir = model_dir
        self.tokenizer = tokenizer
        self.stop_ids = list(stop_ids)
        self._lock = threading.Lock()
        # The model's id -> the tokenizer's id (None: the whole vocabulary was kept).
        self._kept: list[int] | None = None
        self._known: set[str] = set()
        subset = model_dir / SUBSET_FILE
        if subset.is_file():
            try:
                self._kept = [int(i) for i in json.loads(subset.read_text(encoding="utf-8"))]
            except (OSError, ValueError, TypeError) as exc:
                raise EngineError(f"{subset}: not a list of token ids ({exc})") from exc
            self._known = set(tokenizer.convert_ids_to_tokens(self._kept))
        self._spelt: dict[int, list[str]] = {}

    def tokens(self, ids: Sequence[int]) -> list[str]:
        """The model's token strings for `ids`; a token outside the kept vocabulary is spelt.

        It is spelt with the longest kept tokens that make up its text, and a
        character none of them covers with its UTF-8 byte tokens (always kept).
        """
        out: list[str] = []
        for token_id, token in zip(
            ids, self.tokenizer.convert_ids_to_tokens(list(ids)), strict=True
        ):
            if self._kept is None or token in self._known:
                out.append(token)
            else:
                out += self._spell(int(token_id), token)
        return out

    def _spell(self, token_id: int, token: str) -> list[str]:
        if token_id not in self._spelt:
            pieces: list[str] = []
            start = 0
            while start < len(token):
                for end in range(len(token), start, -1):
                    if token[start:end] in self._known:
                        pieces.append(token[start:end])
                        start = end
                        break
                else:
                    pieces += [f"<0x{b:02X}>" for b in token[start].encode("utf-8")]
                    start += 1
            self._spelt[token_id] = pieces
        return self._spelt[token_id]

    def _ids(self, model_ids: Sequence[int]) -> list[int]:
        """The tokenizer's ids for the model's."""
        if self._kept is None:
            return list(model_ids)
        return [self._kept[i] for i in model_ids]

    def sample(
        self,
        prompts: Sequence[Sequence[int]],
        n: int,
        settings: SamplingSettings,
        *,
        seed: int,
        static_prefix: Sequence[int] = (),
    ) -> list[list[Sampled]]:
        """`n` sampled continuations of each prompt, most fluent first.

        Args:
            prompts: the per-turn prompt ids, each following `static_prefix`.
            n: candidates per prompt.
            settings: the sampling settings.
            seed: the call's sampling seed (taken modulo 2**32).
            static_prefix: ids every prompt starts with; their state is cached
                across calls with the same prefix.

        Returns:
            One list per prompt of `n` samples.

        Raises:
            ValueError: no prompts, `n` < 1, or an empty prompt with no prefix.
        """
        if not prompts or n < 1:
            raise ValueError(f"sample: expected prompts and n >= 1, got {len(prompts)} and {n}")
        if not static_prefix and not all(prompts):
            raise ValueError("sample: an empty prompt needs a static prefix")
        batch = [self.tokens(p) for p in prompts]
        with self._lock:
            self._ct2.set_random_seed(seed % (MAX_SEED + 1))
            results = self.generator.generate_batch(
                batch,
                static_prompt=self.tokens(static_prefix) if static_prefix else None,
                num_hypotheses=n,
                max_length=settings.max_new_tokens,
                sampling_temperature=settings.temperature,
                sampling_topk=settings.top_k,
                sampling_topp=settings.top_p,
                end_token=self.tokens(self.stop_ids),
                include_prompt_in_result=False,
                return_end_token=False,
                return_scores=True,
            )
        return [
            [
                Sampled(self._ids(ids), float(score))
                for ids, score in zip(r.sequences_ids, r.scores, strict=True)
            ]
            for r in results
        ]

    def warm_up(self) -> None:
        """One short generation, so start-up costs fall before the first live turn."""
        ids = self.tokenizer("Hello", add_special_tokens=True)["input_ids"]
        self.sample([ids], 1, SamplingSettings(max_new_tokens=2), seed=0)
