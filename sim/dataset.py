"""Labelled multimodal samples from the simulator's own generative code.

Each sample is one turn of one simulated individual: their inner affect (the
ground truth: the emotion nearest it on the circumplex, valence, arousal), what
they said (a bank line, sometimes in neutral words), the face, body and voice
frames they showed while saying it and the robot's own estimate ("pepper"),
produced by exactly the functions `SimRobot` uses (`sim.human`,
`sim.expression`). Fusion trains and is evaluated on these: face is strong on
valence, voice on arousal, body weak, text strong but sometimes neutral-worded,
pepper noisy, and each individual has a neutral baseline of their own, so
per-user normalisation and fusing modalities both pay off.

Emotions are balanced: each sample draws an emotion uniformly, then an affect
near that emotion's circumplex point whose nearest emotion is that one.
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from pepper_app.affect.base import TurnObservations
from pepper_app.affect.circumplex import CIRCUMPLEX
from pepper_app.core.affect_types import EMOTIONS, Affect
from pepper_app.core.errors import UsageError
from pepper_app.core.observations import BodyObservation, FaceObservation, VoiceObservation
from pepper_app.policy.vocabulary import TOPICS
from sim.expression import nearest_emotion
from sim.human import SimHuman
from sim.personas import PERSONAS
from sim.utterances import UtteranceBank

PEOPLE_PER_PERSONA = 6
FACE_FRAMES = 4
BODY_FRAMES = 3
VOICE_FRAME_S = 0.2
AFFECT_SD = 0.08
NEUTRAL_SD = 0.15
SAMPLE_GAP_S = 60.0


@dataclass(frozen=True)
class MultimodalSample:
    """One simulated turn: the person's true affect and what each modality observed.

    `emotion`, `valence` and `arousal` are the ground truth; `pepper` holds the
    robot's own estimates of the person's affect (noisy, as Pepper's are).
    """

    persona: str
    person_id: str
    emotion: str
    valence: float
    arousal: float
    text: str
    face: tuple[FaceObservation, ...]
    body: tuple[BodyObservation, ...]
    voice: tuple[VoiceObservation, ...]
    pepper: tuple[Affect, ...] = ()

    def observations(self) -> TurnObservations:
        """The sample as the EstimateAffect leaf would see the turn."""
        return TurnObservations(
            text=self.text,
            face=self.face,
            body=self.body,
            voice=self.voice,
            pepper=self.pepper,
            user_id=self.person_id,
        )


def _target_affect(emotion: str, rng: np.random.Generator) -> tuple[float, float]:
    """An affect near `emotion`'s circumplex point whose nearest emotion is `emotion`."""
    ev, ea = CIRCUMPLEX[emotion]
    for _ in range(100):
        if emotion == "neutral":
            v, a = rng.normal(0.0, NEUTRAL_SD, size=2)
        else:
            k = rng.uniform(0.7, 1.05)
            v, a = k * ev + rng.normal(0.0, AFFECT_SD), k * ea + rng.normal(0.0, AFFECT_SD)
        v, a = float(np.clip(v, -1.0, 1.0)), float(np.clip(a, -1.0, 1.0))
        if nearest_emotion(v, a) == emotion:
            return v, a
    return ev, ea


def generate_samples(
    n_per_persona: int,
    seed: int,
    personas: Sequence[str] | None = None,
    *,
    people_per_persona: int = PEOPLE_PER_PERSONA,
) -> list[MultimodalSample]:
    """Draw `n_per_persona` samples for each persona (all of them by default).

    They are spread over `people_per_persona` individuals each; the same arguments
    give the same samples. Person ids ("<persona>-s<seed>-<k>") differ between
    seeds because the people do: a held-out seed is a set of unseen individuals.

    Raises:
        UsageError: an unknown persona, `n_per_persona` < 0 or `people_per_persona` < 1.
    """
    names = list(PERSONAS) if personas is None else list(personas)
    unknown = [p for p in names if p not in PERSONAS]
    if unknown:
        raise UsageError(
            f"unknown persona(s) {', '.join(unknown)}: expected some of {', '.join(PERSONAS)}"
        )
    if n_per_persona < 0 or people_per_persona < 1:
        raise UsageError(
            f"need n_per_persona >= 0 and people_per_persona >= 1, got {n_per_persona} "
            f"and {people_per_persona}"
        )
    bank = UtteranceBank.load()
    samples: list[MultimodalSample] = []
    for name in names:
        seq = np.random.SeedSequence([seed, zlib.crc32(name.encode())])
        rng_seq, *people_seqs = seq.spawn(1 + people_per_persona)
        rng = np.random.default_rng(rng_seq)
        people = [
            SimHuman(f"{name}-s{seed}-{k}", PERSONAS[name], bank, np.random.default_rng(s))
            for k, s in enumerate(people_seqs)
        ]
        for i in range(n_per_persona):
            person = people[i % people_per_persona]
            t = SAMPLE_GAP_S * (i // people_per_persona)
            samples.append(_sample(person, t, rng))
    return samples


def _sample(person: SimHuman, t: float, rng: np.random.Generator) -> MultimodalSample:
    emotion = EMOTIONS[int(rng.integers(len(EMOTIONS)))]
    valence, arousal = _target_affect(emotion, rng)
    person.set_affect(valence, arousal, t)
    person.current_topic = TOPICS[int(rng.integers(len(TOPICS)))]
    reply = person.reply(t)
    person.set_affect(valence, arousal, t)
    distance = float(rng.uniform(0.8, 2.5))
    face = tuple(person.face(t + 0.2 * k, distance) for k in range(FACE_FRAMES))
    body = tuple(person.body(t + 0.2 * k) for k in range(BODY_FRAMES))
    frames = max(1, math.ceil(reply.duration_s / VOICE_FRAME_S))
    voice = tuple(
        person.voice(t + min((k + 1) * VOICE_FRAME_S, reply.duration_s), VOICE_FRAME_S)
        for k in range(frames)
    )
    return MultimodalSample(
        persona=person.persona.name,
        person_id=person.person_id,
        emotion=emotion,
        valence=valence,
        arousal=arousal,
        text=reply.text,
        face=face,
        body=body,
        voice=voice,
        pepper=(person.robot_estimate(t).affect,),
    )
