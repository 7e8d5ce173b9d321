"""The fake NAOqi services the emulator registers, with NAOqi's names and signatures.

Every method goes through `EmulatorCore.dispatch`, which records the call and
applies the injected faults (hang, slow). Classes are `@qi.multiThreaded()` as on
a real robot, so `stopAll()` interrupts a blocking `say()`. Signals are created
per instance in `__init__`, before `registerService` (a class-level `qi.Signal`
would be shared by every instance).
"""

from __future__ import annotations

import functools
import re
import threading
import time
from collections.abc import Callable
from typing import Any

import qi  # type: ignore[import-untyped]

from hardware.naoqi_emulator.core import EmulatorCore

ANNOTATION = re.compile(r"\^\w+\(([^)]*)\)")
WORD = re.compile(r"[A-Za-z0-9']+")
AUDIO_FRAME_S = 0.170


def api(ret: Any, params: tuple[Any, ...], name: str | None = None) -> Callable[..., Any]:
    """Bind a method with an explicit qi signature, routed through the core's dispatch."""

    def decorate(fn: Callable[..., Any]) -> Callable[..., Any]:
        method = name or fn.__name__

        @functools.wraps(fn)
        def wrapper(self: Service, *args: Any) -> Any:
            return self.core.dispatch(self.NAME, method, fn, self, args)

        return qi.bind(ret, params, methodName=method)(wrapper)

    return decorate


class Service:
    """Base of the fake ALModules: `ping` as every NAOqi module offers it."""

    NAME = ""

    def __init__(self, core: EmulatorCore) -> None:
        self.core = core

    @api(qi.Bool, ())
    def ping(self) -> bool:
        return True


@qi.multiThreaded()
class ALMemory(Service):
    """Key/value store and events: `getData` of an unknown key fails as on NAOqi."""

    NAME = "ALMemory"

    @api(qi.Dynamic, (qi.String,))
    def getData(self, key: str) -> Any:
        return self.core.get_data(key)

    @api(qi.Void, (qi.String, qi.Dynamic))
    def insertData(self, key: str, value: Any) -> None:
        self.core.insert_data(key, value)

    @api(qi.Void, (qi.String, qi.Dynamic))
    def raiseEvent(self, key: str, value: Any) -> None:
        self.core.raise_event(key, value)

    @api(qi.Void, (qi.String,))
    def declareEvent(self, key: str) -> None:
        self.core.insert_data(key, None)

    @api(qi.List(qi.String), (qi.String,))
    def getDataList(self, pattern: str) -> list[str]:
        return self.core.keys_matching(pattern)

    @api(qi.Object, (qi.String,))
    def subscriber(self, key: str) -> Any:
        return self.core.subscriber(key)


class MemorySubscriber:
    """What `ALMemory.subscriber(key)` returns: an object with its own `signal`."""

    def __init__(self) -> None:
        self.signal = qi.Signal("(m)")


@qi.multiThreaded()
class ALTextToSpeech(Service):
    """Plain speech: `say` blocks for the utterance's duration; `stopAll` cuts it short."""

    NAME = "ALTextToSpeech"

    @api(qi.Void, (qi.String,))
    def say(self, text: str) -> None:
        self.core.speak(text)

    @api(qi.Void, ())
    def stopAll(self) -> None:
        self.core.stop_speech()

    @api(qi.Void, (qi.String, qi.Float))
    def setParameter(self, name: str, value: float) -> None:
        self.core.tts_params[name] = float(value)

    @api(qi.Float, (qi.String,))
    def getParameter(self, name: str) -> float:
        return self.core.tts_params.get(name, 0.0)

    @api(qi.Void, (qi.Float,))
    def setVolume(self, volume: float) -> None:
        self.core.tts_params["volume"] = float(volume)

    @api(qi.Float, ())
    def getVolume(self) -> float:
        return self.core.tts_params.get("volume", 1.0)

    @api(qi.Void, (qi.String,))
    def setLanguage(self, language: str) -> None:
        self.core.require(language in self.core.languages, f"language {language} not installed")
        self.core.language = language

    @api(qi.String, ())
    def getLanguage(self) -> str:
        return self.core.language

    @api(qi.List(qi.String), ())
    def getAvailableLanguages(self) -> list[str]:
        return list(self.core.languages)


@qi.multiThreaded()
class ALAnimatedSpeech(Service):
    """Speech with `^start(animation)` annotations; body language must be a known mode."""

    NAME = "ALAnimatedSpeech"

    @api(qi.Void, (qi.String,), name="say")
    def say(self, text: str) -> None:
        self.core.speak(text, animations=ANNOTATION.findall(text))

    @api(qi.Void, (qi.String, qi.Map(qi.String, qi.Dynamic)), name="say")
    def say_configured(self, text: str, configuration: dict[str, Any]) -> None:
        mode = configuration.get("bodyLanguageMode", self.core.body_language)
        self.core.require(
            mode in ("disabled", "random", "contextual"), f"unknown bodyLanguageMode {mode}"
        )
        self.core.speak(text, animations=ANNOTATION.findall(text))

    @api(qi.Void, (qi.String,))
    def setBodyLanguageModeFromStr(self, mode: str) -> None:
        self.core.require(
            mode in ("disabled", "random", "contextual"), f"unknown bodyLanguageMode {mode}"
        )
        self.core.body_language = mode

    @api(qi.String, ())
    def getBodyLanguageModeToStr(self) -> str:
        return self.core.body_language


@qi.multiThreaded()
class ALMotion(Service):
    """Wake-up and rest (rest crouches); no locomotion."""

    NAME = "ALMotion"

    @api(qi.Void, ())
    def wakeUp(self) -> None:
        self.core.awake = True

    @api(qi.Void, ())
    def rest(self) -> None:
        self.core.awake = False
        self.core.posture = "Crouch"

    @api(qi.Bool, ())
    def robotIsWakeUp(self) -> bool:
        return self.core.awake

    @api(qi.Void, ())
    def stopMove(self) -> None:
        return None


@qi.multiThreaded()
class ALRobotPosture(Service):
    """Named postures; `goToPosture` returns False while the robot rests."""

    NAME = "ALRobotPosture"
    POSTURES = ("Stand", "StandInit", "StandZero", "Crouch")

    @api(qi.Bool, (qi.String, qi.Float))
    def goToPosture(self, name: str, speed: float) -> bool:
        self.core.require(name in self.POSTURES, f"unknown posture {name}")
        self.core.require(0.0 < speed <= 1.0, f"speed {speed} outside (0, 1]")
        if not self.core.awake:
            return False
        self.core.posture = name
        return True

    @api(qi.String, ())
    def getPosture(self) -> str:
        return self.core.posture

    @api(qi.List(qi.String), ())
    def getPostureList(self) -> list[str]:
        return list(self.POSTURES)


@qi.multiThreaded()
class ALLeds(Service):
    """LED groups (`GROUPS`); intensities must lie in [0, 1]."""

    NAME = "ALLeds"
    GROUPS = ("FaceLeds", "ChestLeds", "EarLeds", "AllLeds")

    @api(qi.Void, (qi.String, qi.Float, qi.Float, qi.Float, qi.Float))
    def fadeRGB(self, name: str, r: float, g: float, b: float, duration: float) -> None:
        self.core.require(name in self.GROUPS, f"unknown LED group {name}")
        for value in (r, g, b):
            self.core.require(0.0 <= value <= 1.0, f"intensity {value} outside [0, 1]")
        self.core.leds[name] = (r, g, b)

    @api(qi.Void, (qi.String,))
    def reset(self, name: str) -> None:
        self.core.require(name in self.GROUPS, f"unknown LED group {name}")
        self.core.leds[name] = (1.0, 1.0, 1.0)

    @api(qi.List(qi.String), ())
    def listGroups(self) -> list[str]:
        return list(self.GROUPS)


@qi.multiThreaded()
class ALSpeechRecognition(Service):
    """Word spotting on the core's vocabulary, which can change only while ASR is not running."""

    NAME = "ALSpeechRecognition"

    @api(qi.Void, (qi.String,))
    def setLanguage(self, language: str) -> None:
        self.core.require(language in self.core.languages, f"language {language} not installed")
        self.core.asr_language = language

    @api(qi.String, ())
    def getLanguage(self) -> str:
        return self.core.asr_language

    @api(qi.Void, (qi.List(qi.String), qi.Bool))
    def setVocabulary(self, vocabulary: list[str], word_spotting: bool) -> None:
        self.core.require(
            not self.core.asr_running(),
            "setVocabulary: the ASR engine is running; pause it first",
        )
        self.core.asr_vocabulary = [str(v) for v in vocabulary]
        self.core.asr_word_spotting = bool(word_spotting)

    @api(qi.Void, (qi.Bool,))
    def pause(self, paused: bool) -> None:
        self.core.asr_paused = bool(paused)
        self.core.listening_changed()

    @api(qi.Void, (qi.String, qi.Float))
    def setParameter(self, name: str, value: float) -> None:
        self.core.asr_params[name] = float(value)

    @api(qi.Void, (qi.String,))
    def subscribe(self, name: str) -> None:
        self.core.asr_subscribers.add(name)
        self.core.listening_changed()

    @api(qi.Void, (qi.String,))
    def unsubscribe(self, name: str) -> None:
        self.core.require(name in self.core.asr_subscribers, f"{name} is not subscribed")
        self.core.asr_subscribers.discard(name)
        self.core.listening_changed()


@qi.multiThreaded()
class ALAudioDevice(Service):
    """Microphone streaming to remote clients (16 kHz mono or 48 kHz), see `audio`."""

    NAME = "ALAudioDevice"

    @api(qi.Void, (qi.String, qi.Int32, qi.Int32, qi.Int32))
    def setClientPreferences(
        self, name: str, sample_rate: int, channels: int, deinterleaved: int
    ) -> None:
        self.core.require(sample_rate in (16000, 48000), f"sample rate {sample_rate} unsupported")
        self.core.require(sample_rate == 48000 or channels != 0, "16 kHz supports one channel only")
        self.core.audio_prefs[name] = (sample_rate, channels)

    @api(qi.Void, (qi.String,))
    def subscribe(self, name: str) -> None:
        self.core.start_audio(name)

    @api(qi.Void, (qi.String,))
    def unsubscribe(self, name: str) -> None:
        self.core.stop_audio(name)


@qi.multiThreaded()
class ALPeoplePerception(Service):
    """Who is visible (the scripted or simulated people's ids)."""

    NAME = "ALPeoplePerception"

    @api(qi.List(qi.Int32), ())
    def getVisiblePeopleList(self) -> list[int]:
        return self.core.visible_people()

    @api(qi.Void, (qi.Bool,))
    def setMovementDetectionEnabled(self, enabled: bool) -> None:
        return None


@qi.multiThreaded()
class ALFaceCharacteristics(Service):
    """Face analysis: True for a visible person (its values land in ALMemory)."""

    NAME = "ALFaceCharacteristics"

    @api(qi.Bool, (qi.Int32,))
    def analyzeFaceCharacteristics(self, person_id: int) -> bool:
        return person_id in self.core.visible_people()


@qi.multiThreaded()
class ALMood(Service):
    """The state of the person nearest the robot, as ALMood reports it (valence, attention)."""

    NAME = "ALMood"

    @api(qi.Dynamic, ())
    def currentPersonState(self) -> dict[str, Any]:
        return self.core.person_state()


@qi.multiThreaded()
class ALVoiceEmotionAnalysis(Service):
    """Voice emotion events while at least one client is subscribed."""

    NAME = "ALVoiceEmotionAnalysis"

    @api(qi.Void, (qi.String,))
    def subscribe(self, name: str) -> None:
        self.core.voice_subscribers.add(name)

    @api(qi.Void, (qi.String,))
    def unsubscribe(self, name: str) -> None:
        self.core.voice_subscribers.discard(name)


@qi.multiThreaded()
class ALTabletService(Service):
    """The tablet's web view: `showWebview` fetches http(s) pages for real."""

    NAME = "ALTabletService"

    @api(qi.Bool, (qi.String,), name="showWebview")
    def showWebview(self, url: str) -> bool:
        return self.core.show_page(url)

    @api(qi.Bool, ())
    def hideWebview(self) -> bool:
        self.core.show_page(None)
        return True

    @api(qi.String, ())
    def robotIp(self) -> str:
        return "198.18.0.1"

    @api(qi.String, (), name="getWifiStatus")
    def getWifiStatus(self) -> str:
        return "DISCONNECTED" if self.core.tablet_fault == "offline" else "CONNECTED"


@qi.multiThreaded()
class ALAutonomousLife(Service):
    """Autonomous life states (`STATES`); "disabled" also puts the robot to rest."""

    NAME = "ALAutonomousLife"
    STATES = ("solitary", "interactive", "disabled", "safeguard")

    @api(qi.String, ())
    def getState(self) -> str:
        return self.core.life_state

    @api(qi.Void, (qi.String,))
    def setState(self, state: str) -> None:
        self.core.require(state in self.STATES, f"unknown autonomous life state {state}")
        self.core.life_state = state
        if state == "disabled":
            self.core.awake = False
            self.core.posture = "Crouch"


SERVICES: tuple[type[Service], ...] = (
    ALMemory,
    ALTextToSpeech,
    ALAnimatedSpeech,
    ALMotion,
    ALRobotPosture,
    ALLeds,
    ALSpeechRecognition,
    ALAudioDevice,
    ALPeoplePerception,
    ALFaceCharacteristics,
    ALMood,
    ALVoiceEmotionAnalysis,
    ALTabletService,
    ALAutonomousLife,
)


def speech_seconds(text: str, words_per_s: float, speed_percent: float) -> float:
    """How long the fake TTS talks: words at `words_per_s`, scaled by the TTS speed."""
    words = len(WORD.findall(ANNOTATION.sub(" ", text)))
    return words / (words_per_s * speed_percent / 100.0)


class StopToken:
    """One utterance in progress; `stopAll` sets it."""

    def __init__(self) -> None:
        self.event = threading.Event()
        self.started = time.monotonic()
