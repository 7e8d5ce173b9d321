"""NaoqiRobot against the emulator over real libqi: a conversation, call order, capabilities."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import Any

import pytest

from hardware.errors import RobotNotConnected, RobotServiceMissing
from hardware.naoqi.robot import NaoqiRobot
from hardware.naoqi_emulator.emulator import NaoqiEmulator
from pepper_app.core.clock import WallClock
from pepper_app.core.events import (
    ConnectionChanged,
    Heard,
    PersonArrived,
    PersonLeft,
    RobotAffect,
    SamRating,
    SpeechDone,
    TabletInput,
)


def test_a_whole_conversation_turns_into_typed_events(
    emulator: NaoqiEmulator, robot: NaoqiRobot, log: Any
) -> None:
    assert robot.is_connected and robot.backend == "naoqi"
    emulator.person_arrives(7, distance=1.4)
    arrived = log.wait_event(PersonArrived)[0]
    assert (arrived.person_id, arrived.distance_m) == ("7", pytest.approx(1.4))

    robot.say("Hello! What do you like to talk about?")
    done = log.wait_event(SpeechDone)[0]
    assert done.text == "Hello! What do you like to talk about?" and not done.interrupted
    assert emulator.said == ["Hello! What do you like to talk about?"]

    robot.listen(["music", "travel"])
    emulator.person_says("I love music", confidence=0.9, person_id=7)
    heard = log.wait_event(Heard)[0]
    assert (heard.text, heard.confidence, heard.person_id) == ("music", 0.9, "7")

    emulator.set_expression(7, [0.05, 0.9, 0.05, 0.0, 0.0])
    log.wait_for(
        lambda: any(e.affect.emotion == "joy" for e in log.of(RobotAffect)), "a joyful reading"
    )
    emulator.voice_emotion([1, 0, 8, 0, 0], excitement=7)
    log.wait_for(
        lambda: any(e.affect.arousal > 0.3 for e in log.of(RobotAffect)), "an aroused voice"
    )
    robot.stop_listening()
    emulator.person_leaves(7)
    assert log.wait_event(PersonLeft)[0].person_id == "7"


def test_low_confidence_and_unsolicited_words_are_ignored(
    emulator: NaoqiEmulator, robot: NaoqiRobot, log: Any
) -> None:
    emulator.person_says("music")  # not listening yet
    robot.listen(["music", "yes"])
    emulator.person_says("music", confidence=0.1)
    emulator.person_says("yes", confidence=0.8)
    log.wait_event(Heard)
    assert [h.text for h in log.of(Heard)] == ["yes"]


def test_wake_up_comes_before_any_movement(emulator: NaoqiEmulator, robot: NaoqiRobot) -> None:
    emulator.clear_calls()
    robot.go_to_posture("StandInit", speed=0.3)
    robot.gesture("hey")
    calls = [(c.service, c.method, c.args) for c in emulator.calls() if c.service != "ALMemory"]
    wake = calls.index(("ALMotion", "wakeUp", ()))
    posture = next(i for i, c in enumerate(calls) if c[1] == "goToPosture")
    assert wake < posture
    assert calls[posture][2] == ("StandInit", pytest.approx(0.3))


def test_vocabulary_is_set_while_the_engine_is_paused(
    emulator: NaoqiEmulator, robot: NaoqiRobot
) -> None:
    robot.listen(["yes", "no"])
    robot.listen(["music", "sports"])  # change while listening
    asr = [(c.method, c.args) for c in emulator.calls("ALSpeechRecognition")]
    paused = False
    for method, args in asr:
        if method == "pause":
            paused = bool(args[0])
        if method == "setVocabulary":
            assert paused, f"setVocabulary{args} while running: {asr}"
    assert ("setVocabulary", (["music", "sports"], True)) in asr
    assert asr.count(("subscribe", ("PepperApp",))) == 1
    assert asr[-1] == ("pause", (False,))


def test_speech_uses_animated_speech_and_the_tts_parameters(
    emulator: NaoqiEmulator, robot: NaoqiRobot, log: Any
) -> None:
    robot.say("one", body_language="random")
    robot.say("two", animated=False)
    log.wait_event(SpeechDone, 2)
    animated = emulator.calls("ALAnimatedSpeech", "say")
    assert animated[0].args == ("one", {"bodyLanguageMode": "random"})
    assert [c.args for c in emulator.calls("ALTextToSpeech", "say")] == [("two",)]
    params = {c.args[0]: c.args[1] for c in emulator.calls("ALTextToSpeech", "setParameter")}
    assert params == {"speed": 100.0, "pitchShift": 1.0}
    assert emulator.calls("ALTextToSpeech", "setVolume")[0].args == (pytest.approx(0.8),)


def test_stop_interrupts_speech(emulator: NaoqiEmulator, robot: NaoqiRobot, log: Any) -> None:
    robot.say(" ".join(["blah"] * 500))
    log.wait_for(lambda: emulator.speaking, "speech to start")
    robot.stop()
    done = log.wait_event(SpeechDone)[0]
    assert done.interrupted and not robot.is_speaking()
    assert emulator.calls("ALTextToSpeech", "stopAll")


def test_leds_and_tablet(emulator: NaoqiEmulator, robot: NaoqiRobot, log: Any) -> None:
    robot.set_leds("ChestLeds", (0.0, 0.5, 1.0), duration_s=0.0)
    robot.show_tablet("http://198.18.0.1/apps/sam/index.html")
    log.wait_for(lambda: "ChestLeds" in emulator.leds, "the LED fade")
    assert emulator.leds["ChestLeds"] == pytest.approx((0.0, 0.5, 1.0))
    assert emulator.tablet_url == "http://198.18.0.1/apps/sam/index.html"
    robot.hide_tablet()
    assert emulator.tablet_url is None
    with pytest.raises(ValueError, match="LED group"):
        robot.set_leds("KneeLeds", (1.0, 1.0, 1.0))
    with pytest.raises(ValueError, match="gesture"):
        robot.gesture("moonwalk")


def test_tablet_page_events_become_typed_events(
    emulator: NaoqiEmulator, robot: NaoqiRobot, log: Any
) -> None:
    emulator.raise_event("PepperApp/TabletInput", ["topic", "music"])
    emulator.raise_event("PepperApp/SelfReport", ["7", 8, 3])
    emulator.raise_event("PepperApp/SelfReport", ["7", 12, 3])  # outside 1..9: dropped
    log.wait_event(SamRating)
    log.wait_event(TabletInput)
    assert log.of(TabletInput)[0].value == "music"
    assert [(r.valence, r.arousal) for r in log.of(SamRating)] == [(8, 3)]


def test_disconnect_leaves_the_robot_safe(emulator: NaoqiEmulator, make_config: Any) -> None:
    emulator.life_state = "interactive"
    robot = NaoqiRobot(make_config(emulator.url), WallClock())
    robot.connect()
    assert emulator.life_state == "disabled"
    robot.listen(["yes"])
    robot.set_leds("FaceLeds", (1.0, 0.0, 0.0))
    robot.say(" ".join(["long"] * 500))
    robot.disconnect()
    assert not robot.is_connected and not emulator.speaking
    assert emulator.life_state == "interactive"
    assert emulator.calls("ALTextToSpeech", "stopAll")
    assert {c.args[0] for c in emulator.calls("ALLeds", "reset")} == {
        "FaceLeds",
        "ChestLeds",
        "EarLeds",
    }
    assert not emulator.asr_subscribers
    events = robot.poll_events()
    assert any(isinstance(e, SpeechDone) and e.interrupted for e in events)
    assert isinstance(events[-1], ConnectionChanged) and not events[-1].connected


def test_a_say_that_starts_after_the_disconnects_stop_is_stopped_too(
    emulator: NaoqiEmulator, make_config: Any, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The say is sent asynchronously: the robot may run it after disconnect's stopAll."""
    started: list[str] = []
    speak = emulator.speak

    def late(text: str, animations: Sequence[str] = ()) -> None:
        time.sleep(0.3)
        started.append(text)
        speak(text, animations)

    monkeypatch.setattr(emulator, "speak", late)
    robot = NaoqiRobot(make_config(emulator.url), WallClock())
    robot.connect()
    robot.say(" ".join(["long"] * 500))
    robot.disconnect()
    time.sleep(0.5)
    assert started and not emulator.speaking


def test_missing_optional_services_lower_capabilities(
    make_config: Any, event_log: Callable[[NaoqiRobot], Any]
) -> None:
    omit = (
        "ALTabletService",
        "ALAnimatedSpeech",
        "ALMood",
        "ALFaceCharacteristics",
        "ALVoiceEmotionAnalysis",
        "ALLeds",
    )
    with NaoqiEmulator(omit=omit, speed=20.0) as emu:
        robot = NaoqiRobot(make_config(emu.url), WallClock())
        robot.connect()
        caps = robot.capabilities
        assert not caps.tablet and not caps.animated_speech and not caps.robot_affect
        assert not caps.leds and caps.speech and caps.speech_recognition and caps.motion
        robot.set_leds("FaceLeds", (0.0, 1.0, 0.0))  # skipped, not a crash
        with pytest.raises(RobotServiceMissing, match="ALTabletService"):
            robot.show_tablet("http://example.invalid/")
        robot.say("plain speech")
        log = event_log(robot)
        log.wait_event(SpeechDone)
        assert emu.calls("ALTextToSpeech", "say")[0].args == ("plain speech",)
        robot.disconnect()


def test_a_service_vanishing_mid_session_lowers_the_capability(
    emulator: NaoqiEmulator, robot: NaoqiRobot, log: Any
) -> None:
    assert robot.capabilities.tablet
    emulator.unregister("ALTabletService")
    log.wait_for(lambda: not robot.capabilities.tablet, "the tablet capability to drop")
    with pytest.raises(RobotServiceMissing):
        robot.show_tablet("http://example.invalid/")
    robot.say("still talking")
    log.wait_event(SpeechDone)


def test_calls_before_connect_raise_not_connected(make_config: Any) -> None:
    robot = NaoqiRobot(make_config("tcp://127.0.0.1:9"), WallClock())
    assert not robot.is_connected
    with pytest.raises(RobotNotConnected):
        robot.say("hello")
    with pytest.raises(RobotNotConnected):
        robot.listen(["yes"])


def test_unreachable_robot_gives_a_clear_error(make_config: Any) -> None:
    robot = NaoqiRobot(make_config("tcp://127.0.0.1:9"), WallClock())
    with pytest.raises(RobotNotConnected, match=r"tcp://127.0.0.1:9.*9559"):
        robot.connect(timeout_s=1.0)
    assert not robot.is_connected


def test_a_robot_can_connect_again_after_disconnect(
    emulator: NaoqiEmulator, make_config: Any, event_log: Any
) -> None:
    robot = NaoqiRobot(make_config(emulator.url), WallClock())
    robot.connect()
    robot.disconnect()
    robot.connect()
    log = event_log(robot)
    emulator.person_arrives(9)
    assert log.wait_event(PersonArrived)[0].person_id == "9"
    robot.say("again")
    log.wait_event(SpeechDone)
    robot.disconnect()


def test_an_arrival_while_a_session_is_being_prepared_is_not_missed(
    emulator: NaoqiEmulator, make_config: Any, event_log: Any
) -> None:
    """A person who arrives after the robot's catch-up query (who is already there?)
    but before the session counts as connected: their JustArrived must still come
    through, on the first connection and after a reconnection."""
    robot = NaoqiRobot(make_config(emulator.url), WallClock())
    arrivals = iter([11, 12])
    robot.connection.on_session(lambda _session: emulator.person_arrives(next(arrivals)))
    robot.connect()
    log = event_log(robot)
    try:
        assert log.wait_event(PersonArrived)[0].person_id == "11"
        emulator.kill()
        log.wait_for(lambda: not robot.is_connected, "the loss to be noticed")
        emulator.restart()
        log.wait_event(PersonArrived, count=2)
        assert [e.person_id for e in log.of(PersonArrived)] == ["11", "12"]
    finally:
        robot.disconnect()
