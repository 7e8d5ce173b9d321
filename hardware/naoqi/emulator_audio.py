"""The emulated robot's remote audio: ALAudioDevice frames pushed to subscribed clients.

`RemoteAudio` is mixed into `NaoqiEmulator`. `start_audio(name)` starts one
streaming thread per client that calls `name.processRemote` with 170 ms int16
buffers at the rate the client asked for, until `stop_audio` or a kill.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from typing import Any, Protocol

import numpy as np

from hardware.naoqi.emulator_people import EmulatedPerson

log = logging.getLogger(__name__)


class _Host(Protocol):
    _lock: threading.RLock
    _session: Any
    _audio: dict[str, threading.Event]
    audio_prefs: dict[str, tuple[int, int]]
    people: dict[int, EmulatedPerson]

    @staticmethod
    def require(condition: bool, message: str) -> None: ...

    def _stream_audio(self, session: Any, name: str, rate: int, stop: threading.Event) -> None: ...


class RemoteAudio:
    """ALAudioDevice's remote-audio streaming (mixed into `NaoqiEmulator`)."""

    def start_audio(self: _Host, name: str) -> None:
        """Call `name.processRemote` with 170 ms int16 buffers until unsubscribed."""
        with self._lock:
            self.require(name in self.audio_prefs, f"call setClientPreferences({name!r}) first")
            if name in self._audio:
                return
            stop = self._audio[name] = threading.Event()
            session = self._session
            rate, _channels = self.audio_prefs[name]
        threading.Thread(
            target=self._stream_audio, args=(session, name, rate, stop), daemon=True
        ).start()

    def stop_audio(self: _Host, name: str) -> None:
        with self._lock:
            stop = self._audio.pop(name, None)
        if stop is not None:
            stop.set()

    def _stream_audio(
        self: _Host, session: Any, name: str, rate: int, stop: threading.Event
    ) -> None:
        samples = round(rate * 0.170)
        t = np.arange(samples) / rate
        rng = np.random.default_rng(0)
        try:
            sink = session.service(name)
        except RuntimeError as exc:
            log.warning("audio client %s unreachable: %s", name, exc)
            return
        start = time.monotonic()
        frame = 0
        while not stop.is_set():
            now = time.time()
            with self._lock:
                speaking = any(p.speaking_until > time.monotonic() for p in self.people.values())
            signal = rng.normal(0.0, 30.0, samples)
            if speaking:
                signal += 8000.0 * np.sin(2 * math.pi * 220.0 * (t + frame * 0.170))
            pcm = np.clip(signal, -32768, 32767).astype("<i2").tobytes()
            try:
                sink.processRemote(1, samples, [int(now), int((now % 1) * 1e6)], pcm)
            except RuntimeError as exc:
                log.info("audio client %s gone: %s", name, exc)
                return
            frame += 1
            stop.wait(max(0.0, start + frame * 0.170 - time.monotonic()))
