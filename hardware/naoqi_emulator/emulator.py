"""A fake Pepper served over real libqi, for tests, benchmarks and `pepper-app emulate`.

The emulator keeps the robot's state (speech, posture, LEDs, ASR, tablet), records
every call with its arguments and time, and composes its other concerns from
components, each constructed with the emulator as their one `core.EmulatorCore`
(as the fake services of `services` are): `directory` (a `ServiceDirectory`: the
standalone libqi session and the services served on it), `faults` (`Faults`:
hang, slow, periodic drops), `people` (`People`: the people in front of the
robot, scripted or driven by a `Backing` such as `sim_backing.SimBacking`) and
`audio` (`RemoteAudio`: ALAudioDevice streaming of the `Microphone`). Its public
methods (kill, hang, person_arrives, ...) are the emulator's API; those of a
component delegate to it.

Locking: `lock` (re-entrant) guards the robot state, the call log, the directory,
the people and the audio subscriptions; `Faults` and `Microphone` have their own.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from types import ModuleType
from typing import Any, Protocol
from urllib.parse import urlsplit

from hardware.naoqi.config import QiLogLevel
from hardware.naoqi.qilog import import_qi
from hardware.naoqi_emulator.audio import RemoteAudio
from hardware.naoqi_emulator.directory import ServiceDirectory
from hardware.naoqi_emulator.faults import Faults
from hardware.naoqi_emulator.people import People
from hardware.naoqi_emulator.services import ANNOTATION, speech_seconds
from hardware.naoqi_emulator.voice import ROBOT_VOICE, Microphone, check_snr_db
from pepper_app.speech.synth import Voice

ROBOT_PAGES_HOST = "198.18.0.1"
"""The address of the robot's own web server as its tablet sees it (installed apps' pages)."""

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class CallRecord:
    """One call a client made: service, method, arguments, monotonic time."""

    service: str
    method: str
    args: tuple[Any, ...]
    t: float


class Backing(Protocol):
    """Something that plays the people: told what the robot does, it drives the emulator."""

    def attach(self, emulator: NaoqiEmulator) -> None: ...

    def robot_speaks(self, text: str) -> None: ...

    def robot_stopped(self) -> None: ...

    def robot_listens(self, listening: bool) -> None: ...

    def robot_shows(self, url: str | None, page: str | None = None) -> None: ...

    def detach(self) -> None: ...


@dataclass
class _Speech:
    text: str
    stop: threading.Event = field(default_factory=threading.Event)


class NaoqiEmulator:
    """The fake robot: service state and call log, composed with its components.

    It is the `EmulatorCore` of its services and components (see the module docstring).
    """

    def __init__(
        self,
        listen: str = "tcp://127.0.0.1:0",
        *,
        omit: Iterable[str] = (),
        words_per_s: float = 2.5,
        speed: float = 1.0,
        life_state: str = "solitary",
        backing: Backing | None = None,
        qi_log_level: QiLogLevel = "silent",
        perception_startup_s: float = 0.0,
        room_noise_snr_db: float | None = None,
        noise_seed: int = 0,
    ) -> None:
        """A fake robot to `start` on `listen`.

        `room_noise_snr_db`: the microphone's room noise, seeded by `noise_seed`, at
        this SNR below the person's speech (white noise against each utterance's mean
        power, kept through the silences; see `voice`); None: a faint white hiss.
        Settable later as the attribute `room_noise_snr_db`.

        `perception_startup_s`: after each start (a restart included), how long the
        people perception reports nobody (emulated seconds, divided by `speed`, as
        every emulated duration is): a real robot serves its services before its
        people perception runs. 0: it reports from the start.

        Raises:
            ValueError: `speed` not > 0, `perception_startup_s` not >= 0, or
                `room_noise_snr_db` not a finite number in [-20, 80].
        """
        if speed <= 0:
            raise ValueError(f"speed must be positive, got {speed}")
        if not perception_startup_s >= 0:
            raise ValueError(f"perception_startup_s must be >= 0, got {perception_startup_s}")
        check_snr_db(room_noise_snr_db)
        self.qi: ModuleType = import_qi(qi_log_level)
        self._listen = listen
        self.omit = frozenset(omit)
        """Services left out at each start (a test may change it between starts)."""
        self.words_per_s = words_per_s
        self.speed = speed
        self.lock = threading.RLock()
        """The core's lock (re-entrant), shared with the directory, people and audio."""
        self._url: str | None = None
        self._calls: list[CallRecord] = []
        self._speeches: list[_Speech] = []
        self.microphone = Microphone(seed=noise_seed, snr_db=room_noise_snr_db)
        self._backing = backing
        self._notifier: ThreadPoolExecutor | None = None
        self._said_listeners: list[Callable[[str], None]] = []
        # Robot state the services read and write.
        self.data: dict[str, Any] = {}
        self.languages: tuple[str, ...] = ("English", "French", "Japanese")
        self.language = "English"
        self.tts_params: dict[str, float] = {"speed": 100.0, "pitchShift": 1.0, "volume": 1.0}
        self.body_language = "contextual"
        self.animations: list[str] = []
        self.awake = False
        self.posture = "Crouch"
        self.leds: dict[str, tuple[float, float, float]] = {}
        self.tablet_url: str | None = None
        self.tablet_loads: list[tuple[str, bool]] = []
        """Every http(s) page showWebview fetched, and whether it loaded."""
        self.tablet_fault: str | None = None
        """A tablet fault: "offline" (its Wi-Fi is down: no page loads, showWebview is
        False), "silent" (showWebview says True but the page never loads)."""
        self.life_state = life_state
        self.asr_language = "English"
        self.asr_vocabulary: list[str] = []
        self.asr_word_spotting = False
        self.asr_paused = False
        self.asr_params: dict[str, float] = {}
        self.asr_subscribers: set[str] = set()
        self.audio_prefs: dict[str, tuple[int, int]] = {}
        self.voice_subscribers: set[str] = set()
        self.said: list[str] = []
        self.perception_startup_s = perception_startup_s
        # The components, each given this emulator as its EmulatorCore.
        self.directory = ServiceDirectory(self)
        self.faults = Faults(self)
        self.people = People(self)
        self.audio = RemoteAudio(self)

    @property
    def room_noise_snr_db(self) -> float | None:
        """The room noise's SNR below the person's speech in dB (None: a faint hiss).

        Setting it takes effect on the next frame; ValueError for NaN, inf or a value
        outside [-20, 80].
        """
        return self.microphone.snr_db

    @room_noise_snr_db.setter
    def room_noise_snr_db(self, value: float | None) -> None:
        self.microphone.snr_db = value

    # -- lifecycle ---------------------------------------------------------

    @property
    def url(self) -> str:
        if self._url is None:
            raise RuntimeError("the emulator is not started")
        return self._url

    @property
    def port(self) -> int:
        return int(self.url.rsplit(":", 1)[1])

    @property
    def running(self) -> bool:
        return self.directory.session is not None

    @property
    def session(self) -> Any:
        """The live `qi.Session`, None while not serving."""
        return self.directory.session

    def start(self) -> NaoqiEmulator:
        """Serve on the listen URL (port 0 picks a free port, kept for `restart`)."""
        listen = self._listen
        if self._url is not None:  # a restart: same host as asked, same port as found
            listen = f"{self._listen.rsplit(':', 1)[0]}:{self.port}"
        generation = self.people.perception_stopped()
        url = self.directory.open(listen, self.omit)
        with self.lock:
            self._url = url
        self.people.start_perception(generation, self.perception_startup_s / self.speed)
        if self._backing is not None:
            self._backing.attach(self)
        return self

    def stop(self) -> None:
        """Stop serving for good (faults, audio and the backing included)."""
        self.stop_dropping()
        with self.lock:
            notifier, self._notifier = self._notifier, None
        if notifier is not None:
            notifier.shutdown(wait=True)
        if self._backing is not None:
            self._backing.detach()
        self.resume()
        self.kill()

    # -- faults and lifecycle ----------------------------------------------

    def kill(self) -> None:
        """Close the session at once, as if NAOqi crashed: clients see `disconnected`."""
        with self.lock:
            detached = self.directory.detach()
            self.audio.stop_all()
            self.asr_subscribers.clear()
            self.voice_subscribers.clear()
        self.people.perception_stopped()
        if detached is not None:
            detached.close()
        # Only now end the blocked calls: their replies can no longer reach anyone.
        self.stop_speech()

    def restart(self) -> NaoqiEmulator:
        """Serve again on the same port after `kill` (a no-op while serving).

        Its people perception starts `perception_startup_s` later, as at every start.
        """
        if self.running:
            return self
        return self.start()

    def unregister(self, service: str) -> None:
        """Remove one service from the directory, as when a NAOqi module crashes."""
        self.directory.unregister(service)

    def register(self, service: str) -> None:
        """Serve one more service (one left out by `omit` or `unregister`) on the live session.

        A restarted NAOqi loads its modules one after another, so a client may meet
        a session whose directory lacks ALPeoplePerception for a while; this is how a
        test makes that moment last.

        Raises:
            ValueError: `service` is not one the emulator has, or is already served,
                or the emulator is not serving.
        """
        self.directory.register(service)

    def hang(self) -> None:
        """Stop answering every call (the socket stays open) until `resume`."""
        self.faults.hang()

    def resume(self) -> None:
        """Answer again, including every call held while hung."""
        self.faults.resume()

    def slow(self, delay_s: float) -> None:
        """Delay every call by `delay_s` seconds (0 to stop)."""
        self.faults.slow(delay_s)

    def drop_every(self, period_s: float, down_s: float = 0.2) -> None:
        """Kill the session every `period_s` seconds and restart it `down_s` later."""
        self.faults.drop_every(period_s, down_s)

    def stop_dropping(self) -> None:
        self.faults.stop_dropping()

    def __enter__(self) -> NaoqiEmulator:
        return self.start() if not self.running else self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # -- call log ----------------------------------------------------------

    def calls(self, service: str | None = None, method: str | None = None) -> list[CallRecord]:
        with self.lock:
            return [
                c
                for c in self._calls
                if (service is None or c.service == service)
                and (method is None or c.method == method)
            ]

    def clear_calls(self) -> None:
        with self.lock:
            self._calls.clear()

    def dispatch(
        self, service: str, method: str, fn: Callable[..., Any], obj: Any, args: tuple[Any, ...]
    ) -> Any:
        """Record a call, then answer it, hold it (hang) or delay it (slow)."""
        with self.lock:
            self._calls.append(CallRecord(service, method, args, time.monotonic()))
        return self.faults.answer(fn, obj, args)

    @staticmethod
    def require(condition: bool, message: str) -> None:
        """Fail a call the way NAOqi does: a RuntimeError carried back to the caller."""
        if not condition:
            raise RuntimeError(message)

    # -- ALMemory ----------------------------------------------------------

    def get_data(self, key: str) -> Any:
        with self.lock:
            if key not in self.data:
                raise RuntimeError(f"ALMemory::getData\n\tData not found: {key}")
            return self.data[key]

    def insert_data(self, key: str, value: Any) -> None:
        with self.lock:
            self.data[key] = value
        self.directory.signal(key, value)

    def raise_event(self, key: str, value: Any) -> None:
        """Set `key` and signal its subscribers, as `ALMemory.raiseEvent` does."""
        self.insert_data(key, value)

    def keys_matching(self, pattern: str) -> list[str]:
        with self.lock:
            return sorted(k for k in self.data if pattern in k)

    def subscriber(self, key: str) -> Any:
        return self.directory.subscriber(key)

    # -- speech ------------------------------------------------------------

    def on_said(self, listener: Callable[[str], None]) -> None:
        """`listener(text)` after each utterance that finished without `stopAll`."""
        self._said_listeners.append(listener)

    def speak(self, text: str, animations: Sequence[str] = ()) -> None:
        """Talk for as long as the words take (divided by `speed`) or until stopAll."""
        spoken = " ".join(ANNOTATION.sub(" ", text).split())
        duration = speech_seconds(text, self.words_per_s, self.tts_params.get("speed", 100.0))
        if animations:
            duration = max(duration, 0.5)
        speech = _Speech(spoken)
        with self.lock:
            self._speeches.append(speech)
            self.animations.extend(animations)
        if self._backing is not None and spoken:
            self._backing.robot_speaks(spoken)
        self.raise_event("ALTextToSpeech/TextStarted", 1)
        self.raise_event("ALTextToSpeech/CurrentSentence", spoken)
        if self.audio_clients():
            self.microphone.say(spoken, ROBOT_VOICE, track="robot")
        stopped = speech.stop.wait(duration / self.speed)
        with self.lock:
            self._speeches.remove(speech)
            if not stopped:
                self.said.append(spoken)
        if stopped:
            self.microphone.clear("robot")
        self.raise_event("ALTextToSpeech/TextDone", 1)
        if not stopped and spoken:
            for listener in list(self._said_listeners):
                listener(spoken)

    def stop_speech(self) -> None:
        with self.lock:
            speeches = list(self._speeches)
            for speech in speeches:
                speech.stop.set()
        if speeches and self._backing is not None:
            self._backing.robot_stopped()

    def show_page(self, url: str | None) -> bool:
        """Show `url` on the tablet (None hides it); whether it is shown.

        An http(s) page served off the robot (a laptop's study server) is fetched
        for real, as the tablet's browser would; False (nothing shown) unless it is
        200 and HTML. Pages on the robot's own address (its installed apps,
        `ROBOT_PAGES_HOST`) are shown as they are. Under a `tablet_fault` nothing
        loads: "offline" answers False, "silent" True.
        """
        page = None
        if url is not None and self.tablet_fault is not None:
            self.tablet_loads.append((url, False))
            if self.tablet_fault == "offline":
                return False
            self.tablet_url = url
            return True
        if (
            url is not None
            and url.startswith(("http://", "https://"))
            and urlsplit(url).hostname != ROBOT_PAGES_HOST
        ):
            from hardware.naoqi_emulator.tablet import fetch_page

            page = fetch_page(url)
            self.tablet_loads.append((url, page is not None))
            if page is None:
                return False
        self.tablet_url = url
        if self._backing is not None:
            self._backing.robot_shows(url, page)
        return True

    @property
    def speaking(self) -> bool:
        with self.lock:
            return bool(self._speeches)

    # -- speech recognition ------------------------------------------------

    def asr_running(self) -> bool:
        with self.lock:
            return bool(self.asr_subscribers) and not self.asr_paused

    def listening_changed(self) -> None:
        """Tell the backing whether the robot now listens.

        It listens while the ASR is subscribed and unpaused, or while a client
        streams the microphone (ALAudioDevice subscribed). The backing is told on
        the emulator's notifier thread, in order, so the ASR or ALAudioDevice call
        that changed the state answers at once: a backing that is busy (its
        simulation stepping on a loaded CPU) or that makes its person speak
        (raising ALMemory events to the same client) never runs inside a call the
        client is still waiting on.
        """
        if self._backing is not None:
            listening = self.asr_running() or self.audio_clients()
            with self.lock:
                if self._notifier is None:
                    self._notifier = ThreadPoolExecutor(1, thread_name_prefix="emulator-backing")
                notifier = self._notifier
            notifier.submit(self._backing.robot_listens, listening)

    # -- remote audio (the `audio` component) ------------------------------

    def start_audio(self, name: str) -> None:
        """Stream the microphone to client `name` (`RemoteAudio.start_audio`)."""
        self.audio.start_audio(name)

    def stop_audio(self, name: str) -> None:
        """End `name`'s subscription (a stale one included)."""
        self.audio.stop_audio(name)

    def audio_clients(self) -> bool:
        """Whether some client streams the microphone (ALAudioDevice subscribed)."""
        return self.audio.audio_clients()

    def malform_audio(self, count: int, every: int = 1) -> None:
        """Send `count` malformed audio frames, one in every `every` (`RemoteAudio.malform`)."""
        self.audio.malform(count, every)

    # -- the people (the `people` component) -------------------------------

    @property
    def perceiving(self) -> bool:
        """Whether the people perception reports (`people` module docstring)."""
        return self.people.perceiving

    def perception_starts(self) -> None:
        """End the people perception's start-up now (`People.start_now`).

        A test that must see the robot while its perception still starts sets a long
        `perception_startup_s` and ends it with this, instead of racing a timer.
        """
        self.people.start_now()

    def person_arrives(self, person_id: int, distance: float = 1.0) -> None:
        self.people.person_arrives(person_id, distance)

    def person_leaves(self, person_id: int) -> None:
        self.people.person_leaves(person_id)

    def person_says(
        self,
        text: str,
        confidence: float = 0.8,
        person_id: int | None = None,
        voice: Voice | None = None,
    ) -> bool:
        """A person speaks; whether the ASR caught it (`People.person_says`)."""
        return self.people.person_says(text, confidence, person_id, voice)

    def set_expression(self, person_id: int, expression: Sequence[float]) -> None:
        """ExpressionProperties [neutral, happy, surprised, angry, sad] of one person."""
        self.people.set_expression(person_id, expression)

    def set_mood(self, person_id: int, valence: float, attention: float = 0.5) -> None:
        self.people.set_mood(person_id, valence, attention)

    def voice_emotion(self, levels: Sequence[int], excitement: int = 0) -> None:
        """Raise ALVoiceEmotionAnalysis/EmotionRecognized (`People.voice_emotion`)."""
        self.people.voice_emotion(levels, excitement)

    def visible_people(self) -> list[int]:
        """Who the people perception reports (nobody while it is not running)."""
        return self.people.visible_people()

    def person_state(self) -> dict[str, Any]:
        """ALMood.currentPersonState() for the perceived person nearest the robot."""
        return self.people.person_state()

    def recognise(self, text: str) -> list[Any] | None:
        """What ALSpeechRecognition would report for `text` with the current vocabulary."""
        return self.people.recognise(text)
