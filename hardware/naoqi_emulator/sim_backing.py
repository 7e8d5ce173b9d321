"""Back the NAOqi emulator with the simulator's room and people.

A `sim.robot.SimRobot` runs on its own `VirtualClock`, advanced by a thread at
`speed` times real time. What the robot does over NAOqi (speech, listening, the
tablet) is forwarded to the sim; what the sim's person does comes back as NAOqi
would report it: ALPeoplePerception arrivals and departures, the person's words
through ALSpeechRecognition (which spots words of the backend's vocabulary)
and, while a client streams the microphone, spoken by espeak-ng in the persona's
voice (rate and pitch from the person's arousal),
face expressions as ALFaceCharacteristics ExpressionProperties, the robot's own
affect reading as ALMood's person state, voice emotion after each reply, and
SAM self-reports as a `PepperApp/SelfReport` event.
"""

from __future__ import annotations

import threading
import time
from dataclasses import replace
from typing import Any

import numpy as np

from hardware.errors import RobotError
from hardware.naoqi_emulator.emulator import NaoqiEmulator
from pepper_app.core.affect_types import EMOTIONS, Affect
from pepper_app.core.clock import VirtualClock
from pepper_app.core.events import (
    Heard,
    PersonArrived,
    PersonLeft,
    RobotAffect,
    SamRating,
)
from pepper_app.core.observations import FaceObservation
from pepper_app.speech.synth import voice_for

STEP_S = 0.02
FORM_DELAY_S = 1.0
"""How long the simulated person reads a tablet form before answering (sim seconds)."""


def expression_properties(face: FaceObservation) -> list[float]:
    """Geometric face features -> ALFaceCharacteristics' [neutral, happy, surprised, angry, sad].

    Each score is how far a feature moved from its neutral value toward the
    expression it signals (ranges of `pepper_app.core.observations`).
    """
    happy = np.clip(face.lip_corner / 0.12, 0.0, 1.0)
    sad = (
        np.clip(-face.lip_corner / 0.05, 0.0, 1.0) * 0.5
        + np.clip((0.28 - face.eye_open) / 0.05, 0.0, 1.0) * 0.5
    )
    surprised = (
        np.clip((face.mouth_open - 0.05) / 0.25, 0.0, 1.0) * 0.5
        + np.clip((face.brow_raise - 0.40) / 0.09, 0.0, 1.0) * 0.5
    )
    angry = np.clip((0.50 - face.brow_gap) / 0.10, 0.0, 1.0)
    neutral = max(0.0, 1.0 - float(happy + sad + surprised + angry))
    scores = np.array([neutral, happy, surprised, angry, sad], dtype=float)
    return [float(v) for v in scores / scores.sum()]


def voice_levels(affect: Affect) -> tuple[list[int], int]:
    """An affect reading -> ALVoiceEmotionAnalysis levels (calm, anger, joy, sorrow, laughter)."""
    p = dict(zip(EMOTIONS, affect.probs, strict=True))
    raw = [p["neutral"], p["anger"] + p["disgust"], p["joy"], p["sadness"] + p["fear"], 0.0]
    levels = [round(10 * v) for v in raw]
    excitement = round(5 * (affect.arousal + 1.0))
    return levels, max(0, min(10, excitement))


class SimBacking:
    """Runs one SimRobot and mirrors it into the emulator (see the module docstring)."""

    def __init__(self, persona: str = "enthusiast", seed: int = 0, speed: float = 1.0, **sim: Any):
        from sim.config import SimRobotConfig

        if speed <= 0:
            raise ValueError(f"speed must be positive, got {speed}")
        self.config = SimRobotConfig(persona=persona, seed=seed, **sim)
        self.config.validate()
        self.speed = speed
        self.clock = VirtualClock()
        self._sim: Any = None
        self._emulator: NaoqiEmulator | None = None
        self._ids: dict[str, int] = {}
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._last_affect: Affect | None = None
        self.heard: list[str] = []
        self.form_posts: list[tuple[str, int]] = []
        """(questionnaire, HTTP status) of every form the simulated person posted."""

    @property
    def sim(self) -> Any:
        return self._sim

    def attach(self, emulator: NaoqiEmulator) -> None:
        from sim.robot import SimRobot

        self._emulator = emulator
        if self._sim is None:
            config = replace(self.config, speech_words_per_s=emulator.words_per_s)
            self._sim = SimRobot(config, self.clock)
            self._sim.connect()
        if self._thread is None:
            self._stop.clear()
            self._thread = threading.Thread(target=self._run, name="emulator-sim", daemon=True)
            self._thread.start()

    def detach(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self._thread = None

    # -- robot -> sim --------------------------------------------------------

    def robot_speaks(self, text: str) -> None:
        self._call(lambda: self._sim.say(text))

    def robot_stopped(self) -> None:
        self._call(lambda: self._sim.stop())

    def robot_listens(self, listening: bool) -> None:
        self._call(lambda: self._sim.listen(None) if listening else self._sim.stop_listening())

    def robot_shows(self, url: str | None, page: str | None = None) -> None:
        """Show a page to the simulated person: a study form is answered, others shown.

        A fetched study form is answered over HTTP by the simulated person (after
        `FORM_DELAY_S` of reading, on its own thread); any other page goes to the sim.
        """
        from hardware.naoqi_emulator.tablet import page_data

        data = None if page is None else page_data(page)
        if url is not None and data is not None:
            threading.Thread(
                target=self._answer_form, args=(url, data), name="emulator-tablet", daemon=True
            ).start()
            return
        self._call(lambda: self._sim.show_tablet(url) if url else self._sim.hide_tablet())

    def _answer_form(self, url: str, data: dict[str, Any]) -> None:
        from hardware.naoqi_emulator.tablet import answer_page, post_answers

        if self._stop.wait(FORM_DELAY_S / self.speed) or self._sim is None:
            return
        snapshot = self._sim.world_snapshot()
        person = snapshot.people[0] if snapshot.people else None
        valence = person.valence if person else 0.0
        arousal = person.arousal if person else 0.0
        rng = np.random.default_rng([self.config.seed, len(self.form_posts)])
        answers = answer_page(data, valence, arousal, rng)
        status = post_answers(url, data, answers)
        self.form_posts.append((str(data.get("questionnaire", "")), status))

    def _call(self, action: Any) -> None:
        if self._sim is None:
            return
        try:
            action()
        except RobotError:
            return

    # -- sim -> emulator -----------------------------------------------------

    def _run(self) -> None:
        last = time.monotonic()
        while not self._stop.wait(STEP_S):
            now = time.monotonic()
            self.clock.sleep((now - last) * self.speed)
            last = now
            emulator = self._emulator
            if emulator is None or not emulator.running:
                self._sim.poll_events()
                continue
            for event in self._sim.poll_events():
                self._mirror(emulator, event)

    def _id(self, person_id: str) -> int:
        return self._ids.setdefault(person_id, len(self._ids) + 1)

    def _mirror(self, emulator: NaoqiEmulator, event: Any) -> None:
        if isinstance(event, PersonArrived):
            emulator.person_arrives(self._id(event.person_id), event.distance_m)
        elif isinstance(event, PersonLeft):
            emulator.person_leaves(self._id(event.person_id))
        elif isinstance(event, Heard):
            self.heard.append(event.text)
            voice = None
            if emulator.audio_clients():
                humans = self._sim.humans
                voice = voice_for(self.config.persona, humans[0].arousal if humans else 0.0)
            emulator.person_says(event.text, event.confidence, self._id(event.person_id), voice)
            if self._last_affect is not None:
                levels, excitement = voice_levels(self._last_affect)
                emulator.voice_emotion(levels, excitement)
        elif isinstance(event, FaceObservation):
            emulator.set_expression(self._id(event.person_id), expression_properties(event))
        elif isinstance(event, RobotAffect):
            self._last_affect = event.affect
            emulator.set_mood(self._id(event.person_id), event.affect.valence)
        elif isinstance(event, SamRating):
            emulator.raise_event(
                "PepperApp/SelfReport",
                [str(self._id(event.person_id)), event.valence, event.arousal],
            )
