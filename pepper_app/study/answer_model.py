"""How a simulated participant answers the questionnaires: a documented, seeded model.

The answers test the pipeline (pages, storage, export, statistics), not the
study's hypothesis: the model below decides by construction how experience
maps to scores.

Every item is answered from a latent value `z` (about -1..1) on the item's
*scored* direction (after reverse scoring): the scored answer is
`round(mid + 0.75 * half_range * z + noise)`, clipped to the scale, with
`noise ~ N(0, ITEM_NOISE_SD * half_range)`; a reverse-scored item's raw answer is
`min + max - scored`. So reverse items come out consistently with their
subscale, and internal consistency (alpha) is high but not perfect.

- NARS (before the first session): an attitude trait. `z` = the persona's
  `NARS_TRAIT` + an individual offset N(0, 0.4) + a per-subscale offset
  N(0, 0.25); higher = more negative attitude. Independent of the condition.
- UES-SF (after the last session): from what the person lived through, read
  off the session record: mean fused valence `v` and arousal `a` over turns,
  the fallback rate `f` (turns the rule fallback spoke) and the silence rate
  `s` (turns with no words heard, re-prompts that went unanswered), plus an
  individual engagement trait `e` ~ N(0, 0.3) and the person's NARS trait `n`:
  FA = 0.8a + 0.6v + e - 0.2n; PU = 0.8v - 1.5f - 1.0s + e - 0.2n;
  AE = 0.3v + e - 0.3n + 0.2; RW = 1.2v + 0.3a - 0.8f + e - 0.2n.
- SAM (after every session): the simulated person's own rating at the end of
  the session (`sim.expression.sam` of their felt valence and arousal), which
  the session record already holds.
- Any other questionnaire (a study's own data file): `z` = v + e for every subscale.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pepper_app.record.store import TurnRecord
from pepper_app.study.questionnaires import Questionnaire

ITEM_NOISE_SD = 0.3
NARS_TRAIT: dict[str, float] = {
    "enthusiast": -0.7,
    "introvert": 0.3,
    "skeptic": 0.7,
    "empath": -0.4,
    "grump": 0.8,
}


@dataclass(frozen=True)
class Experience:
    """What a simulated participant lived through in their sessions."""

    mean_valence: float
    mean_arousal: float
    fallback_rate: float
    silence_rate: float

    @staticmethod
    def from_turns(turns: list[TurnRecord], fallbacks: int) -> Experience:
        affects = [t.user_affect for t in turns if t.user_affect is not None]
        v = [float(a["valence"]) for a in affects if "valence" in a]  # type: ignore[arg-type]
        a = [float(a["arousal"]) for a in affects if "arousal" in a]  # type: ignore[arg-type]
        n = max(1, len(turns))
        return Experience(
            mean_valence=float(np.mean(v)) if v else 0.0,
            mean_arousal=float(np.mean(a)) if a else 0.0,
            fallback_rate=fallbacks / n,
            silence_rate=sum(1 for t in turns if not t.user_text.strip()) / n,
        )

    @staticmethod
    def mean(xs: list[Experience]) -> Experience:
        """The average experience over sessions (all zero for none)."""
        if not xs:
            return Experience(0.0, 0.0, 0.0, 0.0)
        return Experience(
            float(np.mean([x.mean_valence for x in xs])),
            float(np.mean([x.mean_arousal for x in xs])),
            float(np.mean([x.fallback_rate for x in xs])),
            float(np.mean([x.silence_rate for x in xs])),
        )


@dataclass(frozen=True)
class Traits:
    """A simulated participant's stable traits, drawn once from their seed."""

    nars: float
    nars_subscale: tuple[float, ...]
    engagement: float

    @staticmethod
    def draw(persona: str, rng: np.random.Generator) -> Traits:
        return Traits(
            nars=NARS_TRAIT.get(persona, 0.0) + float(rng.normal(0.0, 0.4)),
            nars_subscale=tuple(float(x) for x in rng.normal(0.0, 0.25, size=8)),
            engagement=float(rng.normal(0.0, 0.3)),
        )


def answer_items(
    q: Questionnaire, latent: dict[str, float], rng: np.random.Generator
) -> dict[str, int]:
    """Raw answers to every item of `q` from a latent value per subscale (see module doc)."""
    mid = (q.minimum + q.maximum) / 2.0
    half = (q.maximum - q.minimum) / 2.0
    out: dict[str, int] = {}
    for item in q.items:
        z = latent.get(item.subscale, 0.0)
        scored = mid + 0.75 * half * z + float(rng.normal(0.0, ITEM_NOISE_SD * half))
        scored_int = int(np.clip(round(scored), q.minimum, q.maximum))
        out[item.id] = q.minimum + q.maximum - scored_int if item.reverse else scored_int
    return out


def latent_pre(q: Questionnaire, traits: Traits) -> dict[str, float]:
    """Latent values of a questionnaire given before the sessions (NARS: the trait)."""
    if q.id == "nars":
        return {
            s.id: traits.nars + traits.nars_subscale[n % len(traits.nars_subscale)]
            for n, s in enumerate(q.subscales)
        }
    return {s.id: traits.engagement for s in q.subscales}


def latent_post(q: Questionnaire, traits: Traits, x: Experience) -> dict[str, float]:
    """Latent values of a questionnaire given after the sessions (see module doc)."""
    v, a, f, s, e, n = (
        x.mean_valence,
        x.mean_arousal,
        x.fallback_rate,
        x.silence_rate,
        traits.engagement,
        traits.nars,
    )
    if q.id == "ues_sf":
        return {
            "ues_fa": 0.8 * a + 0.6 * v + e - 0.2 * n,
            "ues_pu": 0.8 * v - 1.5 * f - 1.0 * s + e - 0.2 * n,
            "ues_ae": 0.3 * v + e - 0.3 * n + 0.2,
            "ues_rw": 1.2 * v + 0.3 * a - 0.8 * f + e - 0.2 * n,
        }
    return {sub.id: v + e for sub in q.subscales}
