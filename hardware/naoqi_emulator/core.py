"""What the fake NAOqi services need of the emulator that hosts them.

`emulator_services` depends on this protocol, not on `NaoqiEmulator`, so the
services and their host do not import each other: the host imports the services
and satisfies the protocol.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, Protocol


class EmulatorCore(Protocol):
    """The robot state and the operations a fake service reads, writes and calls.

    Attributes are the robot's state as NAOqi would report it; every method is
    thread-safe (the host takes its own lock), since libqi calls services from
    its worker threads.
    """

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
