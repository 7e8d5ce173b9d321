"""The people in front of the emulated robot: scripted arrivals, speech, faces, moods.

`People` is a component of `NaoqiEmulator`, constructed with its `EmulatorCore`;
each method turns what a person does into the ALMemory keys and events NAOqi's
people perception raises, with NAOqi's payload shapes (`hardware.naoqi.payloads`
reads the same shapes back), and what ALSpeechRecognition makes of their words
(`recognise`). Thread-safe: every method takes the core's lock (`core.lock`)
around the state it reads or changes.

Like a real robot's, the people perception starts after the robot serves: for
`perception_startup_s` (divided by `speed`) after each start, people who arrive
or leave are kept but not reported (no JustArrived or JustLeft, an empty
visible list, no ALMood person); when it starts, everyone in view is reported
as arriving. NAOqi raises no event for the start itself, and neither does this.
"""

from __future__ import annotations

import re
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from hardware.naoqi.payloads import EXPRESSION_PROPERTIES, VOICE_EMOTIONS
from hardware.naoqi_emulator.core import EmulatorCore
from pepper_app.speech.synth import Voice


@dataclass
class EmulatedPerson:
    """One person the emulated robot perceives, with what its ALMemory keys report."""

    person_id: int
    distance: float
    expression: tuple[float, ...] = (1.0, 0.0, 0.0, 0.0, 0.0)
    valence: float | None = None
    attention: float = 0.5
    speaking_until: float = 0.0


class People:
    """What the people in front of the robot do, as ALMemory sees it.

    A component of `NaoqiEmulator`, constructed with its `EmulatorCore`; it shares
    the core's lock (`core.lock`) for its own state (`present`, whether and since
    which start the perception reports), which the services read through the core.
    """

    def __init__(self, core: EmulatorCore) -> None:
        self.core = core
        self.present: dict[int, EmulatedPerson] = {}
        """Everyone in front of the robot, by person id (reported or not)."""
        self._perceiving = True
        self._generation = 0
        self._timer: threading.Timer | None = None

    @property
    def perceiving(self) -> bool:
        """Whether the people perception reports (see the module docstring)."""
        with self.core.lock:
            return self._perceiving

    def perception_stopped(self) -> int:
        """The perception stops (the robot is killed or starting): reports nothing.

        Returns the new perception generation, for `start_perception`.
        """
        with self.core.lock:
            self._perceiving = False
            self._generation += 1
            timer, self._timer = self._timer, None
            generation = self._generation
        if timer is not None:
            timer.cancel()
        return generation

    def start_perception(self, generation: int, delay_s: float) -> None:
        """Start the perception of `generation` `delay_s` (wall seconds) from now (0: now)."""
        if delay_s <= 0:
            self._perception_started(generation)
            return
        timer = threading.Timer(delay_s, self._perception_started, args=(generation,))
        timer.daemon = True
        with self.core.lock:
            if generation != self._generation:
                return
            self._timer = timer
        timer.start()

    def start_now(self) -> None:
        """End the start-up at once: the perception reports from now, everyone in view arriving.

        A no-op while it reports already or while the robot is not serving.
        """
        with self.core.lock:
            if self._perceiving:
                return
            generation, timer, self._timer = self._generation, self._timer, None
        if timer is not None:
            timer.cancel()
        self._perception_started(generation)

    def _perception_started(self, generation: int) -> None:
        """Report from now on, starting with everyone already in view."""
        with self.core.lock:
            if generation != self._generation or not self.core.running:
                return
            self._perceiving = True
            self._timer = None
            people = [self.present[p] for p in sorted(self.present)]
        for person in people:
            self._report_arrival(person)

    def person_arrives(self, person_id: int, distance: float = 1.0) -> None:
        person = EmulatedPerson(person_id, distance)
        with self.core.lock:
            self.present[person_id] = person
            perceiving = self._perceiving
        if perceiving:
            self._report_arrival(person)

    def _report_arrival(self, person: EmulatedPerson) -> None:
        base = f"PeoplePerception/Person/{person.person_id}"
        self.core.insert_data(f"{base}/Distance", float(person.distance))
        self.core.insert_data(f"{base}/ExpressionProperties", list(person.expression))
        self.core.insert_data("PeoplePerception/PeopleList", self.visible_people())
        self.core.raise_event("PeoplePerception/JustArrived", person.person_id)

    def person_leaves(self, person_id: int) -> None:
        with self.core.lock:
            self.present.pop(person_id, None)
            perceiving = self._perceiving
        if perceiving:
            self.core.insert_data("PeoplePerception/PeopleList", self.visible_people())
            self.core.raise_event("PeoplePerception/JustLeft", person_id)

    def person_says(
        self,
        text: str,
        confidence: float = 0.8,
        person_id: int | None = None,
        voice: Voice | None = None,
    ) -> bool:
        """A person speaks: SpeechDetected, then WordRecognized if the ASR catches it.

        While a client streams the microphone, the words are also spoken into it in
        `voice` (espeak-ng; a tone where it is missing), after any utterance still
        playing.

        Returns whether a WordRecognized event was raised.
        """
        seconds = max(1, len(text.split())) / self.core.words_per_s
        if self.core.audio_clients():
            seconds = self.core.microphone.say(text, voice or Voice()) or seconds
        with self.core.lock:
            person = self.present.get(person_id) if person_id is not None else None
            if person is None and self.present:
                person = next(iter(self.present.values()))
            if person is not None:
                person.speaking_until = time.monotonic() + seconds / self.core.speed
        self.core.raise_event("SpeechDetected", 1)
        result = self.recognise(text) if self.core.asr_running() else None
        if result is not None:
            result[1] = float(confidence) * result[1]
            self.core.raise_event("WordRecognized", result)
        self.core.raise_event("SpeechDetected", 0)
        return result is not None

    def set_expression(self, person_id: int, expression: Sequence[float]) -> None:
        """ExpressionProperties [neutral, happy, surprised, angry, sad] of one person."""
        values = [float(v) for v in expression]
        if len(values) != len(EXPRESSION_PROPERTIES):
            raise ValueError(
                f"expression needs {len(EXPRESSION_PROPERTIES)} values {EXPRESSION_PROPERTIES}"
            )
        with self.core.lock:
            if person_id in self.present:
                self.present[person_id].expression = tuple(values)
        self.core.insert_data(f"PeoplePerception/Person/{person_id}/ExpressionProperties", values)

    def set_mood(self, person_id: int, valence: float, attention: float = 0.5) -> None:
        with self.core.lock:
            if person_id in self.present:
                self.present[person_id].valence = valence
                self.present[person_id].attention = attention

    def voice_emotion(self, levels: Sequence[int], excitement: int = 0) -> None:
        """Raise ALVoiceEmotionAnalysis/EmotionRecognized (levels 0..10, NAOqi >= 2.5).

        Payload: [[matched index (0 unknown, 1 calm, 2 anger, 3 joy, 4 sorrow),
        matched level], [calm, anger, joy, sorrow, laughter], excitement].
        """
        values = [int(v) for v in levels]
        if len(values) != len(VOICE_EMOTIONS) or not all(0 <= v <= 10 for v in values):
            raise ValueError(
                f"levels need {len(VOICE_EMOTIONS)} integers in 0..10 {VOICE_EMOTIONS}"
            )
        best = max(range(4), key=values.__getitem__)
        matched = [best + 1, values[best]] if values[best] > 0 else [0, 0]
        with self.core.lock:
            listening = bool(self.core.voice_subscribers)
        if listening:
            payload = [matched, values, int(excitement)]
            self.core.raise_event("ALVoiceEmotionAnalysis/EmotionRecognized", payload)

    def visible_people(self) -> list[int]:
        """Who the people perception reports (nobody while it is not running)."""
        with self.core.lock:
            return sorted(self.present) if self._perceiving else []

    def person_state(self) -> dict[str, Any]:
        """ALMood.currentPersonState() for the perceived person nearest the robot."""
        with self.core.lock:
            seen = self.present.values() if self._perceiving else ()
            person = min(seen, key=lambda p: p.distance, default=None)
        if person is None:
            zero = {"value": 0.0, "confidence": 0.0}
            return {"valence": zero, "attention": zero, "expressions": {}}
        neutral, happy, surprised, angry, sad = person.expression
        valence = person.valence
        if valence is None:
            valence = max(-1.0, min(1.0, happy - angry - sad))
        confidence = 0.8

        def v(x: float) -> dict[str, float]:
            return {"value": float(x), "confidence": confidence}

        return {
            "personId": person.person_id,
            "valence": v(valence),
            "attention": v(person.attention),
            "bodyLanguageState": {"ease": {"level": 0.5, "confidence": confidence}},
            "smile": v(happy),
            "expressions": {
                "calm": v(neutral),
                "anger": v(angry),
                "joy": v(happy),
                "sorrow": v(sad),
                "laughter": v(0.0),
                "excitement": v(surprised),
                "surprise": v(surprised),
            },
        }

    def recognise(self, text: str) -> list[Any] | None:
        """What ALSpeechRecognition would report for `text` with the current vocabulary."""
        with self.core.lock:
            vocabulary, spotting = list(self.core.asr_vocabulary), self.core.asr_word_spotting
        lowered = " ".join(re.findall(r"[a-z0-9']+", text.lower()))
        if not spotting:
            return [p, 1.0] if (p := _exact(vocabulary, lowered)) else None
        hits = [p for p in vocabulary if re.search(rf"\b{re.escape(p.lower())}\b", lowered)]
        if hits:
            return [f"<...> {max(hits, key=len)} <...>", 1.0]
        # Nothing spotted: like a real engine (and SimRobot), report the closest guess
        # at half confidence, here yes/no by the speaker's mood.
        choices = {p.lower(): p for p in vocabulary}
        if "yes" not in choices or "no" not in choices:
            return None
        with self.core.lock:
            moods = [p.valence for p in self.present.values() if p.valence is not None]
        return [f"<...> {choices['yes' if not moods or moods[0] >= 0 else 'no']} <...>", 0.5]


def _exact(vocabulary: Sequence[str], lowered: str) -> str | None:
    for phrase in vocabulary:
        if phrase.lower() == lowered:
            return phrase
    return None
