"""Who the simulated visitors are: what they talk about and how they like to be talked to.

Preferences are in [-1, 1] (dislike .. like). `taste` holds the persona's mean
preference over each dimension of a reply in `sim.taste.DIMENSIONS` (length,
asking back, humour, formality, self-disclosure, sympathy, cheer, facts);
`topic_prefs` cover every topic in `TOPICS`. They are the typical member's: each
simulated individual draws their own taste around them (`draw_taste`, as
`sim.robot.SimRobot` does from its seed), hidden from the robot. The means are
guesses that follow each persona's description.
Baselines are the resting affect the person decays back to; `volatility` scales
how noisy their affect is. The face/voice baselines are the persona's typical
neutral face (`FACE_FEATURES` values) and voice (mean pitch, loudness in dBFS,
syllables per second); each simulated individual adds its own offset on top.
`expressivity` scales how far emotions move the face, `neutral_wording` is the
chance they put a feeling into neutral words, `reply_latency_s` how long they
take to start answering once the robot has finished.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pepper_app.policy.vocabulary import TOPICS
from sim.taste import DIMENSIONS, Taste


@dataclass(frozen=True)
class Persona:
    """One kind of visitor (module docstring for the fields' meaning and ranges).

    Raises:
        ValueError: on construction, when `topic_prefs` or `taste` do not
            cover exactly `TOPICS` or `sim.taste.DIMENSIONS`.
    """

    name: str
    description: str
    topic_prefs: dict[str, float]
    taste: dict[str, float]
    baseline_valence: float
    baseline_arousal: float
    volatility: float
    face_baseline: dict[str, float]
    voice_pitch_hz: float
    voice_energy_db: float
    voice_rate: float
    expressivity: float
    neutral_wording: float
    reply_latency_s: float

    def __post_init__(self) -> None:
        if set(self.topic_prefs) != set(TOPICS):
            raise ValueError(f"persona {self.name}: topic_prefs must cover exactly {TOPICS}")
        if set(self.taste) != set(DIMENSIONS):
            raise ValueError(f"persona {self.name}: taste must cover exactly {DIMENSIONS}")

    def topic_pref(self, topic: str | None) -> float:
        return 0.0 if topic is None else self.topic_prefs.get(topic, 0.0)

    def typical_taste(self) -> Taste:
        """The taste at this persona's means."""
        return Taste.of(self.taste, self.topic_prefs)

    def draw_taste(self, rng: np.random.Generator) -> Taste:
        """One individual's hidden taste around this persona's means (`Taste.draw`)."""
        return Taste.draw(self.taste, self.topic_prefs, rng)

    @property
    def favourite_topics(self) -> tuple[str, ...]:
        """Topics this persona likes, best first."""
        liked = [t for t in TOPICS if self.topic_prefs[t] > 0]
        return tuple(sorted(liked, key=lambda t: -self.topic_prefs[t]))


def _face(lip: float, mouth: float, brow: float, gap: float, eye: float) -> dict[str, float]:
    return {
        "lip_corner": lip,
        "mouth_open": mouth,
        "brow_raise": brow,
        "brow_gap": gap,
        "eye_open": eye,
    }


def _topics(**prefs: float) -> dict[str, float]:
    return {t: prefs.get(t, 0.0) for t in TOPICS}


PERSONAS: dict[str, Persona] = {
    p.name: p
    for p in (
        Persona(
            name="enthusiast",
            description="outgoing; loves enthusiasm and being asked questions",
            topic_prefs=_topics(
                music=0.9,
                travel=0.8,
                sports=0.7,
                movies=0.6,
                food=0.5,
                pets=0.4,
                family=0.3,
                books=0.0,
                weather=-0.3,
                work=-0.5,
            ),
            taste={
                "length": 0.3,
                "asking": 0.8,
                "humour": 0.6,
                "formality": -0.6,
                "disclosure": 0.5,
                "sympathy": 0.0,
                "cheer": 1.0,
                "facts": -0.3,
            },
            baseline_valence=0.35,
            baseline_arousal=0.35,
            volatility=0.8,
            face_baseline=_face(0.02, 0.07, 0.42, 0.50, 0.30),
            voice_pitch_hz=205.0,
            voice_energy_db=-18.0,
            voice_rate=5.2,
            expressivity=1.2,
            neutral_wording=0.1,
            reply_latency_s=0.5,
        ),
        Persona(
            name="introvert",
            description="quiet; prefers short, calm remarks and is put off by gushing",
            topic_prefs=_topics(
                books=0.9,
                pets=0.6,
                movies=0.4,
                food=0.3,
                weather=0.3,
                music=0.2,
                work=0.0,
                family=-0.2,
                travel=-0.2,
                sports=-0.6,
            ),
            taste={
                "length": -0.9,
                "asking": -0.4,
                "humour": 0.1,
                "formality": 0.3,
                "disclosure": -0.3,
                "sympathy": 0.3,
                "cheer": -0.8,
                "facts": 0.2,
            },
            baseline_valence=0.1,
            baseline_arousal=-0.35,
            volatility=0.4,
            face_baseline=_face(-0.01, 0.04, 0.39, 0.50, 0.26),
            voice_pitch_hz=125.0,
            voice_energy_db=-30.0,
            voice_rate=3.4,
            expressivity=0.6,
            neutral_wording=0.3,
            reply_latency_s=1.4,
        ),
        Persona(
            name="skeptic",
            description="wants facts; likes informative answers, dislikes gushing and fuss",
            topic_prefs=_topics(
                work=0.7,
                books=0.5,
                sports=0.3,
                movies=0.2,
                travel=0.1,
                weather=0.1,
                music=0.0,
                food=-0.2,
                family=-0.3,
                pets=-0.5,
            ),
            taste={
                "length": 0.4,
                "asking": -0.2,
                "humour": -0.4,
                "formality": 0.7,
                "disclosure": -0.7,
                "sympathy": -0.4,
                "cheer": -1.0,
                "facts": 1.0,
            },
            baseline_valence=-0.15,
            baseline_arousal=0.05,
            volatility=0.5,
            face_baseline=_face(-0.02, 0.05, 0.37, 0.46, 0.27),
            voice_pitch_hz=140.0,
            voice_energy_db=-22.0,
            voice_rate=4.4,
            expressivity=0.8,
            neutral_wording=0.35,
            reply_latency_s=0.9,
        ),
        Persona(
            name="empath",
            description="warm; wants to be listened to and answered with empathy",
            topic_prefs=_topics(
                family=0.9,
                pets=0.8,
                food=0.5,
                movies=0.4,
                books=0.3,
                music=0.3,
                travel=0.3,
                weather=0.0,
                sports=-0.3,
                work=-0.3,
            ),
            taste={
                "length": 0.4,
                "asking": 0.5,
                "humour": 0.2,
                "formality": 0.0,
                "disclosure": 0.7,
                "sympathy": 1.0,
                "cheer": 0.2,
                "facts": -0.2,
            },
            baseline_valence=0.2,
            baseline_arousal=0.0,
            volatility=0.7,
            face_baseline=_face(0.01, 0.05, 0.41, 0.52, 0.29),
            voice_pitch_hz=215.0,
            voice_energy_db=-24.0,
            voice_rate=4.0,
            expressivity=1.0,
            neutral_wording=0.15,
            reply_latency_s=0.8,
        ),
        Persona(
            name="grump",
            description="in a bad mood; brief and to the point helps, questions annoy",
            topic_prefs=_topics(
                sports=0.5,
                food=0.4,
                weather=-0.6,
                work=-0.7,
                music=-0.2,
                movies=0.2,
                travel=-0.3,
                family=-0.4,
                pets=0.1,
                books=0.0,
            ),
            taste={
                "length": -0.7,
                "asking": -0.6,
                "humour": -0.3,
                "formality": 0.2,
                "disclosure": -0.4,
                "sympathy": 0.4,
                "cheer": -0.7,
                "facts": 0.3,
            },
            baseline_valence=-0.4,
            baseline_arousal=0.25,
            volatility=0.6,
            face_baseline=_face(-0.03, 0.04, 0.36, 0.45, 0.26),
            voice_pitch_hz=115.0,
            voice_energy_db=-20.0,
            voice_rate=4.6,
            expressivity=0.9,
            neutral_wording=0.25,
            reply_latency_s=1.0,
        ),
    )
}
