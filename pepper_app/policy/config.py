"""Configuration of the response policy (the `[policy]` table)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from pepper_app.core.errors import ConfigError
from pepper_app.core.tables import check_range

ENGINES = ("auto", "ctranslate2", "torch")


@dataclass(frozen=True)
class PolicyConfig:
    """The `[policy]` table: which policy answers and how it ranks its candidates.

    `lm` names the GPT policy's LM: "gemma3-270m" (the default base, from its
    wheel), "smollm2", "tiny" (the embedded model), a model directory or a hub id;
    None means the default (`pepper_app.policy.lm.default_lm_name`: the
    PEPPER_APP_LM environment variable if set, else "gemma3-270m"). `engine`
    decodes live turns: "ctranslate2" (int8 on the CPU; the wheel models only),
    "torch", or "auto" (ctranslate2 where the LM has a converter, else torch).
    `engine_threads` is the CTranslate2 generator's CPU threads.

    `validate()` raises `ConfigError` naming the field, its value and the range.
    """

    kind: Literal["gpt", "rules", "remote"] = "gpt"
    lm: str | None = None
    engine: Literal["auto", "ctranslate2", "torch"] = "auto"
    engine_threads: int = 2
    # Respond's two budgets (behaviours/respond.py): once the person has waited
    # `filler_ms` since their words arrived, the robot says a short filler while
    # the policy goes on thinking (0, or a value >= deadline_ms, never fills);
    # past `deadline_ms` of real time from the request the rule fallback answers.
    filler_ms: float = 500.0
    deadline_ms: float = 4000.0
    candidates: int = 3
    personalise: bool = True
    device: Literal["auto", "cpu", "cuda"] = "auto"
    # Where per-user adapters live; None keeps them for the process lifetime only.
    users_dir: Path | None = None
    # A served policy (`pepper-app serve policy`): its zenoh endpoint; implies kind "remote".
    remote: str | None = None
    # The coherence ranking term beside the reward (pepper_app.policy.coherence);
    # all 0 switches it off.
    relevance_weight: float = 3.0
    congruence_weight: float = 3.0
    fluency_weight: float = 1.0

    def __post_init__(self) -> None:
        if self.remote is not None and self.kind == "gpt":
            object.__setattr__(self, "kind", "remote")  # `remote` alone names a served policy

    def validate(self) -> None:
        if self.engine not in ENGINES:
            raise ConfigError("[policy]", "engine", self.engine, f"one of {', '.join(ENGINES)}")
        check_range("[policy]", "engine_threads", self.engine_threads, 1, 64)
        check_range("[policy]", "deadline_ms", self.deadline_ms, 1.0, 60_000.0)
        check_range("[policy]", "filler_ms", self.filler_ms, 0.0, 60_000.0)
        check_range("[policy]", "candidates", self.candidates, 1, 16)
        check_range("[policy]", "relevance_weight", self.relevance_weight, 0.0, 100.0)
        check_range("[policy]", "congruence_weight", self.congruence_weight, 0.0, 100.0)
        check_range("[policy]", "fluency_weight", self.fluency_weight, 0.0, 100.0)
