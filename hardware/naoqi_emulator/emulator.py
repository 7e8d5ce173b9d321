"""A fake Pepper served over real libqi, for tests, benchmarks and `pepper-app emulate`.

The emulator hosts its own service directory (`listenStandalone`) and registers
the NAOqi services of `emulator_services` on it (they see it through the
`emulator_core.EmulatorCore` protocol). It keeps the robot's state (speech,
posture, LEDs, ASR, tablet), records every call with its arguments and time, and
takes its other concerns from mixins: faults (`emulator_faults`), the people in
front of the robot (`emulator_people`, scripted or driven by a `Backing` such as
`emulator_sim.SimBacking`) and remote audio (`emulator_audio`).
"""

from __future__ import annotations

import logging
import re
import threading
import time
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any, Protocol
from urllib.parse import urlsplit

from hardware.naoqi.config import QiLogLevel
from hardware.naoqi.qilog import import_qi
from hardware.naoqi_emulator.audio import RemoteAudio
from hardware.naoqi_emulator.faults import FaultInjection
from hardware.naoqi_emulator.people import EmulatedPerson, PeopleScript
from hardware.naoqi_emulator.services import (
    ANNOTATION,
    SERVICES,
    MemorySubscriber,
    speech_seconds,
)
from hardware.naoqi_emulator.voice import ROBOT_VOICE, Microphone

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
class _Pending:
    fn: Callable[..., Any]
    obj: Any
    args: tuple[Any, ...]
    promise: Any


@dataclass
class _Speech:
    text: str
    stop: threading.Event = field(default_factory=threading.Event)


class NaoqiEmulator(FaultInjection, PeopleScript, RemoteAudio):
    """The fake robot: service state, call log, fault injection and the people."""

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
    ) -> None:
        """A fake robot to `start` on `listen`.

        `perception_startup_s`: after each start (a restart included), how long the
        people perception reports nobody (emulated seconds, divided by `speed`, as
        every emulated duration is): a real robot serves its services before its
        people perception runs. 0: it reports from the start.

        Raises:
            ValueError: `speed` not > 0 or `perception_startup_s` not >= 0.
        """
        if speed <= 0:
            raise ValueError(f"speed must be positive, got {speed}")
        if not perception_startup_s >= 0:
            raise ValueError(f"perception_startup_s must be >= 0, got {perception_startup_s}")
        self._qi = import_qi(qi_log_level)
        self._listen = listen
        self.omit = frozenset(omit)
        self.words_per_s = words_per_s
        self.speed = speed
        self._lock = threading.RLock()
        self._session: Any = None
        self._service_ids: dict[str, int] = {}
        self._services: list[Any] = []
        self._subscribers: dict[str, Any] = {}
        self._url: str | None = None
        self._calls: list[CallRecord] = []
        self._hung = False
        self._pending: list[_Pending] = []
        self._delay_s = 0.0
        self._dropper: threading.Thread | None = None
        self._dropping = threading.Event()
        self._speeches: list[_Speech] = []
        self._audio: dict[str, threading.Event] = {}
        self.microphone = Microphone()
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
        self.people: dict[int, EmulatedPerson] = {}
        self.said: list[str] = []
        self.perception_startup_s = perception_startup_s
        self._perceiving = True
        self._perception_generation = 0
        self._perception_timer = None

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
        return self._session is not None

    def start(self) -> NaoqiEmulator:
        """Serve on the listen URL (port 0 picks a free port, kept for `restart`)."""
        listen = self._listen
        if self._url is not None:  # a restart: same host as asked, same port as found
            listen = f"{self._listen.rsplit(':', 1)[0]}:{self.port}"
        generation = self.perception_stopped()
        session = self._qi.Session()
        try:
            session.listenStandalone(listen)
        except RuntimeError as exc:
            raise OSError(f"cannot serve NAOqi on {listen}: {exc}") from exc
        services = [cls(self) for cls in SERVICES if cls.NAME not in self.omit]
        ids = {svc.NAME: session.registerService(svc.NAME, svc) for svc in services}
        with self._lock:
            self._session = session
            self._services = services
            self._service_ids = ids
            self._subscribers = {}
            endpoints = [e for e in session.endpoints() if e.startswith("tcp://")]
            loopback = [e for e in endpoints if e.startswith("tcp://127.")]
            self._url = (loopback or endpoints)[0]
        self._start_perception(generation)
        if self._backing is not None:
            self._backing.attach(self)
        return self

    def stop(self) -> None:
        """Stop serving for good (faults, audio and the backing included)."""
        self.stop_dropping()
        with self._lock:
            notifier, self._notifier = self._notifier, None
        if notifier is not None:
            notifier.shutdown(wait=True)
        if self._backing is not None:
            self._backing.detach()
        self.resume()
        self.kill()

    def __enter__(self) -> NaoqiEmulator:
        return self.start() if not self.running else self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # -- call log ----------------------------------------------------------

    def calls(self, service: str | None = None, method: str | None = None) -> list[CallRecord]:
        with self._lock:
            return [
                c
                for c in self._calls
                if (service is None or c.service == service)
                and (method is None or c.method == method)
            ]

    def clear_calls(self) -> None:
        with self._lock:
            self._calls.clear()

    def dispatch(
        self, service: str, method: str, fn: Callable[..., Any], obj: Any, args: tuple[Any, ...]
    ) -> Any:
        """Record a call, then answer it, hold it (hang) or delay it (slow)."""
        with self._lock:
            self._calls.append(CallRecord(service, method, args, time.monotonic()))
            if self._hung:
                pending = _Pending(fn, obj, args, self._qi.Promise())
                self._pending.append(pending)
                return pending.promise.future()
            delay = self._delay_s
        if delay:
            time.sleep(delay)
        return fn(obj, *args)

    def _complete(self, item: _Pending) -> None:
        try:
            item.promise.setValue(item.fn(item.obj, *item.args))
        except Exception as exc:
            item.promise.setError(str(exc))

    @staticmethod
    def require(condition: bool, message: str) -> None:
        """Fail a call the way NAOqi does: a RuntimeError carried back to the caller."""
        if not condition:
            raise RuntimeError(message)

    # -- ALMemory ----------------------------------------------------------

    def get_data(self, key: str) -> Any:
        with self._lock:
            if key not in self.data:
                raise RuntimeError(f"ALMemory::getData\n\tData not found: {key}")
            return self.data[key]

    def insert_data(self, key: str, value: Any) -> None:
        with self._lock:
            self.data[key] = value
        self._emit(key, value)

    def raise_event(self, key: str, value: Any) -> None:
        """Set `key` and signal its subscribers, as `ALMemory.raiseEvent` does."""
        self.insert_data(key, value)

    def keys_matching(self, pattern: str) -> list[str]:
        with self._lock:
            return sorted(k for k in self.data if pattern in k)

    def subscriber(self, key: str) -> Any:
        with self._lock:
            sub = self._subscribers.get(key)
            if sub is None:
                sub = self._subscribers[key] = MemorySubscriber()
            return sub

    def _emit(self, key: str, value: Any) -> None:
        with self._lock:
            sub = self._subscribers.get(key) if self._session is not None else None
        if sub is not None:
            sub.signal(value)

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
        with self._lock:
            self._speeches.append(speech)
            self.animations.extend(animations)
        if self._backing is not None and spoken:
            self._backing.robot_speaks(spoken)
        self.raise_event("ALTextToSpeech/TextStarted", 1)
        self.raise_event("ALTextToSpeech/CurrentSentence", spoken)
        if self.audio_clients():
            self.microphone.say(spoken, ROBOT_VOICE, track="robot")
        stopped = speech.stop.wait(duration / self.speed)
        with self._lock:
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
        with self._lock:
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
        with self._lock:
            return bool(self._speeches)

    # -- speech recognition ------------------------------------------------

    def asr_running(self) -> bool:
        with self._lock:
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
            with self._lock:
                if self._notifier is None:
                    self._notifier = ThreadPoolExecutor(1, thread_name_prefix="emulator-backing")
                notifier = self._notifier
            notifier.submit(self._backing.robot_listens, listening)

    def recognise(self, text: str) -> list[Any] | None:
        """What ALSpeechRecognition would report for `text` with the current vocabulary."""
        with self._lock:
            vocabulary, spotting = list(self.asr_vocabulary), self.asr_word_spotting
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
        with self._lock:
            moods = [p.valence for p in self.people.values() if p.valence is not None]
        return [f"<...> {choices['yes' if not moods or moods[0] >= 0 else 'no']} <...>", 0.5]


def _exact(vocabulary: Sequence[str], lowered: str) -> str | None:
    for phrase in vocabulary:
        if phrase.lower() == lowered:
            return phrase
    return None
