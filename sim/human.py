"""A simulated person's mind: affect that reacts to the robot, and what they say.

Affect dynamics, per robot utterance heard to the end:
    V, A  <- baseline + (V, A - baseline) * exp(-dt / DECAY_TAU_S)   (decay to rest)
    V, A  <- V, A + appraise(utterance) + N(0, NOISE_SD * volatility)
clipped to [-1, 1]. Between utterances the same decay applies whenever the
person is observed (`settle`).

The appraisal weighs the person's own hidden taste (`sim.taste.Taste`; the
persona's typical one unless an individual's is given). The taste shows only in
how they react: their affect (so their face, voice, body and SAM ratings), the
emotion of what they say next and the topics they move to.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pepper_app.core.events import RobotAffect, SamRating
from pepper_app.core.observations import BodyObservation, FaceObservation, VoiceObservation
from pepper_app.policy.vocabulary import TOPICS
from sim import expression
from sim.appraisal import Relate, UtteranceFeatures, appraise_features, features
from sim.personas import Persona
from sim.taste import Taste
from sim.utterances import UtteranceBank

DECAY_TAU_S = 45.0
NOISE_SD = 0.06
RECENT_LINES = 12
SYLLABLES_PER_WORD = 1.4
TOPIC_CHANGES: tuple[str, ...] = (
    "I'd rather talk about {topic}.",
    "Honestly, {topic} interests me more.",
    "Can we talk about {topic} instead?",
    "Let me tell you about {topic}.",
)


def _clip1(x: float) -> float:
    return max(-1.0, min(1.0, x))


@dataclass(frozen=True)
class Reply:
    """What a simulated person says: the line, its topic and emotion, how long it takes."""

    text: str
    topic: str
    emotion: str
    duration_s: float
    changed_topic: bool = False


class SimHuman:
    """A person of one persona with a personal face/voice, taste and inner affect.

    `taste` is their hidden taste in replies (default: the persona's typical
    member's, `Persona.typical_taste`). `relate` (e.g.
    `sim.appraisal.lexical_relate`) lets them notice whether the robot took up what
    they said; without it the relevance term is absent.
    """

    def __init__(
        self,
        person_id: str,
        persona: Persona,
        bank: UtteranceBank,
        rng: np.random.Generator,
        t: float = 0.0,
        relate: Relate | None = None,
        taste: Taste | None = None,
    ) -> None:
        self.person_id = person_id
        self.persona = persona
        self.taste = persona.typical_taste() if taste is None else taste
        self.bank = bank
        self.rng = rng
        self.physiognomy = expression.Physiognomy.sample(persona, rng)
        self.valence = persona.baseline_valence
        self.arousal = persona.baseline_arousal
        self.current_topic: str | None = None
        self.last_heard: str | None = None
        self.last_said: str | None = None
        self.relate = relate
        self.replies = 0
        self._t = t
        self._recent: list[str] = []

    @property
    def emotion(self) -> str:
        """The emotion nearest the inner affect on the circumplex."""
        return expression.nearest_emotion(self.valence, self.arousal)

    def set_affect(self, valence: float, arousal: float, t: float | None = None) -> None:
        self.valence, self.arousal = _clip1(valence), _clip1(arousal)
        if t is not None:
            self._t = t

    def settle(self, t: float) -> None:
        """Decay toward the baseline up to time `t`."""
        dt = t - self._t
        if dt <= 0:
            return
        k = math.exp(-dt / DECAY_TAU_S)
        p = self.persona
        self.valence = p.baseline_valence + (self.valence - p.baseline_valence) * k
        self.arousal = p.baseline_arousal + (self.arousal - p.baseline_arousal) * k
        self._t = t

    def reads(self, utterance: str) -> UtteranceFeatures:
        """What this person, as they are now, reads off `utterance` (nothing changes).

        The context is theirs: the conversation's topic as they hear it, the
        robot's previous line, their own last line and their current emotion.
        """
        return features(
            utterance,
            self.current_topic,
            self.last_heard,
            said=self.last_said,
            emotion=self.emotion,
            relate=self.relate,
        )

    def judge(self, utterance: str) -> tuple[float, float]:
        """The (dV, dA) `utterance` would cause now, before noise; changes nothing.

        `hear` adds exactly this (then noise) after settling to its time, so a
        caller that settles first can score responses the person did not hear
        by the appraisal the person applies.
        """
        return appraise_features(self.reads(utterance), self.taste)

    def hear(self, utterance: str, t: float) -> tuple[float, float]:
        """Appraise one completed robot utterance; returns the (dV, dA) it caused."""
        self.settle(t)
        f = self.reads(utterance)
        dv, da = appraise_features(f, self.taste)
        sd = NOISE_SD * self.persona.volatility
        dv += float(self.rng.normal(0.0, sd))
        da += float(self.rng.normal(0.0, sd))
        before = (self.valence, self.arousal)
        self.set_affect(self.valence + dv, self.arousal + da)
        self.current_topic = f.topic_for(self.taste)
        self.last_heard = utterance
        return self.valence - before[0], self.arousal - before[1]

    def _reply_topic(self) -> str:
        """Stay on the current topic as far as it interests them, else move to a liked one."""
        current = self.current_topic
        if current is not None:
            interest = self.taste.topic_pref(current)
            if interest >= 0 or self.rng.random() > -interest:
                return current
        prefs = np.array([self.taste.topics[t] for t in TOPICS])
        weights = np.exp(3.0 * prefs)
        return TOPICS[int(self.rng.choice(len(TOPICS), p=weights / weights.sum()))]

    def reply(self, t: float) -> Reply:
        """What they say now: a bank line on the topic they want, in their emotion.

        Sometimes the line is in neutral words (as often as the persona hides
        feelings). Moving off the current topic, they say so first.
        """
        self.settle(t)
        previous = self.current_topic
        topic = self._reply_topic()
        emotion = self.emotion
        if self.rng.random() < self.persona.neutral_wording:
            emotion = "neutral"
        line = self.bank.choose(topic, emotion, self.rng, avoid=self._recent)
        self._recent = [*self._recent, line.text][-RECENT_LINES:]
        self.current_topic = topic
        self.replies += 1
        changed = previous is not None and topic != previous
        text = line.text
        if changed:
            change = TOPIC_CHANGES[int(self.rng.integers(len(TOPIC_CHANGES)))]
            text = f"{change.format(topic=topic)} {text}"
        words = max(1, len(text.split()))
        rate = max(2.0, self.physiognomy.rate + 1.1 * self.arousal)
        duration = SYLLABLES_PER_WORD * words / rate
        self.last_said = text
        return Reply(text, topic, line.emotion, duration, changed)

    def face(self, t: float, distance_m: float) -> FaceObservation:
        self.settle(t)
        return expression.face(
            t, self.person_id, self.physiognomy, self.valence, self.arousal, self.rng, distance_m
        )

    def body(self, t: float) -> BodyObservation:
        self.settle(t)
        return expression.body(
            t, self.person_id, self.physiognomy, self.valence, self.arousal, self.rng
        )

    def voice(self, t: float, duration_s: float) -> VoiceObservation:
        self.settle(t)
        return expression.voice(
            t, self.person_id, self.physiognomy, self.valence, self.arousal, duration_s, self.rng
        )

    def robot_estimate(self, t: float) -> RobotAffect:
        """What the robot's own affect analysis reads off this person now."""
        self.settle(t)
        affect = expression.robot_estimate(self.valence, self.arousal, self.rng)
        return RobotAffect(t, self.person_id, affect)

    def self_report(self, t: float) -> SamRating:
        self.settle(t)
        return SamRating(
            t,
            self.person_id,
            expression.sam(self.valence, self.rng),
            expression.sam(self.arousal, self.rng),
        )
