"""Remote audio: ALAudioDevice pushes microphone buffers into a service we register.

ALAudioDevice calls `processRemote(nbOfChannels, nbOfSamplesByChannel, timeStamp,
buffer)` on a service the client registers under its own name. The buffer must be
declared `qi.Buffer`: an untyped parameter receives Python bytes as their repr
string. The robot must be able to reach the client, so the session listens on
`audio_listen_url` (a reachable address, not loopback) before registering.
Frames go into a bounded queue that drops the oldest when the consumer lags.

The sink runs on libqi's threads and never raises back into them: a buffer that
is not what was asked for (not one channel of 16-bit samples, or a length that
disagrees with its sample count) is dropped and counted in `FrameQueue.bad`
(`FrameQueue.first_bad` describes the first).
While the robot hears itself (`muted()` true) frames are counted in
`FrameQueue.muted` and left out, and one `GAP` marks where the stream broke.
"""

from __future__ import annotations

import threading
from collections import deque
from collections.abc import Callable
from typing import Any

import qi  # type: ignore[import-untyped]

SERVICE_NAME = "PepperAppRemoteAudio"
FRONT_CHANNEL = 3
GAP = b""
"""Queued where frames were left out: the consumer drops any half-heard utterance."""


class FrameQueue:
    """Bounded FIFO of PCM frames; when full, the oldest frame is dropped and counted."""

    def __init__(self, capacity: int) -> None:
        self._frames: deque[bytes] = deque(maxlen=capacity)
        self._ready = threading.Condition()
        self.received = 0
        self.dropped = 0
        self.bad = 0
        self.first_bad = ""
        """What the first malformed frame was ("" until one came)."""
        self.muted = 0

    def put(self, frame: bytes) -> None:
        with self._ready:
            if len(self._frames) == self._frames.maxlen:
                self.dropped += 1
            self._frames.append(frame)
            self.received += 1
            self._ready.notify()

    def get(self, timeout_s: float) -> bytes | None:
        with self._ready:
            if not self._frames:
                self._ready.wait(timeout_s)
            return self._frames.popleft() if self._frames else None

    def clear(self) -> None:
        with self._ready:
            self._frames.clear()

    def __len__(self) -> int:
        with self._ready:
            return len(self._frames)


@qi.multiThreaded()
class RemoteAudioSink:
    """The service ALAudioDevice calls; it checks buffers and copies them into the queue."""

    def __init__(self, queue: FrameQueue, muted: Callable[[], bool] = lambda: False) -> None:
        self._queue = queue
        self._muted = muted
        self._gap_marked = False
        self._lock = threading.Lock()

    @qi.bind(qi.Void, (qi.Int32, qi.Int32, qi.Dynamic, qi.Buffer))
    def processRemote(self, channels: int, samples: int, timestamp: Any, buffer: Any) -> None:
        try:
            pcm = bytes(buffer)
        except (TypeError, ValueError):
            pcm = b""
        with self._lock:
            if channels != 1 or samples <= 0 or len(pcm) != 2 * samples:
                if not self._queue.bad:
                    self._queue.first_bad = (
                        f"the first: {channels} channel(s), {samples} samples in {len(pcm)} bytes"
                    )
                self._queue.bad += 1
                return
            if self._muted():
                self._queue.muted += 1
                if not self._gap_marked:
                    self._gap_marked = True
                    self._queue.put(GAP)
                return
            self._gap_marked = False
            self._queue.put(pcm)
