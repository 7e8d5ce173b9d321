"""Who the simulated visitors are: what they talk about and how they like to be talked to.

Preferences are in [-1, 1] (dislike .. like). `style_prefs` weigh the style
features `sim.appraisal` reads off each robot utterance, over
`pepper_app.policy.vocabulary.STYLES`; `topic_prefs` cover every topic in `TOPICS`.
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

from pepper_app.policy.vocabulary import STYLES, TOPICS


@dataclass(frozen=True)
class Persona:
    """One kind of visitor (module docstring for the fields' meaning and ranges).

    Raises:
        ValueError: on construction, when `topic_prefs` or `style_prefs` do not
            cover exactly `TOPICS` or `STYLES`.
    """

    name: str
    description: str
    topic_prefs: dict[str, float]
    style_prefs: dict[str, float]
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
        if set(self.style_prefs) != set(STYLES):
            raise ValueError(f"persona {self.name}: style_prefs must cover exactly {STYLES}")

    def topic_pref(self, topic: str | None) -> float:
        return 0.0 if topic is None else self.topic_prefs.get(topic, 0.0)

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
            style_prefs={
                "question": 0.8,
                "enthusiastic": 1.0,
                "brief": -0.4,
                "empathetic": 0.2,
                "informative": -0.3,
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
            style_prefs={
                "question": -0.3,
                "enthusiastic": -0.9,
                "brief": 0.9,
                "empathetic": 0.3,
                "informative": 0.2,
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
            style_prefs={
                "question": 0.1,
                "enthusiastic": -1.0,
                "brief": 0.3,
                "empathetic": -0.4,
                "informative": 1.0,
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
            style_prefs={
                "question": 0.5,
                "enthusiastic": 0.2,
                "brief": -0.5,
                "empathetic": 1.0,
                "informative": -0.2,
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
            style_prefs={
                "question": -0.6,
                "enthusiastic": -0.7,
                "brief": 0.7,
                "empathetic": 0.4,
                "informative": 0.3,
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
