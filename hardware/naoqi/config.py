"""Settings of the NAOqi backend (`[robot.naoqi]`), validated before anything connects.

Two connection profiles exist: NAOqi 2.5 (`tcp://IP:9559`, no authentication) and
NAOqi 2.9 (`tcps://IP:9503` with a user and a token).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal
from urllib.parse import urlsplit

from hardware.robot import BodyLanguage, RobotConfig
from pepper_app.core.errors import ConfigError
from pepper_app.core.tables import check_range
from pepper_app.policy.vocabulary import TOPICS

QiLogLevel = Literal["silent", "fatal", "error", "warning", "info", "verbose", "debug"]
LifeState = Literal["keep", "disabled", "solitary", "interactive", "safeguard"]

WHERE = "[robot.naoqi]"

# Words worth spotting when the caller asks for free speech but no speech-to-text
# engine is configured (`[listen] engine = "wordspot"`): answers, feelings and the
# conversation topics.
DEFAULT_VOCABULARY: tuple[str, ...] = (
    "yes",
    "no",
    "maybe",
    "hello",
    "goodbye",
    "thank you",
    "i don't know",
    "good",
    "great",
    "wonderful",
    "wow",
    "best",
    "favourite",
    "love",
    "happy",
    "fine",
    "bad",
    "sad",
    "hate",
    "tired",
    "miss",
    "scared",
    "afraid",
    "nervous",
    "annoyed",
    "furious",
    "disgusting",
    "gross",
    "dog",
    "cat",
    "film",
    "book",
    "song",
    "dinner",
    "job",
    *TOPICS,
)


def _check_url(field: str, url: str, schemes: tuple[str, ...]) -> None:
    parts = urlsplit(url)
    try:
        port = parts.port
    except ValueError:
        port = None
    if parts.scheme not in schemes or not parts.hostname or port is None:
        raise ConfigError(
            WHERE, field, url, f"a URL like {schemes[0]}://HOST:PORT (scheme one of {schemes})"
        )


@dataclass(frozen=True)
class NaoqiConfig(RobotConfig):
    """How to reach the robot, how patient to be with it, and how it should speak.

    A robot that does not answer the heartbeat (`ALMemory.ping` every `heartbeat_s`)
    within `heartbeat_timeout_s` counts as lost, as does a closed socket; the
    backend then reconnects with backoff from `reconnect_initial_s` doubling up to
    `reconnect_max_s`. `body_language` other than "contextual" overrides what the
    caller asks for. `autonomous_life` is the state set at connect ("keep" leaves
    it alone); the state found at connect is restored on disconnect. `listen()`
    without a vocabulary streams remote audio into the `[listen]` engine
    (`pepper_app.speech`), or without one spots `listen_vocabulary`.
    `qi_log_level` is libqi's own log level: libqi prints to stdout, so anything
    but "silent" mixes its lines into the output. Every call waits at most
    `call_timeout_s`; subscribing remote audio (at `listen()` and again after each
    reconnection) is retried for up to `audio_subscribe_timeout_s`, as a busy
    robot may miss one call's timeout. A robot restarted under a session serves
    its services before its people perception reports anyone: after a lost link
    the backend reports that perception as starting (the runtime's person-lost
    grace waits for it) until the robot reports someone, or for at most
    `perception_start_max_s` after the new session came up (0: no wait).
    """

    url: str = "tcp://127.0.0.1:9559"
    user: str | None = None
    token: str | None = None
    connect_timeout_s: float = 5.0
    call_timeout_s: float = 3.0
    heartbeat_s: float = 0.5
    heartbeat_timeout_s: float = 1.5
    reconnect_initial_s: float = 0.05
    reconnect_max_s: float = 0.5
    body_language: BodyLanguage = "contextual"
    tts_speed: float = 100.0
    tts_pitch: float = 1.0
    tts_volume: float = 0.8
    language: str = "English"
    word_spotting: bool = True
    listen_vocabulary: tuple[str, ...] = DEFAULT_VOCABULARY
    min_confidence: float = 0.3
    autonomous_life: LifeState = "disabled"
    perception_hz: float = 2.0
    perception_start_max_s: float = 10.0
    audio_listen_url: str | None = None
    audio_sample_rate: int = 16000
    audio_queue_frames: int = 64
    audio_subscribe_timeout_s: float = 10.0
    qi_log_level: QiLogLevel = "silent"

    def validate(self) -> None:
        _check_url("url", self.url, ("tcp", "tcps"))
        if (self.user is None) != (self.token is None):
            raise ConfigError(
                WHERE, "token" if self.token is None else "user", None, "user and token together"
            )
        for name in ("connect_timeout_s", "call_timeout_s", "heartbeat_s", "heartbeat_timeout_s"):
            check_range(WHERE, name, getattr(self, name), 0.01, 600.0)
        check_range(WHERE, "reconnect_initial_s", self.reconnect_initial_s, 0.001, 60.0)
        check_range(WHERE, "reconnect_max_s", self.reconnect_max_s, self.reconnect_initial_s, 600)
        check_range(WHERE, "tts_speed", self.tts_speed, 50.0, 400.0)
        if self.tts_pitch != 0.0:
            check_range(WHERE, "tts_pitch", self.tts_pitch, 1.0, 4.0)
        check_range(WHERE, "tts_volume", self.tts_volume, 0.0, 1.0)
        check_range(WHERE, "min_confidence", self.min_confidence, 0.0, 1.0)
        check_range(WHERE, "perception_hz", self.perception_hz, 0.0, 50.0)
        check_range(WHERE, "perception_start_max_s", self.perception_start_max_s, 0.0, 600.0)
        check_range(WHERE, "audio_queue_frames", self.audio_queue_frames, 1, 100_000)
        check_range(WHERE, "audio_subscribe_timeout_s", self.audio_subscribe_timeout_s, 0.0, 600.0)
        if self.audio_sample_rate not in (16000, 48000):
            raise ConfigError(WHERE, "audio_sample_rate", self.audio_sample_rate, "16000 or 48000")
        if not self.listen_vocabulary or any(not w.strip() for w in self.listen_vocabulary):
            raise ConfigError(
                WHERE, "listen_vocabulary", self.listen_vocabulary, "a list of non-empty phrases"
            )
        if self.audio_listen_url is not None:
            _check_url("audio_listen_url", self.audio_listen_url, ("tcp",))

    @property
    def authenticated(self) -> bool:
        return self.user is not None
