"""The people in front of the emulated robot: scripted arrivals, speech, faces, moods.

`PeopleScript` is mixed into `NaoqiEmulator`; each method turns what a person does
into the ALMemory keys and events NAOqi's people perception raises, with NAOqi's
payload shapes (`hardware.naoqi.payloads` reads the same shapes back). Thread-safe:
every method takes the emulator's lock around the state it changes.

Like a real robot's, the people perception starts after the robot serves: for
`perception_startup_s` (divided by `speed`) after each start, people who arrive
or leave are kept but not reported (no JustArrived or JustLeft, an empty
visible list, no ALMood person); when it starts, everyone in view is reported
as arriving. NAOqi raises no event for the start itself, and neither does this.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol

from hardware.naoqi.payloads import EXPRESSION_PROPERTIES, VOICE_EMOTIONS
from hardware.naoqi_emulator.voice import Microphone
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


class _Host(Protocol):
    _lock: threading.RLock
    _session: Any
    _perceiving: bool
    _perception_generation: int
    _perception_timer: threading.Timer | None
    perception_startup_s: float
    people: dict[int, EmulatedPerson]
    voice_subscribers: set[str]
    words_per_s: float
    speed: float
    microphone: Microphone

    def audio_clients(self) -> bool: ...

    def insert_data(self, key: str, value: Any) -> None: ...

    def raise_event(self, key: str, value: Any) -> None: ...

    def asr_running(self) -> bool: ...

    def recognise(self, text: str) -> list[Any] | None: ...

    def visible_people(self) -> list[int]: ...

    def _report_arrival(self, person: EmulatedPerson) -> None: ...

    def _perception_started(self, generation: int) -> None: ...


class PeopleScript:
    """What the people do, as ALMemory sees it (mixed into `NaoqiEmulator`)."""

    _perception_timer: threading.Timer | None

    @property
    def perceiving(self: _Host) -> bool:
        """Whether the people perception reports (see the module docstring)."""
        with self._lock:
            return self._perceiving

    def perception_stopped(self: _Host) -> int:
        """The perception stops (the robot is killed or starting): reports nothing.

        Returns the new perception generation, for `_start_perception`.
        """
        with self._lock:
            self._perceiving = False
            self._perception_generation += 1
            timer, self._perception_timer = self._perception_timer, None
            generation = self._perception_generation
        if timer is not None:
            timer.cancel()
        return generation

    def _start_perception(self: _Host, generation: int) -> None:
        """Start the perception `perception_startup_s / speed` from now (at once for 0)."""
        delay = self.perception_startup_s / self.speed
        if delay <= 0:
            self._perception_started(generation)
            return
        timer = threading.Timer(delay, self._perception_started, args=(generation,))
        timer.daemon = True
        with self._lock:
            if generation != self._perception_generation:
                return
            self._perception_timer = timer
        timer.start()

    def _perception_started(self: _Host, generation: int) -> None:
        """Report from now on, starting with everyone already in view."""
        with self._lock:
            if generation != self._perception_generation or self._session is None:
                return
            self._perceiving = True
            self._perception_timer = None
            people = [self.people[p] for p in sorted(self.people)]
        for person in people:
            self._report_arrival(person)

    def person_arrives(self: _Host, person_id: int, distance: float = 1.0) -> None:
        person = EmulatedPerson(person_id, distance)
        with self._lock:
            self.people[person_id] = person
            perceiving = self._perceiving
        if perceiving:
            self._report_arrival(person)

    def _report_arrival(self: _Host, person: EmulatedPerson) -> None:
        base = f"PeoplePerception/Person/{person.person_id}"
        self.insert_data(f"{base}/Distance", float(person.distance))
        self.insert_data(f"{base}/ExpressionProperties", list(person.expression))
        self.insert_data("PeoplePerception/PeopleList", self.visible_people())
        self.raise_event("PeoplePerception/JustArrived", person.person_id)

    def person_leaves(self: _Host, person_id: int) -> None:
        with self._lock:
            self.people.pop(person_id, None)
            perceiving = self._perceiving
        if perceiving:
            self.insert_data("PeoplePerception/PeopleList", self.visible_people())
            self.raise_event("PeoplePerception/JustLeft", person_id)

    def person_says(
        self: _Host,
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
        seconds = max(1, len(text.split())) / self.words_per_s
        if self.audio_clients():
            seconds = self.microphone.say(text, voice or Voice()) or seconds
        with self._lock:
            person = self.people.get(person_id) if person_id is not None else None
            if person is None and self.people:
                person = next(iter(self.people.values()))
            if person is not None:
                person.speaking_until = time.monotonic() + seconds / self.speed
        self.raise_event("SpeechDetected", 1)
        result = self.recognise(text) if self.asr_running() else None
        if result is not None:
            result[1] = float(confidence) * result[1]
            self.raise_event("WordRecognized", result)
        self.raise_event("SpeechDetected", 0)
        return result is not None

    def set_expression(self: _Host, person_id: int, expression: Sequence[float]) -> None:
        """ExpressionProperties [neutral, happy, surprised, angry, sad] of one person."""
        values = [float(v) for v in expression]
        if len(values) != len(EXPRESSION_PROPERTIES):
            raise ValueError(
                f"expression needs {len(EXPRESSION_PROPERTIES)} values {EXPRESSION_PROPERTIES}"
            )
        with self._lock:
            if person_id in self.people:
                self.people[person_id].expression = tuple(values)
        self.insert_data(f"PeoplePerception/Person/{person_id}/ExpressionProperties", values)

    def set_mood(self: _Host, person_id: int, valence: float, attention: float = 0.5) -> None:
        with self._lock:
            if person_id in self.people:
                self.people[person_id].valence = valence
                self.people[person_id].attention = attention

    def voice_emotion(self: _Host, levels: Sequence[int], excitement: int = 0) -> None:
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
        with self._lock:
            listening = bool(self.voice_subscribers)
        if listening:
            payload = [matched, values, int(excitement)]
            self.raise_event("ALVoiceEmotionAnalysis/EmotionRecognized", payload)

    def visible_people(self: _Host) -> list[int]:
        """Who the people perception reports (nobody while it is not running)."""
        with self._lock:
            return sorted(self.people) if self._perceiving else []

    def person_state(self: _Host) -> dict[str, Any]:
        """ALMood.currentPersonState() for the perceived person nearest the robot."""
        with self._lock:
            seen = self.people.values() if self._perceiving else ()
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
