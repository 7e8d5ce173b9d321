"""The emulated robot's remote audio: ALAudioDevice frames pushed to subscribed clients.

`RemoteAudio` is mixed into `NaoqiEmulator`. `start_audio(name)` starts one
streaming thread per client that calls `name.processRemote` with 170 ms int16
buffers of the emulator's `Microphone` (speech over room noise, see
`emulator_voice`) at the rate the client asked for, one buffer per 170 ms /
`speed` of wall time, until `stop_audio` or a kill. A client subscribing or
leaving tells the backing whether the robot listens (on the notifier thread,
never inside the call).

A subscription outlives its client: when a client's session goes away without
unsubscribing (it lost the link to a hung robot), its name stays subscribed
and a second `subscribe` of that name fails until it is unsubscribed, so a
client that comes back must unsubscribe its stale name first.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from typing import Any, Protocol

import numpy as np

from hardware.naoqi_emulator.people import EmulatedPerson
from hardware.naoqi_emulator.voice import Microphone
from pepper_app.speech.types import SAMPLE_RATE

log = logging.getLogger(__name__)

FRAME_S = 0.170


class _Host(Protocol):
    _lock: threading.RLock
    _session: Any
    _audio: dict[str, threading.Event]
    audio_prefs: dict[str, tuple[int, int]]
    people: dict[int, EmulatedPerson]
    microphone: Microphone
    speed: float

    @staticmethod
    def require(condition: bool, message: str) -> None: ...

    def listening_changed(self) -> None: ...

    def audio_clients(self) -> bool: ...

    def _stream_audio(self, session: Any, name: str, rate: int, stop: threading.Event) -> None: ...


class RemoteAudio:
    """ALAudioDevice's remote-audio streaming (mixed into `NaoqiEmulator`)."""

    def start_audio(self: _Host, name: str) -> None:
        """Call `name.processRemote` with 170 ms int16 buffers until unsubscribed.

        Raises:
            RuntimeError: no client preferences for `name`, or `name` is already
                subscribed (a stale subscription included), as the call's error.
        """
        with self._lock:
            self.require(name in self.audio_prefs, f"call setClientPreferences({name!r}) first")
            self.require(
                name not in self._audio, f"ALAudioDevice::subscribe: {name} is already subscribed"
            )
            stop = self._audio[name] = threading.Event()
            session = self._session
            rate, _channels = self.audio_prefs[name]
        threading.Thread(
            target=self._stream_audio, args=(session, name, rate, stop), daemon=True
        ).start()
        self.listening_changed()

    def stop_audio(self: _Host, name: str) -> None:
        """End `name`'s subscription (a stale one included); a name not subscribed is a no-op."""
        with self._lock:
            stop = self._audio.pop(name, None)
        if stop is not None:
            stop.set()
            self.listening_changed()

    def audio_clients(self: _Host) -> bool:
        """Whether some client streams the microphone (ALAudioDevice subscribed).

        Read without the emulator's lock (a dict's truth is atomic): speech and the
        people call it on every utterance and must not queue behind a service call.
        """
        return bool(self._audio)

    def _stream_audio(
        self: _Host, session: Any, name: str, rate: int, stop: threading.Event
    ) -> None:
        samples = round(SAMPLE_RATE * FRAME_S)
        g = math.gcd(rate, SAMPLE_RATE)
        try:
            sink = session.service(name)
        except RuntimeError as exc:
            log.warning("audio client %s unreachable: %s", name, exc)
            return
        start = time.monotonic()
        frame = 0
        while not stop.is_set():
            now = time.time()
            pcm = self.microphone.frame(samples)
            if rate != SAMPLE_RATE:
                from scipy.signal import resample_poly

                wave = resample_poly(np.frombuffer(pcm, "<i2"), rate // g, SAMPLE_RATE // g)
                pcm = np.clip(wave, -32768, 32767).astype("<i2").tobytes()
            try:
                sink.processRemote(1, len(pcm) // 2, [int(now), int((now % 1) * 1e6)], pcm)
            except RuntimeError as exc:
                log.info("audio client %s gone (its subscription stays): %s", name, exc)
                return
            frame += 1
            stop.wait(max(0.0, start + frame * FRAME_S / self.speed - time.monotonic()))
