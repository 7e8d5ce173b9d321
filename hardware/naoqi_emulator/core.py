"""The one interface the emulator's parts see of the emulator that composes them.

The fake services (`services`) and every component (`directory.ServiceDirectory`,
`faults.Faults`, `people.People`, `audio.RemoteAudio`) are constructed with an
`EmulatorCore` and use nothing else of their host, so none of them imports
`emulator.NaoqiEmulator` (which composes them and satisfies the protocol) and none
touches another object's private state.

Locking: `lock` is the core's re-entrant lock. It guards the robot state below,
the service directory, the people and the audio subscriptions (those components
share it); `faults.Faults` and `voice.Microphone` keep locks of their own. Every
method is thread-safe, since libqi calls services from its worker threads.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any, Protocol

if TYPE_CHECKING:
    from hardware.naoqi_emulator.voice import Microphone


class EmulatorCore(Protocol):
    """The robot state and the operations the services and components read, write and call.

    Attributes are the robot's state as NAOqi would report it; read-modify-write
    of a mutable one from a component holds `lock`.
    """

    lock: threading.RLock
    """The core's re-entrant lock, shared by the components that keep robot state."""
    qi: Any
    """The libqi module, loaded at the emulator's log level (sessions, promises)."""
    speed: float
    """Emulated time runs this many times faster than real time (every duration / speed)."""
    words_per_s: float
    """How fast the robot and the people talk (before the TTS speed parameter)."""
    microphone: Microphone
    """What the front microphone picks up, streamed to ALAudioDevice clients."""

    languages: tuple[str, ...]
    language: str
    tts_params: dict[str, float]
    body_language: str
    awake: bool
    posture: str
    leds: dict[str, tuple[float, float, float]]
    life_state: str
    asr_language: str
    asr_vocabulary: list[str]
    asr_word_spotting: bool
    asr_paused: bool
    asr_params: dict[str, float]
    asr_subscribers: set[str]
    audio_prefs: dict[str, tuple[int, int]]
    voice_subscribers: set[str]
    tablet_fault: str | None

    @property
    def running(self) -> bool:
        """Whether a session serves (False before `start` and after `kill`)."""
        ...

    @property
    def session(self) -> Any:
        """The live `qi.Session` (None while not serving), to reach a client's service."""
        ...

    def kill(self) -> None:
        """Close the session at once, as if NAOqi crashed."""
        ...

    def restart(self) -> Any:
        """Serve again on the same port after `kill` (nothing if serving)."""
        ...

    def dispatch(
        self, service: str, method: str, fn: Callable[..., Any], obj: Any, args: tuple[Any, ...]
    ) -> Any: ...

    @staticmethod
    def require(condition: bool, message: str) -> None: ...

    def get_data(self, key: str) -> Any: ...

    def insert_data(self, key: str, value: Any) -> None: ...

    def raise_event(self, key: str, value: Any) -> None: ...

    def keys_matching(self, pattern: str) -> list[str]: ...

    def subscriber(self, key: str) -> Any: ...

    def speak(self, text: str, animations: Sequence[str] = ()) -> None: ...

    def stop_speech(self) -> None: ...

    def show_page(self, url: str | None) -> bool: ...

    def asr_running(self) -> bool: ...

    def listening_changed(self) -> None: ...

    def visible_people(self) -> list[int]: ...

    def person_state(self) -> dict[str, Any]: ...

    def start_audio(self, name: str) -> None: ...

    def stop_audio(self, name: str) -> None: ...

    def audio_clients(self) -> bool:
        """Whether some client streams the microphone (ALAudioDevice subscribed)."""
        ...
