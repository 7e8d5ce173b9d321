"""The GPT response policy: sample from a causal LM on the shared prompt, learn online per user.

Sampling is from the full distribution (top_k=0, top_p=1, temperature 1), so the
KL that PPO measures against the reference model is honest; the pad logit is
masked so pad is never produced. A response stops at eos or a line break (the LM
starting the next turn) and is cut after its last complete sentence. With
`candidates` > 1, several responses are sampled in one batch and the one with
the highest predicted reward is spoken: this user's own predicted reaction
(`pepper_app.policy.preference`) once they have reacted often enough, the global
reward model (an injected scorer; by default the MiniLM one) until then. The
coherence term (`pepper_app.policy.coherence`, `[policy]` weights) is added to
that prediction for the ranking only: relevance to the utterance, congruence with
the person's emotion, fluency under this LM; for a person in distress it also
scales the prediction down (`CoherenceTerm.reward_share`), whose preference for
cheerful text would otherwise outvote sympathy. An LM whose tokenizer has a chat
template is prompted in it (`pepper_app.policy.chat_format`), others in the
corpus's plain format (`pepper_app.policy.prompting`), and a pre-trained base
(gemma-3-270m) few-shot, after a fixed prefix of example exchanges.

Engines. With a `Ct2Engine` (`pepper_app.policy.ct2_engine`, CTranslate2 int8),
live candidates are drawn there, with truncated sampling (`CT2_SAMPLING`), the
few-shot prefix's state cached across turns, and each candidate's fluency
coming with it. The torch model stays loaded beside it for what needs
gradients or exact log-probabilities: a user's own adapter and PPO. Under the
engine, online learning is the preference ranking (`PreferenceModel`, per
user, fast): `learn` updates it and leaves the LM alone, so every user shares
the engine. A user whose directory holds an adapter (tuned in torch, e.g. by an
earlier `engine = "torch"` session) is sampled in torch with it. Without an
engine, sampling is torch's and online learning also runs PPO on an adapter.

Decoding is `pepper_app.policy.sampling.sample_tokens`, the loop PPO's rollouts
and the policy server's batches use too. The per-user API the server builds on:
`for_user` (a copy with its own sampler and per-user state on the same loaded
LM), `reseed` (a request's own seed), `samples_from` (whether replies come from
a shared model, so requests can be batched), `draw_batch` (several requests'
first candidates in one decode) and `respond(ctx, draw)`.

Personalisation delegates to `pepper_app.policy.online.OnlineLearner`, whose
model is the one sampled from; when the user changes it is reset to the base
and restored from that user's directory under `users_dir`, if one was saved. A
`for_user` copy learns on its own copy of the base model, never the shared one.
"""

from __future__ import annotations

import copy
import hashlib
import logging
import re
import tempfile
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import torch

from pepper_app.core.atomic import atomic_dir, recover_dir
from pepper_app.core.dialogue import LearnStats, PolicyContext, PolicyResponse
from pepper_app.policy.base import Policy
from pepper_app.policy.chat_format import chat_prompt, uses_chat_template
from pepper_app.policy.config import PolicyConfig
from pepper_app.policy.ct2_engine import Ct2Engine, Sampled, SamplingSettings, stop_token_ids
from pepper_app.policy.lm import (
    GEMMA3,
    LMLoadError,
    LoadedLM,
    default_lm_name,
    load_lm,
    parameter_count,
)
from pepper_app.policy.preference import Embedder, PreferenceModel
from pepper_app.policy.prompting import (
    FEWSHOT_EXAMPLES,
    FEWSHOT_PREFIX,
    MAX_TURNS,
    fewshot_turn,
    has_sentence_end,
    prompt_for_context,
    truncate_response,
)
from pepper_app.policy.sampling import Decoding, sample_tokens

if TYPE_CHECKING:
    from pepper_app.affect.text import TextAffectModel
    from pepper_app.policy.coherence import CoherenceTerm

Scorer = Callable[[Sequence[str]], Sequence[float]]
MAX_NEW_TOKENS = 24
# How the CTranslate2 engine draws live candidates (CHANGELOG.md has the measurements).
CT2_SAMPLING = SamplingSettings(max_new_tokens=16, temperature=0.7, top_k=40, top_p=0.95)
# Model types that are pre-trained bases, prompted few-shot.
FEWSHOT_MODEL_TYPES = frozenset({"gemma3_text"})
# The largest seed drawn for one engine call.
_SEED_SPAN = 2**31 - 1
# Up to this size an LM is sampled with one CPU thread (see `_use_one_thread`).
SINGLE_THREAD_PARAMS = 50_000_000
# The share of the Respond deadline after which the coherence term skips its passes.
COHERENCE_BUDGET_SHARE = 0.5
log = logging.getLogger(__name__)
_UNSAFE_ID = re.compile(r"[^A-Za-z0-9_.-]+")


def _use_one_thread() -> None:
    """Sample small LMs with one torch thread (a process-wide setting).

    Batch-1 decoding of a small LM gains nothing from a second intra-op thread and
    loses badly on shared cores, where Respond's tail latency then misses its
    deadline (CHANGELOG.md has the figures).
    """
    if torch.get_num_threads() != 1:
        log.info(
            "GPT policy: small LM on CPU, using 1 torch thread (was %d)", torch.get_num_threads()
        )
        torch.set_num_threads(1)


def _coherence_term(config: PolicyConfig, reading: _SharedReading | None) -> CoherenceTerm | None:
    """The `[policy]` coherence ranking term (None when both weights are 0 or one candidate)."""
    weights = (config.relevance_weight, config.congruence_weight, config.fluency_weight)
    if config.candidates < 2 or not any(weights):
        return None
    from pepper_app.policy.coherence import CoherenceTerm

    return CoherenceTerm(
        relevance_weight=config.relevance_weight,
        congruence_weight=config.congruence_weight,
        fluency_weight=config.fluency_weight,
        emotions=None if reading is None else reading.probabilities,
    )


class _SharedReading:
    """One text-model pass per set of candidates, shared by the reward and the coherence term.

    The MiniLM reward reads r of each candidate (as `MiniLMRewardModel.score`), the
    coherence term its emotion probabilities; a second pass would cost as much as
    the first. Thread-safe.
    """

    def __init__(self, model: TextAffectModel) -> None:
        self.model = model
        self.lock = threading.Lock()
        self.last: tuple[tuple[str, ...], list[Any]] = ((), [])

    def read(self, texts: Sequence[str]) -> list[Any]:
        key = tuple(texts)
        with self.lock:
            if self.last[0] != key:
                self.last = (key, self.model.predict(list(key)))
            return self.last[1]

    def reward(self, texts: Sequence[str]) -> list[float]:
        from pepper_app.affect.circumplex import affect_reward

        return [affect_reward(a) for a in self.read(texts)]

    def probabilities(self, texts: Sequence[str]) -> Any:
        import numpy as np

        return np.asarray([a.probs for a in self.read(texts)])


@dataclass(frozen=True, eq=False)
class Draw:
    """The first candidates of one respond turn, drawn ahead of it (`GptPolicy.draw_batch`).

    `generator_state` is the state of the turn's generator after the draw: a
    retry after an all-empty draw continues from there, as it would unbatched.
    """

    prompt: str
    ids: list[int]
    texts: list[str]
    generator_state: torch.Tensor
    fluency: dict[str, float] | None = None


def prompt_style(lm: LoadedLM) -> str:
    """How `lm` is prompted: "chat" (its chat template), "fewshot" (a base LM) or "corpus"."""
    if uses_chat_template(lm.tokenizer):
        return "chat"
    if getattr(lm.model.config, "model_type", None) in FEWSHOT_MODEL_TYPES:
        return "fewshot"
    return "corpus"


def build_engine(lm: LoadedLM, config: PolicyConfig) -> Ct2Engine | None:
    """The CTranslate2 engine `config.engine` asks for on `lm` (None: decode in torch).

    "auto" gives one for gemma-3-270m, and for a gemma-3 model directory of its
    own (a PPO output's merged `policy/`), on the CPU; "ctranslate2" insists on it.

    Raises:
        LMLoadError: "ctranslate2" for an LM without a converter, or a failed conversion.
    """
    local = Path(lm.name).expanduser()
    convertible = lm.name == GEMMA3 or (
        getattr(lm.model.config, "model_type", None) in FEWSHOT_MODEL_TYPES and local.is_dir()
    )
    wants = config.engine == "ctranslate2" or (
        config.engine == "auto" and convertible and lm.device.type == "cpu"
    )
    if not wants:
        return None
    if not convertible:
        raise LMLoadError(
            f"[policy] engine = 'ctranslate2' is available for lm = {GEMMA3!r} and gemma-3 "
            f"model directories, not {lm.name!r}; use engine = 'torch' (or 'auto')"
        )
    from pepper_app.core.errors import PepperAppError
    from pepper_app.policy.ct2_engine import gemma_ct2_dir, local_ct2_dir

    try:
        directory = gemma_ct2_dir() if lm.name == GEMMA3 else local_ct2_dir(local)
        return Ct2Engine(
            directory, lm.tokenizer, stop_token_ids(lm.tokenizer), threads=config.engine_threads
        )
    except PepperAppError as exc:
        raise LMLoadError(f"LM {lm.name!r}: {exc}") from exc


def _normalised(text: str) -> str:
    return " ".join(re.sub(r"[^\w\s']", " ", text.lower()).split())


def echoed_lines(ctx: PolicyContext) -> frozenset[str]:
    """What a candidate must not repeat: the person's line, the history, the prompt's examples.

    A base LM continuing a script readily copies a line it has just read; said
    back, it answers nothing.
    """
    lines = [ctx.user_text, *(turn.text for turn in ctx.history)]
    lines += [line for _, said, answer in FEWSHOT_EXAMPLES for line in (said, answer)]
    return frozenset(_normalised(line) for line in lines)


def fresh(text: str, seen: frozenset[str]) -> bool:
    """Whether `text` is a non-empty candidate that repeats none of the `seen` lines."""
    return bool(text) and _normalised(text) not in seen


def batch_seed(seeds: Sequence[int]) -> int:
    """One engine call's seed for requests that drew `seeds` (the seed itself for one)."""
    if len(seeds) == 1:
        return seeds[0]
    digest = hashlib.sha256(",".join(str(s) for s in seeds).encode("ascii")).digest()
    return int.from_bytes(digest[:4], "big") % _SEED_SPAN


def user_slug(user_id: str) -> str:
    """A file-safe, collision-free name for a user id."""
    digest = hashlib.sha1(user_id.encode("utf-8")).hexdigest()[:8]
    return f"{_UNSAFE_ID.sub('_', user_id)[:40]}-{digest}"


class GptPolicy(Policy):
    """A causal LM that samples `candidates` responses and speaks the best-ranked one.

    Ranking uses the reward `scorer` (and the coherence term), or once a user has
    given enough reactions their preference model; `learn` runs online PPO on a
    per-user adapter. Calls are serialised by an internal lock (the policy worker
    runs them one at a time anyway).

    Args:
        lm: the loaded LM and tokenizer.
        seed: seeds the sampler.
        candidates: responses sampled per turn (>= 1).
        max_new_tokens: the longest response, in tokens.
        scorer: the reward of each candidate text (None: no reward ranking).
        personalise: learn per user (adapters and a preference model).
        users_dir: where per-user state is saved (None: a temporary directory).
        embed: sentence embeddings for the preference model.
        coherence: the coherence ranking term, if active.
        coherence_budget_s: past this much of a turn the coherence term skips its
            model passes (None: never).
        engine: draws live candidates (None: torch's `sample_tokens`).
        sampling: the engine's sampling settings.

    Raises:
        ValueError: `candidates` < 1.
    """

    name = "gpt"

    def __init__(
        self,
        lm: LoadedLM,
        *,
        seed: int = 0,
        candidates: int = 1,
        max_new_tokens: int = MAX_NEW_TOKENS,
        scorer: Scorer | None = None,
        personalise: bool = True,
        users_dir: Path | None = None,
        embed: Embedder | None = None,
        coherence: CoherenceTerm | None = None,
        coherence_budget_s: float | None = None,
        engine: Ct2Engine | None = None,
        sampling: SamplingSettings = CT2_SAMPLING,
    ) -> None:
        if candidates < 1:
            raise ValueError(f"candidates must be >= 1, got {candidates}")
        self.lm = lm
        self.base_model = lm.model
        self.candidates = candidates
        self.max_new_tokens = max_new_tokens
        self.scorer = scorer
        self.personalise = personalise
        self.seed = seed
        self._generator = torch.Generator().manual_seed(seed)
        self._lock = threading.Lock()
        tokenizer = lm.tokenizer
        self._pad_id = int(tokenizer.pad_token_id)
        self._eos_id = tokenizer.eos_token_id
        self._stops = self._stop_table()
        self._context = self._context_length()
        self.engine = engine
        self.sampling = sampling
        self.style = prompt_style(lm)
        # The few-shot prefix's ids: the same every turn (the engine caches its state).
        self._prefix_ids: list[int] = (
            list(tokenizer(FEWSHOT_PREFIX)["input_ids"]) if self.style == "fewshot" else []
        )
        # Text -> fluency of the engine's latest draw, for the coherence term.
        self._fluency: dict[str, float] = {}
        self._tmp: tempfile.TemporaryDirectory[str] | None = None
        self._users_dir = users_dir
        self._learner: Any = None
        self._user: str | None = None
        # True for a `for_user` copy until it learns: base_model is the template's.
        self._shared_base = False
        # Ranking by a user's taste needs candidates to choose from and an embedder.
        self.coherence = coherence if coherence is not None and coherence.active else None
        # Past this much of a turn, the coherence term skips its model passes (None: never).
        self.coherence_budget_s = coherence_budget_s
        self.preference = (
            PreferenceModel(embed) if personalise and embed is not None and candidates > 1 else None
        )

    @classmethod
    def from_config(
        cls,
        config: PolicyConfig,
        *,
        seed: int,
        scorer: Scorer | None = None,
        text_model: TextAffectModel | None = None,
    ) -> GptPolicy:
        """The policy for `[policy]`: config.lm, or the default LM (`default_lm_name`).

        With candidates, the MiniLM reward model ranks them and embeds them for the
        preference model: `text_model` (the affect estimator's, so the session holds
        one copy) or the default one. The engine is `build_engine`'s.

        Raises:
            LMLoadError: the LM or its engine cannot be loaded.
        """
        lm = load_lm(config.lm if config.lm else default_lm_name(), device=config.device)
        engine = build_engine(lm, config)
        embed: Embedder | None = None
        reading: _SharedReading | None = None
        if scorer is None and config.candidates > 1:
            from pepper_app.policy.reward import MiniLMRewardModel

            reward = MiniLMRewardModel(text_model)
            reading = _SharedReading(reward.model)
            scorer, embed = reading.reward, reward.model.embed
        policy = cls(
            lm,
            seed=seed,
            candidates=config.candidates,
            max_new_tokens=MAX_NEW_TOKENS if engine is None else CT2_SAMPLING.max_new_tokens,
            scorer=scorer,
            personalise=config.personalise,
            users_dir=config.users_dir,
            embed=embed,
            coherence=_coherence_term(config, reading),
            coherence_budget_s=config.deadline_ms * COHERENCE_BUDGET_SHARE / 1000.0,
            engine=engine,
        )
        if lm.device.type == "cpu" and parameter_count(lm.model) <= SINGLE_THREAD_PARAMS:
            _use_one_thread()
        policy.warm_up()
        return policy

    @torch.no_grad()
    def warm_up(self) -> None:
        """Run one pass through each model a live turn uses before the first one.

        torch's start-up costs would otherwise fall on turn 1 and can push it past
        Respond's deadline. With the engine, live turns do not touch the torch
        copy, so only the engine (and its cached prefix) is warmed.
        """
        ids = self.lm.tokenizer("Robot:")["input_ids"] or [self._pad_id]
        if self.engine is None:
            self.lm.model(input_ids=torch.tensor([ids], device=self.lm.device), use_cache=True)
        else:
            self.engine.warm_up()
            if self._prefix_ids:  # computes and caches the few-shot prefix's state
                self.engine.sample(
                    [ids],
                    1,
                    replace(self.sampling, max_new_tokens=1),
                    seed=0,
                    static_prefix=self._prefix_ids,
                )
        if self.scorer is not None:
            self.scorer(["Hello there.", "Nice to meet you!"])
        if self.preference is not None:
            self.preference.features(["Hello there."])
        if self.coherence is not None:
            self.coherence.warm_up()

    def _stop_table(self) -> torch.Tensor:
        """Tokens that end a response: eos and anything containing a line break."""
        vocab = self.lm.model.get_output_embeddings().weight.shape[0]
        table = torch.zeros(vocab, dtype=torch.bool)
        for i in stop_token_ids(self.lm.tokenizer):
            if i < vocab:
                table[i] = True
        return table

    def _context_length(self) -> int:
        config = self.lm.model.config
        for name in ("n_positions", "max_position_embeddings", "n_ctx"):
            value = getattr(config, name, None)
            if isinstance(value, int) and value > 0:
                return value
        return 1024

    def prompt_ids(self, ctx: PolicyContext) -> tuple[str, list[int]]:
        """The prompt with as many recent turns as fit before the response budget."""
        budget = self._context - self.max_new_tokens
        chat = self.style == "chat"
        for turns in range(MAX_TURNS, -1, -1):
            if self.style == "fewshot":
                turn = fewshot_turn(ctx, max_turns=turns)
                prompt = FEWSHOT_PREFIX + turn
                ids = (
                    self._prefix_ids
                    + self.lm.tokenizer(turn, add_special_tokens=False)["input_ids"]
                )
            elif chat:
                prompt = chat_prompt(self.lm.tokenizer, ctx, max_turns=turns)
                ids = self.lm.tokenizer(prompt, add_special_tokens=False)["input_ids"]
            else:
                prompt = prompt_for_context(ctx, max_turns=turns)
                ids = self.lm.tokenizer(prompt)["input_ids"]
            if len(ids) <= budget:
                return prompt, ids
        return prompt, ids[-budget:]

    @property
    def decoding(self) -> Decoding:
        """How responses are drawn: the full distribution, pad masked, ending at a stop token."""
        return Decoding(pad_id=self._pad_id, stops=self._stops, max_new_tokens=self.max_new_tokens)

    def uses_engine(self) -> bool:
        """Whether live candidates come from the engine (it is set, and no adapter is on)."""
        return self.engine is not None and self._learner is None

    def _next_seed(self, generator: torch.Generator | None = None) -> int:
        """An engine call's seed, drawn from the turn's generator (reseed makes it repeat)."""
        source = self._generator if generator is None else generator
        return int(torch.randint(0, _SEED_SPAN, (1,), generator=source))

    def _engine_draw(
        self, prompts: Sequence[Sequence[int]], n: int, seed: int
    ) -> list[list[Sampled]]:
        """Up to `n` engine candidates per prompt; a shared few-shot prefix is passed as static.

        A candidate cut off by the token budget before its first sentence ended
        is dropped while another of its prompt is whole (it would be spoken
        unfinished).
        """
        assert self.engine is not None
        prefix = self._prefix_ids
        if prefix and all(list(p[: len(prefix)]) == prefix for p in prompts):
            rests = [list(p[len(prefix) :]) for p in prompts]
            groups = self.engine.sample(rests, n, self.sampling, seed=seed, static_prefix=prefix)
        else:
            groups = self.engine.sample(prompts, n, self.sampling, seed=seed)
        budget = self.sampling.max_new_tokens
        decode = self.lm.tokenizer.decode
        whole = [
            [s for s in group if len(s.ids) < budget or has_sentence_end(decode(s.ids))]
            for group in groups
        ]
        return [kept or group for kept, group in zip(whole, groups, strict=True)]

    def _fluency_of(self, samples: Sequence[Sampled]) -> dict[str, float]:
        """Each sample's response text -> its fluency (the best, for equal texts)."""
        fluency: dict[str, float] = {}
        for text, sample in zip(self.texts([s.ids for s in samples]), samples, strict=True):
            fluency[text] = max(sample.logprob, fluency.get(text, sample.logprob))
        return fluency

    def sample_ids(self, prompt_ids: Sequence[int], n: int) -> list[list[int]]:
        """`n` continuations of one prompt, sampled together.

        Each row ends at its first stop token (eos, line break), which is dropped.
        From the engine, rows are drawn with `sampling` and their fluency is kept
        for the turn's ranking; in torch, from the full distribution (pad masked,
        no top-k/top-p), the prompt run once and its cache copied to the `n` rows.
        """
        if self.uses_engine():
            samples = self._engine_draw([prompt_ids], n, self._next_seed())[0]
            self._fluency = self._fluency_of(samples)
            return [s.ids for s in samples]
        decoded = sample_tokens(
            self.lm.model,
            [prompt_ids],
            self.decoding,
            self._generator,
            rows_per_prompt=n,
            device=self.lm.device,
        )
        return decoded.rows()

    @torch.no_grad()
    def candidate_logprobs(self, prompt_ids: Sequence[int], texts: Sequence[str]) -> list[float]:
        """Mean log-probability per token of each text and its eos, given the prompt.

        It is the coherence term's fluency. The prompt runs once and its cache is
        copied to the rows, as in `sample_ids`.
        """
        if not texts:
            return []
        tokenizer = self.lm.tokenizer
        model, device = self.lm.model, self.lm.device
        ends = [] if self._eos_id is None else [int(self._eos_id)]
        budget = max(1, self._context - len(prompt_ids))
        rows = [
            (tokenizer(" " + t, add_special_tokens=False)["input_ids"] + ends)[:budget] or ends
            for t in texts
        ]
        prompt = torch.tensor([list(prompt_ids)], dtype=torch.long, device=device)
        out = model(input_ids=prompt, use_cache=True, logits_to_keep=1)
        first = torch.log_softmax(out.logits[0, -1].float(), dim=-1).cpu()
        width = max(len(r) for r in rows)
        sums = [float(first[r[0]]) if r else 0.0 for r in rows]
        if width > 1:
            cache = out.cache
            cache.batch_repeat_interleave(len(rows))
            ids = torch.full((len(rows), width - 1), self._pad_id, dtype=torch.long)
            mask = torch.zeros((len(rows), len(prompt_ids) + width - 1), dtype=torch.long)
            mask[:, : len(prompt_ids)] = 1
            for i, row in enumerate(rows):
                if len(row) > 1:
                    ids[i, : len(row) - 1] = torch.tensor(row[:-1])
                    mask[i, len(prompt_ids) : len(prompt_ids) + len(row) - 1] = 1
            logits = model(
                input_ids=ids.to(device), attention_mask=mask.to(device), cache=cache
            ).logits
            logp = torch.log_softmax(logits.float(), dim=-1).cpu()
            for i, row in enumerate(rows):
                for j, token in enumerate(row[1:]):
                    sums[i] += float(logp[i, j, token])
        return [total / max(1, len(row)) for total, row in zip(sums, rows, strict=True)]

    def sample(self, prompt_ids: Sequence[int], n: int) -> list[str]:
        """`n` responses to one prompt, each cut after its last complete sentence."""
        return self.texts(self.sample_ids(prompt_ids, n))

    def texts(self, rows: Sequence[Sequence[int]]) -> list[str]:
        """Sampled token rows as responses, each cut after its last complete sentence."""
        return [
            truncate_response(self.lm.tokenizer.decode(list(row), skip_special_tokens=True))
            for row in rows
        ]

    def reseed(self, seed: int) -> None:
        """Restart the sampler from `seed` (a served request's own seed)."""
        self._generator.manual_seed(seed)

    def samples_from(self, model: Any) -> bool:
        """Whether this policy samples from `model` as it is (no learner of its own).

        Policies that do can have their requests decoded together (`draw_batch`).
        """
        return self._learner is None and self.lm.model is model

    @staticmethod
    def draw_batch(requests: Sequence[tuple[GptPolicy, PolicyContext, int]]) -> list[Draw]:
        """The first candidates of each (policy, context, seed) request, decoded in one batch.

        Every policy must sample from the same model (`samples_from`) with the same
        settings; each request's rows are drawn with a generator seeded from its
        seed, until they all ended, so each `Draw` holds the candidates, and the
        generator state, that `reseed(seed)` then `respond(ctx)` would have drawn
        alone (up to float rounding between batch shapes). Pass a draw to
        `respond(ctx, draw)` to finish the turn. A policy may appear more than once.

        With the engine, all prompts go to one `generate_batch` call whose seed
        is drawn from the requests' generators (one request: the seed it would
        draw alone, so a batch of one is the unbatched turn); a request's
        candidates then depend on its seed and on the batch it came in.

        Raises:
            ValueError: no requests, or policies that cannot share one decode.
        """
        if not requests:
            raise ValueError("draw_batch: no requests; expected at least one")
        policies = list({id(p): p for p, _, _ in requests}.values())
        policies.sort(key=id)
        for policy in policies:
            policy._lock.acquire()
        try:
            for policy, ctx, _ in requests:
                policy._prepare(ctx)
            first = requests[0][0]
            for policy in policies:
                same = (
                    policy.samples_from(first.lm.model)
                    and policy.candidates == first.candidates
                    and policy.max_new_tokens == first.max_new_tokens
                    and policy._pad_id == first._pad_id
                    and torch.equal(policy._stops, first._stops)
                    and policy.uses_engine() == first.uses_engine()
                    and policy.engine is first.engine
                    and policy.sampling == first.sampling
                )
                if not same:
                    raise ValueError(
                        "draw_batch: the policies do not sample from one model with the same "
                        "settings; decode them apart (respond)"
                    )
            prompts = [policy.prompt_ids(ctx) for policy, ctx, _ in requests]
            generators = [torch.Generator().manual_seed(seed) for _, _, seed in requests]
            if first.uses_engine():
                seeds = [first._next_seed(g) for g in generators]
                groups = first._engine_draw(
                    [ids for _, ids in prompts], first.candidates, batch_seed(seeds)
                )
                return [
                    Draw(
                        prompt,
                        list(ids),
                        first.texts([s.ids for s in samples]),
                        generator.get_state(),
                        first._fluency_of(samples),
                    )
                    for (prompt, ids), samples, generator in zip(
                        prompts, groups, generators, strict=True
                    )
                ]
            decoded = sample_tokens(
                first.lm.model,
                [ids for _, ids in prompts],
                first.decoding,
                generators,
                rows_per_prompt=first.candidates,
                device=first.lm.device,
            )
        finally:
            for policy in reversed(policies):
                policy._lock.release()
        return [
            Draw(prompt, list(ids), first.texts(rows), generator.get_state())
            for (prompt, ids), rows, generator in zip(
                prompts, decoded.groups(), generators, strict=True
            )
        ]

    def _prepare(self, ctx: PolicyContext) -> None:
        """On `ctx`'s user (personalised), under the lock."""
        if self.personalise and ctx.user_id != self._user:
            self._switch_user(ctx.user_id)

    def respond(self, ctx: PolicyContext, draw: Draw | None = None) -> PolicyResponse:
        """The best-ranked of `candidates` responses to `ctx`.

        With `draw` (from `draw_batch`), its candidates are the turn's first draw
        and the sampler continues from its generator state; the rest of the turn
        (a retry after an all-empty draw, ranking) is the same.
        """
        start = time.perf_counter()
        with self._lock:
            self._prepare(ctx)
            self._fluency = {}
            seen = echoed_lines(ctx)
            if draw is None:
                prompt, ids = self.prompt_ids(ctx)
                texts = [t for t in self.sample(ids, self.candidates) if fresh(t, seen)]
            else:
                prompt, ids = draw.prompt, draw.ids
                self._generator.set_state(draw.generator_state)
                self._fluency = dict(draw.fluency or {})
                texts = [t for t in draw.texts if fresh(t, seen)]
            if not texts:
                texts = [t for t in self.sample(ids, self.candidates) if fresh(t, seen)]
            fluency = self._fluency
        if not texts:
            texts = [""]
        predicted: float | None = None
        choice = 0
        by_preference = False
        scores: list[float] | None = None
        if len(texts) > 1 and self.preference is not None and self.preference.ready:
            with self._lock:
                scores = self.preference.predict(texts)
            by_preference = True
        elif self.scorer is not None:
            scores = [float(s) for s in self.scorer(texts)]
        order = list(range(len(texts)))
        late = False
        if self.coherence is not None and len(texts) > 1:
            budget = self.coherence_budget_s
            late = budget is not None and time.perf_counter() - start > budget
            logprobs: list[float] | None = None
            if self.coherence.fluency_weight != 0.0:
                if all(t in fluency for t in texts):  # the engine's, at no extra pass
                    logprobs = [fluency[t] for t in texts]
                elif not late:
                    logprobs = self.candidate_logprobs(ids, texts)
            feeling = None if ctx.affect is None else ctx.affect.fused.probs
            bonus = self.coherence.bonus(
                ctx.user_text, feeling, texts, logprobs, relevance=not late
            )
            base = scores if scores is not None else [0.0] * len(texts)
            # The reward prefers cheerful text: scaled down for a person in distress.
            share = self.coherence.reward_share(ctx.user_text, feeling)
            ranking = [b + share * s for b, s in zip(bonus, base, strict=True)]
            order.sort(key=lambda i: -ranking[i])
            choice = order[0]
            predicted = None if scores is None else scores[choice]
        elif scores is not None:
            order.sort(key=lambda i: -scores[i])
            choice = order[0]
            predicted = scores[choice]
        alternatives = tuple(
            (texts[i], None if scores is None else scores[i])
            for i in order[1:]
            if texts[i] != texts[choice]
        )
        return PolicyResponse(
            text=texts[choice],
            source="gpt",
            predicted_reward=predicted,
            latency_s=time.perf_counter() - start,
            query=prompt,
            extras={
                "candidates": float(len(texts)),
                "prompt_tokens": float(len(ids)),
                "ranked_by_preference": float(by_preference),
                "coherence_late": float(late),
            },
            alternatives=alternatives,
        )

    # Personalisation: one OnlineLearner, reset or restored whenever the user changes.

    def users_dir(self) -> Path:
        if self._users_dir is None:
            self._tmp = tempfile.TemporaryDirectory(prefix="pepper-app-users-")
            self._users_dir = Path(self._tmp.name)
        return self._users_dir

    def user_path(self, user_id: str) -> Path:
        return self.users_dir() / user_slug(user_id)

    @property
    def learner(self) -> Any:
        """The online learner (`pepper_app.policy.online.OnlineLearner`), once there is one."""
        return self._learner

    def for_user(self, user_id: str) -> GptPolicy:
        """A policy for one user on this one's loaded LM, reward model and ranking terms.

        It has its own sampler (seeded with `seed`), lock, learner and preference
        model, and samples from this policy's base model, shared, until it learns:
        then it copies the base first. It saves under this policy's `users_dir()`
        and, personalised, starts from what was saved for `user_id`, if anything.
        """
        users_dir = self.users_dir()  # one directory for every copy (a temporary one if unset)
        policy = copy.copy(self)
        policy.lm = replace(self.lm, model=self.base_model)
        policy._generator = torch.Generator().manual_seed(self.seed)
        policy._lock = threading.Lock()
        policy._learner = None
        policy._user = None
        policy._users_dir = users_dir
        policy._shared_base = True
        if self.preference is not None:
            policy.preference = self.preference.empty_like()
        if policy.personalise:
            policy.load_user(user_id)
        return policy

    def own_model(self) -> None:
        """Copy the shared base model for this policy alone (a `for_user` copy that learns)."""
        if self._shared_base and self._learner is None:
            self.base_model = copy.deepcopy(self.base_model)
            self.lm = replace(self.lm, model=self.base_model)
            self._shared_base = False

    def _ensure_learner(self) -> Any:
        if self._learner is None:
            self.own_model()
            from pepper_app.policy.adapters import resolve_mode
            from pepper_app.policy.online import OnlineLearner
            from pepper_app.policy.ppo import PPOConfig

            # LoRA: the reference is the base with the user's adapter off, not a second copy.
            ref_model = None
            if resolve_mode("auto", parameter_count(self.base_model)) == "full":
                ref_model = copy.deepcopy(self.base_model).eval()
                for parameter in ref_model.parameters():
                    parameter.requires_grad_(False)
            self._learner = OnlineLearner(
                self.base_model,
                ref_model,
                self.lm.tokenizer,
                config=PPOConfig.online(seed=self.seed),
            )
        return self._learner

    def _switch_user(self, user_id: str) -> None:
        """Back to the base model for `user_id`, then to what was saved for them, if anything."""
        self._user = user_id
        path = self.user_path(user_id)
        recover_dir(path)
        if self._learner is not None:
            self._learner.reset()
        if self.preference is not None:
            self.preference.load(path)
        from pepper_app.policy.online import META_FILE

        # Under the engine only a saved adapter brings the learner (and torch) in.
        if path.exists() and (self.engine is None or (path / META_FILE).is_file()):
            self._ensure_learner().load(path)
        self._sync_model()

    def _sync_model(self) -> None:
        """Generate with the learner's model (a LoRA wrapper for large LMs), in eval mode."""
        self.lm.model = self._learner.model if self._learner is not None else self.base_model
        self.lm.model.eval()

    def learn(self, ctx: PolicyContext, response: PolicyResponse, score: float) -> LearnStats:
        """One online update from the person's reaction `score` to `response`.

        The preference model observes it; PPO steps the user's adapter in torch
        unless the engine samples for this user (no adapter of theirs), where the
        update is the preference ranking alone (`updated` False: the LM is unchanged).
        """
        if not self.personalise or response.source != "gpt" or not response.query:
            return LearnStats(updated=False, score=score)
        with self._lock:
            if ctx.user_id != self._user:
                self._switch_user(ctx.user_id)
            if self.preference is not None:
                self.preference.observe(response.text, score)
            if self.uses_engine():
                return LearnStats(updated=False, score=score)
            stats: LearnStats = self._ensure_learner().step(response.query, response.text, score)
            self._sync_model()
        return stats

    def save_user(self, user_id: str) -> None:
        with self._lock:
            if self._user != user_id:
                return
            preference = self.preference if self.preference and self.preference.n > 0 else None
            if self._learner is None and preference is None:
                return
            # The adapter's files and the preference model change as one: a kill
            # mid-save leaves the user's previous directory whole.
            with atomic_dir(self.user_path(user_id)) as tmp:
                if self._learner is not None:
                    self._learner.save(tmp)
                if preference is not None:
                    preference.save(tmp)

    def load_user(self, user_id: str) -> None:
        with self._lock:
            self._switch_user(user_id)
