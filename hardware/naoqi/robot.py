"""`NaoqiRobot`: the `Robot` interface on a real (or emulated) Pepper over libqi.

Slow actions are started with async calls and report back as events (speech ends
in `SpeechDone`, recognition in `Heard`); every other call waits at most
`call_timeout_s`. While the link is down `is_connected` is False, calls raise
`RobotNotConnected` and a `ConnectionChanged` event tells the runtime; the
connection manager reconnects on its own and this class re-applies its state
(TTS parameters, listening, remote audio) to the new session.
"""

from __future__ import annotations

import logging
import re
import threading
import time
from collections import deque
from collections.abc import Sequence
from typing import Any

from hardware.capabilities import Capabilities
from hardware.errors import RobotError, RobotNotConnected, RobotServiceMissing, TabletPageError
from hardware.naoqi.audio import FRONT_CHANNEL, SERVICE_NAME, FrameQueue, RemoteAudioSink
from hardware.naoqi.config import NaoqiConfig
from hardware.naoqi.connection import Connection
from hardware.naoqi.memory_events import SUBSCRIBER, PerceptionTracker
from hardware.naoqi.stt import Hearing, SelfHearingGate, SpeechStream, build_stream
from hardware.robot import GESTURES, LED_GROUPS, BodyLanguage, Robot, requires_connection
from pepper_app.core.clock import Clock
from pepper_app.core.events import (
    ConnectionChanged,
    Heard,
    RobotEvent,
    SamRating,
    SpeechDone,
    TabletInput,
)
from pepper_app.speech.config import ListenConfig

log = logging.getLogger(__name__)

WORD_RECOGNIZED = "WordRecognized"
TABLET_INPUT = "PepperApp/TabletInput"
TEXT_STARTED = "ALTextToSpeech/TextStarted"
TEXT_DONE = "ALTextToSpeech/TextDone"
SELF_REPORT = "PepperApp/SelfReport"
SHOW_PAGE_TRIES = 3
SHOW_PAGE_RETRY_S = 0.5
SUBSCRIBE_RETRY_S = 0.2
# How long disconnect keeps stopping a say that reached the robot after stopAll.
LATE_SPEECH_WAIT_S = 1.0

# Gestures are played as animation annotations of ALAnimatedSpeech.
ANIMATIONS: dict[str, str] = {
    "hey": "animations/Stand/Gestures/Hey_1",
    "explain": "animations/Stand/Gestures/Explain_1",
    "yes": "animations/Stand/Gestures/Yes_1",
    "no": "animations/Stand/Gestures/No_3",
    "enthusiastic": "animations/Stand/Gestures/Enthusiastic_4",
    "calm": "animations/Stand/Gestures/Calm_1",
    "think": "animations/Stand/Waiting/Think_1",
    "bow": "animations/Stand/Gestures/BowShort_1",
}
SPOTTING_MARK = re.compile(r"<\.\.\.>")


class _Utterance:
    def __init__(self, text: str) -> None:
        self.text = text
        self.interrupted = False
        self.done = False
        self.future: Any = None


class NaoqiRobot(Robot):
    """Pepper over libqi (NAOqi 2.5 or 2.9): the `Robot` interface on a live link.

    The connection reconnects by itself; calls while the link is down raise
    `RobotNotConnected`. Events arrive on libqi's threads and are queued for
    `poll_events` on the tick thread.
    """

    backend = "naoqi"

    def __init__(
        self,
        config: NaoqiConfig,
        clock: Clock,
        *,
        listen: ListenConfig | None = None,
        stt: SpeechStream | None = None,
        stt_engine: str = "custom",
    ) -> None:
        """Build the backend; nothing connects until `connect()`.

        Args:
            config: `[robot.naoqi]`.
            clock: the session clock.
            listen: `[listen]`; its engine (loaded here, before any connection)
                hears free speech. None, or engine "wordspot": word spotting only.
            stt: a ready speech stream instead of `listen`'s engine (tests).
            stt_engine: the name stored with `stt`'s transcripts.

        Raises:
            ConfigError: the `[listen]` engine's package or model is missing.
        """
        super().__init__(config, clock)
        self.config: NaoqiConfig = config
        self._listen = listen if listen is not None else ListenConfig(engine="wordspot")
        built = (stt, stt_engine) if stt is not None else build_stream(listen)
        self._stt = built[0] if built is not None else None
        self._conn = Connection(config)
        self._conn.on_state(self._state_changed)
        self._conn.on_session(self._prepare_session)
        self._conn.on_services(lambda names: setattr(self, "_capabilities", self._probe(names)))
        self._events: deque[RobotEvent] = deque()
        self._lock = threading.RLock()
        self._speech: list[_Utterance] = []
        self._listening: tuple[str, ...] | None = None
        self._free_speech = False
        self._life_at_connect: str | None = None
        self._capabilities = Capabilities(
            tablet=True,
            robot_affect=True,
            free_speech=self._stt is not None,
            remote_audio=self._stt is not None,
        )
        self.frames = FrameQueue(config.audio_queue_frames)
        self.gate = SelfHearingGate(self._listen.self_hearing_tail_s, self.is_speaking)
        self._sink = RemoteAudioSink(self.frames, self.gate.muted)
        self.hearing: Hearing | None = None
        if built is not None:
            self.hearing = Hearing(
                self.frames,
                built[0],
                built[1],
                self._push,
                clock,
                self._speaker,
                config.min_confidence,
                rate=config.audio_sample_rate,
            )
        self._perception = PerceptionTracker(
            self._conn, clock, self._push, config.perception_hz, config.perception_start_max_s
        )
        self._subscribed = False
        self._asr_subscribed = False
        self._sink_id: tuple[Any, int] | None = None

    # -- state -------------------------------------------------------------

    @property
    def capabilities(self) -> Capabilities:
        return self._capabilities

    @property
    def is_connected(self) -> bool:
        return self._conn.is_connected

    @property
    def connection(self) -> Connection:
        """The connection manager (diagnostics: reconnect count, times)."""
        return self._conn

    @property
    def present_people(self) -> list[str]:
        return self._perception.present

    def _push(self, event: RobotEvent) -> None:
        with self._lock:
            self._events.append(event)

    def poll_events(self) -> list[RobotEvent]:
        if self.hearing is not None and self.hearing.failure is not None:
            raise RobotError(self.hearing.failure)
        with self._lock:
            events = list(self._events)
            self._events.clear()
        return events

    def input_faults(self) -> dict[str, int]:
        """Malformed remote-audio frames dropped so far (`FrameQueue.bad`)."""
        return {"bad_audio_frames": self.frames.bad}

    # -- connection --------------------------------------------------------

    def connect(self, timeout_s: float = 5.0) -> None:
        if self.is_connected:
            return
        if not self._subscribed:
            self._conn.subscribe(WORD_RECOGNIZED, self._word_recognized)
            self._conn.subscribe(TABLET_INPUT, self._tablet_input)
            self._conn.subscribe(SELF_REPORT, self._self_report)
            if self.hearing is not None:
                self._conn.subscribe(TEXT_STARTED, lambda v: self.gate.tts(bool(v)))
                self._conn.subscribe(TEXT_DONE, lambda v: self.gate.tts(not v))
            self._perception.subscribe()
            self._subscribed = True
        self._conn.connect(timeout_s)
        self._perception.start()
        self._push(ConnectionChanged(self.clock.now(), True, f"connected to {self.config.url}"))

    def _prepare_session(self, session: Any) -> None:
        """Run on every new session before it counts as connected."""
        names = self._conn.services()
        with self._lock:
            self._asr_subscribed = False
        if "ALTextToSpeech" not in names:
            raise RobotServiceMissing("this robot offers no ALTextToSpeech service")
        self._capabilities = self._probe(names)
        tts = "ALTextToSpeech"
        self._conn.call(tts, "setLanguage", self.config.language)
        self._conn.call(tts, "setParameter", "speed", self.config.tts_speed)
        self._conn.call(tts, "setParameter", "pitchShift", self.config.tts_pitch)
        self._conn.call(tts, "setVolume", self.config.tts_volume)
        if self._capabilities.speech_recognition:
            self._conn.call("ALSpeechRecognition", "setLanguage", self.config.language)
        if "ALAutonomousLife" in names and self.config.autonomous_life != "keep":
            if self._life_at_connect is None:
                self._life_at_connect = str(self._conn.call("ALAutonomousLife", "getState"))
            self._conn.call("ALAutonomousLife", "setState", self.config.autonomous_life)
        if self._capabilities.remote_audio:
            if self.config.audio_listen_url is not None:
                session.listen(self.config.audio_listen_url)
            self._sink_id = (session, session.registerService(SERVICE_NAME, self._sink))
        self._perception.on_session()
        with self._lock:
            listening, free = self._listening, self._free_speech
        if listening is not None or free:
            self._start_listening(None if free else listening)

    def _probe(self, names: frozenset[str]) -> Capabilities:
        audio = self._stt is not None and "ALAudioDevice" in names
        return Capabilities(
            speech=True,
            animated_speech="ALAnimatedSpeech" in names,
            speech_recognition="ALSpeechRecognition" in names,
            free_speech=audio,
            leds="ALLeds" in names,
            motion="ALMotion" in names and "ALRobotPosture" in names,
            tablet="ALTabletService" in names,
            robot_affect=any(
                s in names for s in ("ALFaceCharacteristics", "ALMood", "ALVoiceEmotionAnalysis")
            ),
            remote_audio=audio,
        )

    def _state_changed(self, connected: bool, reason: str) -> None:
        if not connected:
            with self._lock:
                cut, self._speech = self._speech, []
            for utterance in cut:
                self._finish(utterance, interrupted=True)
        self._push(ConnectionChanged(self.clock.now(), connected, reason))
        if not connected:
            self._perception.link_lost()

    def disconnect(self) -> None:
        """Leave the robot safe, then close: speech stopped, LEDs reset, life restored."""
        with self._lock:
            in_flight = list(self._speech)
            for utterance in in_flight:
                utterance.interrupted = True
        if self.is_connected:
            steps: list[tuple[str, str, tuple[Any, ...]]] = [("ALTextToSpeech", "stopAll", ())]
            caps = self._capabilities
            if self._asr_subscribed and caps.speech_recognition:
                steps.append(("ALSpeechRecognition", "unsubscribe", (SUBSCRIBER,)))
            if self._free_speech and caps.remote_audio:
                steps.append(("ALAudioDevice", "unsubscribe", (SERVICE_NAME,)))
            if caps.leds:
                steps += [("ALLeds", "reset", (group,)) for group in LED_GROUPS]
            if caps.tablet:
                steps.append(("ALTabletService", "hideWebview", ()))
            if self._life_at_connect is not None and self._conn.has("ALAutonomousLife"):
                steps.append(("ALAutonomousLife", "setState", (self._life_at_connect,)))
            for service, method, args in steps:
                try:
                    self._conn.call(service, method, *args)
                except RobotError as exc:
                    log.warning("leaving the robot safe: %s.%s failed: %s", service, method, exc)
            self._stop_late_speech(in_flight)
        self._stop_stt()
        self._perception.stop()
        if self._sink_id is not None:
            session, service_id = self._sink_id
            self._sink_id = None
            try:
                session.unregisterService(service_id)
            except RuntimeError:
                log.debug("remote audio service already gone")
        self._conn.close()
        with self._lock:
            self._listening, self._free_speech = None, False
            cut, self._speech = self._speech, []
        for utterance in cut:
            self._finish(utterance, interrupted=True)
        self._push(ConnectionChanged(self.clock.now(), False, "disconnected"))

    def _stop_late_speech(self, utterances: Sequence[_Utterance]) -> None:
        """Stop again any say that began after disconnect's stopAll.

        A say is sent asynchronously and the robot runs calls on its own threads, so
        a say just sent can start after the stopAll that follows it; the robot would
        then talk on after the app has gone. Waits at most `LATE_SPEECH_WAIT_S`.
        """
        deadline = time.monotonic() + LATE_SPEECH_WAIT_S
        while any(u.future is not None and not u.future.isFinished() for u in utterances):
            if time.monotonic() >= deadline:
                log.warning("leaving the robot safe: a say did not stop within the wait")
                return
            time.sleep(0.02)
            try:
                self._conn.call("ALTextToSpeech", "stopAll")
            except RobotError as exc:
                log.warning("leaving the robot safe: ALTextToSpeech.stopAll failed: %s", exc)
                return

    # -- speech ------------------------------------------------------------

    @requires_connection
    def say(
        self, text: str, *, animated: bool = True, body_language: BodyLanguage = "contextual"
    ) -> None:
        mode = (
            body_language
            if self.config.body_language == "contextual"
            else self.config.body_language
        )
        utterance = _Utterance(text)
        if animated and self._capabilities.animated_speech:
            future = self._conn.call_async(
                "ALAnimatedSpeech", "say", text, {"bodyLanguageMode": mode}
            )
        else:
            future = self._conn.call_async("ALTextToSpeech", "say", text)
        utterance.future = future
        with self._lock:
            self._speech.append(utterance)
        future.addCallback(lambda f: self._spoken(utterance, f))

    def _spoken(self, utterance: _Utterance, future: Any) -> None:
        if future.hasError():
            log.info("speech ended with an error: %s", future.error())
        with self._lock:
            if utterance not in self._speech:
                return
            self._speech.remove(utterance)
        self.gate.own_speech_ended()
        self._finish(utterance, interrupted=utterance.interrupted or future.hasError())

    def _finish(self, utterance: _Utterance, *, interrupted: bool) -> None:
        if utterance.done:
            return
        utterance.done = True
        self._push(SpeechDone(self.clock.now(), utterance.text, interrupted))

    def is_speaking(self) -> bool:
        with self._lock:
            return bool(self._speech)

    @requires_connection
    def stop(self) -> None:
        with self._lock:
            for utterance in self._speech:
                utterance.interrupted = True
        self._conn.call("ALTextToSpeech", "stopAll")
        if self._capabilities.motion:
            self._conn.call("ALMotion", "stopMove")

    # -- expression --------------------------------------------------------

    @requires_connection
    def set_leds(
        self, group: str, rgb: tuple[float, float, float], duration_s: float = 0.3
    ) -> None:
        if group not in LED_GROUPS:
            raise ValueError(f"unknown LED group {group!r}: expected one of {LED_GROUPS}")
        if len(rgb) != 3 or not all(0.0 <= c <= 1.0 for c in rgb):
            raise ValueError(f"LED colour {rgb!r}: expected three intensities in [0, 1]")
        if not self._capabilities.leds:
            return
        r, g, b = (float(c) for c in rgb)
        self._fire("ALLeds", "fadeRGB", group, r, g, b, float(duration_s))

    def _fire(self, service: str, method: str, *args: Any) -> None:
        """Start a call whose only outcome worth knowing is a failure (logged)."""
        future = self._conn.call_async(service, method, *args)

        def check(f: Any) -> None:
            if f.hasError():
                log.warning("%s.%s failed: %s", service, method, f.error())

        future.addCallback(check)

    def _wake(self) -> None:
        if not self._conn.call("ALMotion", "robotIsWakeUp"):
            self._conn.call("ALMotion", "wakeUp", timeout_s=self.config.call_timeout_s + 10.0)

    @requires_connection
    def go_to_posture(self, name: str, speed: float = 0.5) -> None:
        if not 0.0 < speed <= 1.0:
            raise ValueError(f"posture speed {speed}: expected a fraction in (0, 1]")
        if not self._capabilities.motion:
            return
        self._wake()
        self._fire("ALRobotPosture", "goToPosture", name, float(speed))

    @requires_connection
    def gesture(self, name: str) -> None:
        if name not in GESTURES:
            raise ValueError(f"unknown gesture {name!r}: expected one of {GESTURES}")
        if not (self._capabilities.animated_speech and self._capabilities.motion):
            return
        self._wake()
        self._fire("ALAnimatedSpeech", "say", f"^run({ANIMATIONS[name]})")

    @requires_connection
    def show_tablet(self, url: str) -> None:
        if not self._capabilities.tablet:
            raise RobotServiceMissing("this robot has no ALTabletService: cannot show a page")
        # showWebview is False while the tablet cannot load the page (its Wi-Fi
        # still joining, the server not up yet): retry a few times before giving up.
        for attempt in range(SHOW_PAGE_TRIES):
            if self._conn.call("ALTabletService", "showWebview", url):
                return
            if attempt + 1 < SHOW_PAGE_TRIES:
                time.sleep(SHOW_PAGE_RETRY_S)
        raise TabletPageError(f"the tablet could not show {url} (tried {SHOW_PAGE_TRIES} times)")

    @requires_connection
    def hide_tablet(self) -> None:
        if self._capabilities.tablet:
            self._conn.call("ALTabletService", "hideWebview")

    # -- listening ---------------------------------------------------------

    @requires_connection
    def listen(self, vocabulary: Sequence[str] | None = None) -> None:
        words = tuple(vocabulary) if vocabulary is not None else None
        if words is not None and (not words or any(not w.strip() for w in words)):
            raise ValueError(f"vocabulary {words!r}: expected non-empty phrases")
        self._start_listening(words)

    def _start_listening(self, words: tuple[str, ...] | None) -> None:
        self._await_listening_services(free=words is None and self._stt is not None)
        if words is None and self._capabilities.free_speech:
            with self._lock:
                self._free_speech, self._listening = True, None
            self._subscribe_audio()
            self._start_stt()
            return
        if not self._capabilities.speech_recognition:
            raise RobotServiceMissing("this robot has no ALSpeechRecognition: cannot listen")
        vocabulary = words if words is not None else self.config.listen_vocabulary
        asr = "ALSpeechRecognition"
        self._conn.call(asr, "pause", True)
        self._conn.call(asr, "setVocabulary", list(vocabulary), self.config.word_spotting)
        with self._lock:
            subscribed, self._asr_subscribed = self._asr_subscribed, True
            self._listening = vocabulary
        if not subscribed:
            self._conn.call(asr, "subscribe", SUBSCRIBER)
        self._conn.call(asr, "pause", False)

    def _await_listening_services(self, *, free: bool) -> None:
        """Give a robot that has just (re)started time to register its listening services.

        NAOqi registers its services one by one as it boots, so a session that
        reconnects to a restarting robot can see ALTextToSpeech before
        ALAudioDevice or ALSpeechRecognition; taking them as absent would end
        the conversation as a robot error. Within `connect_timeout_s` of the
        connection, the calling thread waits for the service the listening
        needs (ALAudioDevice for free speech, else ALSpeechRecognition); later,
        a missing one is missing.
        """
        since = self._conn.last_connected_at
        if since is None:
            return
        deadline = since + self.config.connect_timeout_s

        def ready() -> bool:
            caps = self._capabilities
            return caps.free_speech if free else caps.speech_recognition

        while not ready() and time.monotonic() < deadline:
            time.sleep(0.05)

    def _subscribe_audio(self) -> None:
        """Subscribe remote audio, idempotently, retrying for `audio_subscribe_timeout_s`.

        Each try first unsubscribes our name: a subscription made over a session
        that was lost (a hung robot's) can still be registered on the robot, and
        a subscribe of a name already subscribed fails. A try that times out or
        fails (a busy robot, a late answer to the previous try) is repeated until
        the window ends; each call waits at most `call_timeout_s`.

        Raises:
            RobotNotConnected: the link was lost (the caller waits for it).
            RobotServiceMissing: there is no ALAudioDevice.
            RobotError: the last try's failure, once the window has ended.
        """
        device = "ALAudioDevice"
        deadline = time.monotonic() + self.config.audio_subscribe_timeout_s
        tries = 0
        while True:
            tries += 1
            try:
                self._conn.call(device, "unsubscribe", SERVICE_NAME)
            except (RobotNotConnected, RobotServiceMissing):
                raise
            except RobotError as exc:
                log.debug("no stale remote-audio subscription to end: %s", exc)
            try:
                self._conn.call(
                    device,
                    "setClientPreferences",
                    SERVICE_NAME,
                    self.config.audio_sample_rate,
                    FRONT_CHANNEL,
                    0,
                )
                self._conn.call(device, "subscribe", SERVICE_NAME)
                return
            except (RobotNotConnected, RobotServiceMissing):
                raise
            except RobotError as exc:
                if time.monotonic() >= deadline:
                    raise type(exc)(
                        f"remote audio not subscribed after {tries} tries "
                        f"in {self.config.audio_subscribe_timeout_s:g} s: {exc}"
                    ) from exc
                log.warning("remote audio subscribe failed (%s); trying again", exc)
                time.sleep(SUBSCRIBE_RETRY_S)

    @requires_connection
    def stop_listening(self) -> None:
        with self._lock:
            subscribed, free = self._asr_subscribed, self._free_speech
            self._listening, self._free_speech, self._asr_subscribed = None, False, False
        if subscribed:
            self._conn.call("ALSpeechRecognition", "unsubscribe", SUBSCRIBER)
        if free:
            self._conn.call("ALAudioDevice", "unsubscribe", SERVICE_NAME)
            self._stop_stt()

    def _word_recognized(self, value: Any) -> None:
        with self._lock:
            if self._listening is None:
                return
        if not isinstance(value, list | tuple) or len(value) < 2:
            log.warning("malformed WordRecognized payload dropped: %r", value)
            return
        text = " ".join(SPOTTING_MARK.sub(" ", str(value[0])).split())
        try:
            confidence = float(value[1])
        except (TypeError, ValueError, OverflowError):
            log.warning("WordRecognized with a non-numeric confidence dropped: %r", value)
            return
        if text and confidence >= self.config.min_confidence:
            self._push(Heard(self.clock.now(), text, confidence, self._speaker()))

    def _speaker(self) -> str:
        return next(iter(self._perception.present), "")

    def _start_stt(self) -> None:
        if self.hearing is not None:
            self.hearing.start()

    def _stop_stt(self) -> None:
        if self.hearing is not None:
            self.hearing.stop()

    # -- tablet page events ------------------------------------------------

    def _tablet_input(self, value: Any) -> None:
        if isinstance(value, list | tuple) and len(value) == 2:
            self._push(TabletInput(self.clock.now(), str(value[0]), str(value[1])))
        else:
            log.warning(
                "malformed %s payload dropped: %r (expected [name, value])", TABLET_INPUT, value
            )

    def _self_report(self, value: Any) -> None:
        try:
            person_id, valence, arousal = value
            report = SamRating(self.clock.now(), str(person_id), int(valence), int(arousal))
        except (TypeError, ValueError, OverflowError):
            log.warning("malformed %s payload dropped: %r", SELF_REPORT, value)
            return
        if 1 <= report.valence <= 9 and 1 <= report.arousal <= 9:
            self._push(report)
        else:
            log.warning("SAM self-report outside 1..9 dropped: %r", value)
