"""The recogniser seam shared by every engine.

PCM everywhere in this package is 16 kHz, 16-bit little-endian, mono (`SAMPLE_RATE`).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

SAMPLE_RATE = 16000
BYTES_PER_SAMPLE = 2


@dataclass(frozen=True)
class Transcript:
    """What an engine heard in one utterance: words, confidence in [0, 1], engine name."""

    text: str
    confidence: float
    engine: str


class Recogniser(ABC):
    """One utterance at a time: `start()`, any number of `feed()`, then `finish()`.

    Not thread-safe: one thread (the listening thread, or the caller of
    `transcribe`) owns an instance.
    """

    engine: str = ""
    speculative: bool = False
    """Whether `finish()` decodes the whole utterance at once, so that decoding it
    early (`decode_pcm`, while the endpointer is still making sure the person has
    stopped) saves the person time; streaming engines, whose `finish()` is cheap,
    leave it False."""

    @abstractmethod
    def start(self) -> None:
        """Begin a new utterance, forgetting any unfinished one."""

    @abstractmethod
    def feed(self, pcm: bytes) -> None:
        """Add PCM of the current utterance (any whole number of samples)."""

    def partial(self) -> str:
        """The best hypothesis so far ("" when the engine decodes only at the end)."""
        return ""

    @abstractmethod
    def finish(self) -> Transcript:
        """End the utterance and return its transcript (text "" when nothing was heard)."""

    def decode_pcm(self, pcm: bytes) -> Transcript:
        """This audio's transcript, leaving the utterance being fed untouched.

        Raises:
            NotImplementedError: the engine is not `speculative`.
        """
        raise NotImplementedError(f"{self.engine or type(self).__name__} decodes only at finish()")

    def transcribe(self, pcm: bytes) -> Transcript:
        """A whole utterance at once."""
        self.start()
        self.feed(pcm)
        return self.finish()
