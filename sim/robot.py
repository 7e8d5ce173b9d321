"""`SimRobot`: the `hardware.Robot` interface on top of the simulated room.

Time comes from the shared `Clock`: every `clock.sleep` hands the elapsed time to
`_advance`, which steps the physics at `physics_hz` and fires whatever was due
(speech ending, a person's reply, observations, perception changes) in time order.
Events carry the sim time they happened at. While the person is perceived the
robot sees their body at `observation_hz` (their face too while they face it)
and computes its own coarse affect estimate (`RobotAffect`, like ALMood) once a
second.

A turn: `say(text)` speaks for word_count / speech_words_per_s seconds, then emits
`SpeechDone`; the person appraises the completed utterance and, a persona-specific
latency later, answers if the robot is listening (`listen()` may also come later:
the answer waits until the robot next speaks). Their voice is observed while they
speak and `Heard` arrives when they finish. `stop()` cuts speech short
(`SpeechDone(interrupted=True)`, not appraised). Events produced while
disconnected are lost, as on a real robot; `poll_events` itself works without a
connection so the runtime can still drain the `ConnectionChanged` of a lost link.
"""

from __future__ import annotations

import functools
import heapq
import itertools
import math
import threading
from collections.abc import Callable, Sequence

import numpy as np

from hardware.capabilities import Capabilities
from hardware.robot import (
    GESTURES,
    LED_GROUPS,
    BodyLanguage,
    Robot,
    RobotConfig,
    requires_connection,
)
from hardware.world_snapshot import WorldSnapshot
from pepper_app.core.clock import Clock
from pepper_app.core.events import (
    ConnectionChanged,
    Heard,
    PersonArrived,
    PersonLeft,
    RobotEvent,
    SpeechDone,
)
from sim.appraisal import lexical_relate
from sim.config import SimRobotConfig
from sim.human import Reply, SimHuman
from sim.personas import PERSONAS
from sim.utterances import UtteranceBank
from sim.world import Phase, World

PERCEPTION_HZ = 10.0
ROBOT_AFFECT_HZ = 1.0
LEAVE_DELAY_S = 1.0
LEAVE_FALLBACK_S = 8.0
SAM_DELAY_S = 2.5


class SimRobot(Robot):
    """A simulated Pepper in a room that one simulated person visits."""

    backend = "sim"

    def __init__(self, config: RobotConfig, clock: Clock) -> None:
        if not isinstance(config, SimRobotConfig):
            raise TypeError(f"SimRobot needs a SimRobotConfig, got {type(config).__name__}")
        config.validate()
        super().__init__(config, clock)
        self.sim_config: SimRobotConfig = config
        self._lock = threading.RLock()
        self._connected = False
        self._events: list[RobotEvent] = []
        self._timers: list[tuple[float, int, Callable[[float], None]]] = []
        self._seq = itertools.count()
        self._t0 = clock.now()
        self.world = World(config.physics_hz, self._t0)
        self._acc = 0.0
        seeds = np.random.SeedSequence(config.seed).spawn(3)
        self._rng = np.random.default_rng(seeds[0])
        pid = config.effective_person_id
        persona = PERSONAS[config.persona]
        taste = persona.typical_taste()
        if config.taste != "typical":
            taste = persona.draw_taste(np.random.default_rng(seeds[2]))
        if config.taste == "opposite":
            taste = taste.opposite()
        self._human = SimHuman(
            pid,
            persona,
            UtteranceBank.load(),
            np.random.default_rng(seeds[1]),
            relate=lexical_relate if config.notice_sense else None,
            taste=taste,
        )
        self.world.add_visitor(pid)
        self._perceived = False
        self._speech: tuple[int, str] | None = None
        self._listening = False
        self.vocabulary: tuple[str, ...] | None = None
        self._reply_due: float | None = None
        self._reply_token = 0
        self._leaving_after_next_speech = False
        self._sam_token = 0
        self.tablet_url: str | None = None
        self.leds: dict[str, tuple[float, float, float]] = {}
        self.posture = "Stand"
        self.gestures: list[str] = []
        self._at(self._t0 + config.arrive_after_s, lambda t: self.world.enter(pid))
        if config.leave_after_s is not None:
            self._at(self._t0 + config.leave_after_s, self._leave)
        if config.disconnect_after_s is not None:
            self._at(self._t0 + config.disconnect_after_s, self._lose_link)
        self._every(1.0 / PERCEPTION_HZ, self._perceive)
        self._every(1.0 / config.observation_hz, self._observe)
        self._every(1.0 / ROBOT_AFFECT_HZ, self._estimate)
        clock.on_advance(self._advance)

    # -- sim-only views -------------------------------------------------------

    @property
    def humans(self) -> list[SimHuman]:
        return [self._human]

    @property
    def sim_time(self) -> float:
        return self.world.t

    # -- Robot interface ------------------------------------------------------

    @property
    def capabilities(self) -> Capabilities:
        return Capabilities(
            free_speech=True,
            tablet=True,
            face_observations=True,
            body_observations=True,
            voice_observations=True,
            robot_affect=True,
        )

    @property
    def is_connected(self) -> bool:
        return self._connected

    def connect(self, timeout_s: float = 5.0) -> None:
        with self._lock:
            self._link_up(self.clock.now(), "connect()")

    def _link_up(self, t: float, reason: str) -> None:
        if self._connected:
            return
        self._connected = True
        self._emit(ConnectionChanged(t, True, reason))
        if self._perceived:
            pid = self._human.person_id
            self._emit(PersonArrived(t, pid, self.world.distance(pid)))

    def disconnect(self) -> None:
        with self._lock:
            if not self._connected:
                return
            if self._speech is not None:
                self.stop()
            self._listening = False
            self._emit(ConnectionChanged(self.clock.now(), False, "disconnect()"))
            self._connected = False

    @requires_connection
    def say(
        self, text: str, *, animated: bool = True, body_language: BodyLanguage = "contextual"
    ) -> None:
        with self._lock:
            if self._speech is not None:
                self.stop()
            self._cancel_reply()
            token = next(self._seq)
            self._speech = (token, text)
            words = max(1, len(text.split()))
            duration = max(0.3, words / self.sim_config.speech_words_per_s)
            self._at(self.clock.now() + duration, lambda t: self._speech_end(token, t))

    def is_speaking(self) -> bool:
        return self._speech is not None

    @requires_connection
    def stop(self) -> None:
        with self._lock:
            if self._speech is None:
                return
            _, text = self._speech
            self._speech = None
            self._emit(SpeechDone(self.clock.now(), text, interrupted=True))

    @requires_connection
    def set_leds(
        self, group: str, rgb: tuple[float, float, float], duration_s: float = 0.3
    ) -> None:
        if group not in LED_GROUPS:
            raise ValueError(f"unknown LED group {group!r}: expected one of {LED_GROUPS}")
        if not all(0.0 <= c <= 1.0 for c in rgb):
            raise ValueError(f"LED colour {rgb!r}: expected three values in [0, 1]")
        self.leds[group] = rgb

    @requires_connection
    def go_to_posture(self, name: str, speed: float = 0.5) -> None:
        self.posture = name

    @requires_connection
    def gesture(self, name: str) -> None:
        if name not in GESTURES:
            raise ValueError(f"unknown gesture {name!r}: expected one of {GESTURES}")
        self.gestures.append(name)

    @requires_connection
    def show_tablet(self, url: str) -> None:
        with self._lock:
            self.tablet_url = url
            self._sam_token += 1
            if "sam" in url.lower():
                token = self._sam_token
                delay = SAM_DELAY_S + self._human.persona.reply_latency_s
                self._at(self.clock.now() + delay, lambda t: self._self_report(token, t))

    @requires_connection
    def hide_tablet(self) -> None:
        with self._lock:
            self.tablet_url = None
            self._sam_token += 1

    @requires_connection
    def listen(self, vocabulary: Sequence[str] | None = None) -> None:
        with self._lock:
            self._listening = True
            self.vocabulary = tuple(vocabulary) if vocabulary else None
            if self._reply_due is not None:
                start = max(self._reply_due, self.clock.now() + 0.2)
                self._schedule_reply(start)

    @requires_connection
    def stop_listening(self) -> None:
        self._listening = False

    def poll_events(self) -> list[RobotEvent]:
        with self._lock:
            events, self._events = self._events, []
            return events

    def world_snapshot(self) -> WorldSnapshot:
        h = self._human
        return self.world.snapshot(self.world.t, {h.person_id: (h.valence, h.arousal)})

    # -- simulation -----------------------------------------------------------

    def _emit(self, event: RobotEvent) -> None:
        if self._connected:
            self._events.append(event)

    def _at(self, t: float, callback: Callable[[float], None]) -> None:
        heapq.heappush(self._timers, (t, next(self._seq), callback))

    def _every(self, period: float, callback: Callable[[float], None]) -> None:
        def tick(t: float) -> None:
            callback(t)
            self._at(t + period, tick)

        self._at(self._t0 + period, tick)

    def _advance(self, elapsed: float) -> None:
        """Clock listener: step the physics in fixed steps and fire due timers."""
        with self._lock:
            self._acc += elapsed
            dt = self.world.dt
            timers = self._timers
            while self._acc >= dt - 1e-9:
                self._acc -= dt
                self.world.step()
                now = self.world.t
                while timers and timers[0][0] <= now + 1e-9:
                    t, _, callback = heapq.heappop(timers)
                    callback(t)

    def _present(self) -> bool:
        v = self.world.visitors[self._human.person_id]
        return self._perceived and v.phase in (Phase.ENTERING, Phase.STAYING)

    def _perceive(self, t: float) -> None:
        pid = self._human.person_id
        now = self.world.perceives(pid)
        if now and not self._perceived:
            self._emit(PersonArrived(t, pid, self.world.distance(pid)))
        elif self._perceived and not now:
            self._emit(PersonLeft(t, pid))
        self._perceived = now

    def _observe(self, t: float) -> None:
        if not self._perceived:
            return
        h = self._human
        if self.world.faces_robot(h.person_id):
            self._emit(h.face(t, self.world.distance(h.person_id)))
        self._emit(h.body(t))

    def _estimate(self, t: float) -> None:
        if self._perceived:
            self._emit(self._human.robot_estimate(t))

    def _speech_end(self, token: int, t: float) -> None:
        if self._speech is None or self._speech[0] != token:
            return
        _, text = self._speech
        self._speech = None
        self._emit(SpeechDone(t, text))
        if not self._present():
            return
        self._human.hear(text, t)
        if self._leaving_after_next_speech:
            self._at(t + LEAVE_DELAY_S, self._leave)
            return
        jitter = float(np.exp(self._rng.normal(0.0, 0.25)))
        self._reply_due = t + self._human.persona.reply_latency_s * jitter
        if self._listening:
            self._schedule_reply(self._reply_due)

    def _cancel_reply(self) -> None:
        self._reply_token += 1
        self._reply_due = None

    def _schedule_reply(self, start: float) -> None:
        self._reply_token += 1
        token = self._reply_token
        self._at(start, lambda t: self._reply_start(token, t))

    def _reply_start(self, token: int, t: float) -> None:
        if token != self._reply_token or not self._listening or not self._present():
            return
        self._reply_due = None
        reply = self._human.reply(t)
        period = 1.0 / self.sim_config.observation_hz
        end = t + reply.duration_s
        for k in range(max(1, math.ceil(reply.duration_s / period - 1e-9))):
            start = t + k * period
            self._at(min(start + period, end), functools.partial(self._voice, token, start))
        self._at(t + reply.duration_s, lambda tt: self._reply_end(token, reply, tt))

    def _voice(self, token: int, start: float, t: float) -> None:
        """One voice frame covering the person's speech from `start` to `t`."""
        if token == self._reply_token and self._present():
            self._emit(self._human.voice(t, t - start))

    def _reply_end(self, token: int, reply: Reply, t: float) -> None:
        if token != self._reply_token or not self._listening or not self._present():
            return
        h = self._human
        distance = self.world.distance(h.person_id)
        confidence = float(
            np.clip(self._rng.normal(0.86, 0.06) - 0.05 * (distance - 1.2), 0.3, 0.99)
        )
        self._emit(Heard(t, self._spotted(reply.text), confidence, h.person_id))
        stay = self.sim_config.stay_turns
        if stay is not None and h.replies >= stay:
            self._leaving_after_next_speech = True
            self._at(t + LEAVE_FALLBACK_S, self._leave)

    def _spotted(self, text: str) -> str:
        """What word spotting hears of `text`.

        A vocabulary word the reply contains, else the one the person's mood picks
        (yes/no by valence).
        """
        if self.vocabulary is None:
            return text
        lowered = text.lower()
        for word in self.vocabulary:
            if word.lower() in lowered:
                return word
        vocab = {w.lower(): w for w in self.vocabulary}
        if "yes" in vocab and "no" in vocab:
            return vocab["yes"] if self._human.valence >= 0 else vocab["no"]
        return self.vocabulary[int(self._rng.integers(len(self.vocabulary)))]

    def _leave(self, t: float) -> None:
        self._cancel_reply()
        self.world.leave(self._human.person_id)

    def _self_report(self, token: int, t: float) -> None:
        if token == self._sam_token and self._present():
            self._emit(self._human.self_report(t))

    def _lose_link(self, t: float) -> None:
        if not self._connected:
            return
        self._speech = None
        self._listening = False
        self._emit(ConnectionChanged(t, False, "simulated link loss"))
        self._connected = False
        back = self.sim_config.reconnect_after_s
        if back is not None:
            self._at(t + back, lambda t: self._link_up(t, "simulated link back"))
