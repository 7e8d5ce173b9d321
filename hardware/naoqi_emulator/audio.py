"""The emulated robot's remote audio: ALAudioDevice frames pushed to subscribed clients.

`RemoteAudio` is a component of `NaoqiEmulator`, constructed with its
`EmulatorCore`. `start_audio(name)` starts one
streaming thread per client that calls `name.processRemote` with 170 ms int16
buffers of the emulator's `Microphone` (speech over room noise, see
`voice`) at the rate the client asked for, one buffer per 170 ms /
`speed` of wall time, until `stop_audio` or a kill. A client subscribing or
leaving tells the backing whether the robot listens (on the notifier thread,
never inside the call).

A subscription outlives its client: when a client's session goes away without
unsubscribing (it lost the link to a hung robot), its name stays subscribed
and a second `subscribe` of that name fails until it is unsubscribed, so a
client that comes back must unsubscribe its stale name first.

`malform(count, every)` makes the robot send malformed buffers, as a misconfigured
ALAudioDevice would: every `every`-th frame (the others good) declares one sample
more than its buffer holds, until `count` of them have gone out (counted in
`malformed_sent`).
"""

from __future__ import annotations

import logging
import math
import threading
import time
from typing import Any

import numpy as np

from hardware.naoqi_emulator.core import EmulatorCore
from pepper_app.speech.types import SAMPLE_RATE

log = logging.getLogger(__name__)

FRAME_S = 0.170


class RemoteAudio:
    """ALAudioDevice's remote-audio streaming, one thread per subscribed client.

    A component of `NaoqiEmulator`, constructed with its `EmulatorCore`; its
    subscriptions are guarded by the core's lock (`core.lock`), which also guards
    the client preferences (`core.audio_prefs`) it reads.
    """

    def __init__(self, core: EmulatorCore) -> None:
        self.core = core
        self._streams: dict[str, threading.Event] = {}
        self._malform_left = 0
        self._malform_every = 1
        self._since_malformed = 0
        self.malformed_sent = 0
        """Malformed frames sent so far (to any client)."""

    def malform(self, count: int, every: int = 1) -> None:
        """Send the next `count` malformed frames, one in every `every` (the rest good).

        A malformed frame declares one sample more than its buffer holds (its
        length disagrees with its sample count).
        """
        if count < 0 or every < 1:
            raise ValueError(f"malform({count}, every={every}): expected count >= 0, every >= 1")
        with self.core.lock:
            self._malform_left, self._malform_every, self._since_malformed = count, every, 0

    def _malformed_now(self) -> bool:
        """Whether the frame going out now is to be malformed (and count it)."""
        with self.core.lock:
            if not self._malform_left:
                return False
            self._since_malformed += 1
            if self._since_malformed < self._malform_every:
                return False
            self._since_malformed = 0
            self._malform_left -= 1
            self.malformed_sent += 1
            return True

    def start_audio(self, name: str) -> None:
        """Call `name.processRemote` with 170 ms int16 buffers until unsubscribed.

        Raises:
            RuntimeError: no client preferences for `name`, `name` is already
                subscribed (a stale subscription included), or the session is
                closing (`kill` under way), as the call's error.
        """
        with self.core.lock:
            self.core.require(
                name in self.core.audio_prefs, f"call setClientPreferences({name!r}) first"
            )
            self.core.require(
                name not in self._streams, f"ALAudioDevice::subscribe: {name} is already subscribed"
            )
            session = self.core.session
            # A subscribe that lands while the robot is being killed has no session to
            # reach the client through: it fails, as the call to a dying NAOqi would.
            self.core.require(session is not None, "ALAudioDevice::subscribe: NAOqi is stopping")
            stop = self._streams[name] = threading.Event()
            rate, _channels = self.core.audio_prefs[name]
        threading.Thread(
            target=self._stream_audio, args=(session, name, rate, stop), daemon=True
        ).start()
        self.core.listening_changed()

    def stop_audio(self, name: str) -> None:
        """End `name`'s subscription (a stale one included); a name not subscribed is a no-op."""
        with self.core.lock:
            stop = self._streams.pop(name, None)
        if stop is not None:
            stop.set()
            self.core.listening_changed()

    def stop_all(self) -> None:
        """End every subscription (the robot is killed): the streaming threads stop."""
        with self.core.lock:
            streams, self._streams = list(self._streams.values()), {}
        for stop in streams:
            stop.set()

    def audio_clients(self) -> bool:
        """Whether some client streams the microphone (ALAudioDevice subscribed).

        Read without the core's lock (a dict's truth is atomic): speech and the
        people call it on every utterance and must not queue behind a service call.
        """
        return bool(self._streams)

    def _stream_audio(self, session: Any, name: str, rate: int, stop: threading.Event) -> None:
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
            pcm = self.core.microphone.frame(samples)
            if rate != SAMPLE_RATE:
                from scipy.signal import resample_poly

                wave = resample_poly(np.frombuffer(pcm, "<i2"), rate // g, SAMPLE_RATE // g)
                pcm = np.clip(wave, -32768, 32767).astype("<i2").tobytes()
            declared = len(pcm) // 2 + (1 if self._malformed_now() else 0)
            try:
                sink.processRemote(1, declared, [int(now), int((now % 1) * 1e6)], pcm)
            except RuntimeError as exc:
                log.info("audio client %s gone (its subscription stays): %s", name, exc)
                return
            frame += 1
            stop.wait(max(0.0, start + frame * FRAME_S / self.core.speed - time.monotonic()))
