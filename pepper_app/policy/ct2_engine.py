"""CTranslate2 int8 sampling for the GPT policy: the live engine of the default base.

torch decoding of gemma-3-270m on two CPU cores takes tens of seconds a turn;
CTranslate2's int8 kernels bring it within a conversational budget. The
transformers directory of the base (`pepper_app.policy.gemma.model_dir`) is
converted once into ``<model root>/ctranslate2-int8/`` (same cache contract as
`pepper_app.policy.gemma`: built in a temporary directory and renamed into place,
a manifest checked on every load, a lock against concurrent builds).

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

import threading
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pepper_app.core.errors import PepperAppError
from pepper_app.core.tables import check_range
from pepper_app.policy import gemma

CT2_FORMAT = "ctranslate2-int8"
COMPUTE_TYPE = "int8"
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


def _convert(source: Path, out: Path) -> None:
    """Convert the transformers directory `source` to CTranslate2 int8 in `out`."""
    import json
    import shutil
    import tempfile

    from ctranslate2.converters import TransformersConverter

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
        TransformersConverter(str(stage), low_cpu_mem_usage=True).convert(
            str(target), quantization=COMPUTE_TYPE, force=True
        )
    for entry in target.iterdir():
        shutil.move(str(entry), out / entry.name)
    target.rmdir()


def gemma_ct2_dir(*, progress: gemma.Progress | None = None) -> Path:
    """gemma-3-270m as a CTranslate2 int8 model directory, converted on first use.

    Raises:
        GemmaMissing: the wheel is not installed.
        ModelCacheError: the cache cannot be written.
        EngineError: the conversion failed.
    """
    source = gemma.model_dir(progress=progress)
    say = progress or gemma.log.info

    def build(out: Path) -> None:
        say(f"{gemma.NAME}: converting to CTranslate2 int8")
        try:
            _convert(source, out)
        except (ValueError, KeyError, RuntimeError, NotImplementedError) as exc:
            raise EngineError(f"{gemma.NAME}: the CTranslate2 conversion failed ({exc})") from exc

    return gemma.cached_build(gemma.model_root() / CT2_FORMAT, CT2_FORMAT, build, progress)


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

    def tokens(self, ids: Sequence[int]) -> list[str]:
        """The model's token strings for `ids`."""
        tokens: list[str] = self.tokenizer.convert_ids_to_tokens(list(ids))
        return tokens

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
                end_token=self.stop_ids,
                include_prompt_in_result=False,
                return_end_token=False,
                return_scores=True,
            )
        return [
            [
                Sampled(list(ids), float(score))
                for ids, score in zip(r.sequences_ids, r.scores, strict=True)
            ]
            for r in results
        ]

    def warm_up(self) -> None:
        """One short generation, so start-up costs fall before the first live turn."""
        ids = self.tokenizer("Hello", add_special_tokens=True)["input_ids"]
        self.sample([ids], 1, SamplingSettings(max_new_tokens=2), seed=0)
