"""The emulator speaks NAOqi: names, signatures, payload shapes, seen through raw libqi."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from typing import Any

import pytest
import qi  # type: ignore[import-untyped]

from hardware.naoqi_emulator.emulator import NaoqiEmulator

ALL = (
    "ALMemory",
    "ALTextToSpeech",
    "ALAnimatedSpeech",
    "ALMotion",
    "ALRobotPosture",
    "ALLeds",
    "ALSpeechRecognition",
    "ALAudioDevice",
    "ALPeoplePerception",
    "ALFaceCharacteristics",
    "ALMood",
    "ALVoiceEmotionAnalysis",
    "ALTabletService",
    "ALAutonomousLife",
)


@pytest.fixture
def client(emulator: NaoqiEmulator) -> Iterator[Any]:
    session = qi.Session()
    session.connect(emulator.url)
    yield session
    session.close()


def test_serves_every_service_on_a_free_loopback_port(emulator: NaoqiEmulator, client: Any) -> None:
    assert emulator.url.startswith("tcp://127.0.0.1:") and emulator.port > 0
    names = {info["name"] for info in client.services()}
    assert set(ALL) <= names


def test_get_data_raises_on_a_missing_key_and_insert_data_sets_it(client: Any) -> None:
    memory = client.service("ALMemory")
    with pytest.raises(RuntimeError, match="not found"):
        memory.getData("Nobody/Knows")
    memory.insertData("Some/Key", [1, "two", 3.0])
    assert memory.getData("Some/Key") == [1, "two", 3.0]


def test_each_subscriber_signal_is_its_own(client: Any) -> None:
    memory = client.service("ALMemory")
    a, b = memory.subscriber("Key/A"), memory.subscriber("Key/B")
    got_a: list[Any] = []
    got_b: list[Any] = []
    a.signal.connect(got_a.append)
    b.signal.connect(got_b.append)
    memory.raiseEvent("Key/A", "for a")
    deadline = time.monotonic() + 5
    while not got_a and time.monotonic() < deadline:
        time.sleep(0.005)
    assert got_a == ["for a"] and got_b == []


def test_stop_all_interrupts_a_blocking_say(emulator: NaoqiEmulator, client: Any) -> None:
    tts = client.service("ALTextToSpeech")
    words = " ".join(["word"] * 400)
    future = tts.say(words, _async=True)
    while not emulator.speaking:
        time.sleep(0.005)
    tts.stopAll()
    future.value(5000)
    assert words not in emulator.said


def test_set_vocabulary_refuses_a_running_engine(client: Any) -> None:
    asr = client.service("ALSpeechRecognition")
    asr.subscribe("test")
    with pytest.raises(RuntimeError, match="pause it first"):
        asr.setVocabulary(["yes"], False)
    asr.pause(True)
    asr.setVocabulary(["yes"], False)


def test_word_spotting_payload_is_phrase_then_confidence(
    emulator: NaoqiEmulator, client: Any
) -> None:
    memory, asr = client.service("ALMemory"), client.service("ALSpeechRecognition")
    sub = memory.subscriber("WordRecognized")
    got: list[Any] = []
    sub.signal.connect(got.append)
    asr.pause(True)
    asr.setVocabulary(["music", "travel"], True)
    asr.subscribe("test")
    asr.pause(False)
    assert not emulator.person_says("nothing to spot here")
    assert emulator.person_says("I really like music", confidence=0.7)
    while not got:
        time.sleep(0.005)
    assert got == [["<...> music <...>", 0.7]]


def test_calls_are_recorded_in_order_with_arguments(emulator: NaoqiEmulator, client: Any) -> None:
    client.service("ALMotion").wakeUp()
    client.service("ALRobotPosture").goToPosture("Stand", 0.4)
    client.service("ALLeds").fadeRGB("FaceLeds", 0.1, 0.2, 0.3, 0.0)
    calls = [(c.service, c.method, c.args) for c in emulator.calls()]
    assert calls == [
        ("ALMotion", "wakeUp", ()),
        ("ALRobotPosture", "goToPosture", ("Stand", pytest.approx(0.4))),
        ("ALLeds", "fadeRGB", ("FaceLeds", *[pytest.approx(v) for v in (0.1, 0.2, 0.3)], 0.0)),
    ]
    times = [c.t for c in emulator.calls()]
    assert times == sorted(times)


def test_posture_needs_a_wake_robot(client: Any) -> None:
    posture, motion = client.service("ALRobotPosture"), client.service("ALMotion")
    assert posture.goToPosture("Stand", 0.5) is False
    motion.wakeUp()
    assert posture.goToPosture("Stand", 0.5) is True
    assert posture.getPosture() == "Stand"


def test_hang_holds_calls_until_resume(emulator: NaoqiEmulator, client: Any) -> None:
    memory = client.service("ALMemory")
    emulator.hang()
    future = memory.ping(_async=True)
    with pytest.raises(RuntimeError, match="timeout"):
        future.value(200)
    emulator.resume()
    assert future.value(5000) is True


def test_kill_disconnects_and_restart_serves_the_same_port(emulator: NaoqiEmulator) -> None:
    session = qi.Session()
    session.connect(emulator.url)
    gone = threading.Event()
    session.disconnected.connect(lambda _reason: gone.set())
    port = emulator.port
    emulator.kill()
    assert gone.wait(5)
    emulator.restart()
    again = qi.Session()
    again.connect(f"tcp://127.0.0.1:{port}")
    assert again.service("ALMemory").ping() is True
    again.close()


def test_unregister_removes_a_service(emulator: NaoqiEmulator, client: Any) -> None:
    emulator.unregister("ALTabletService")
    assert "ALTabletService" not in {i["name"] for i in client.services()}


def test_remote_audio_sends_170_ms_int16_buffers(emulator: NaoqiEmulator, client: Any) -> None:
    frames: list[tuple[int, int, bytes]] = []

    class Sink:
        @qi.bind(qi.Void, (qi.Int32, qi.Int32, qi.Dynamic, qi.Buffer))
        def processRemote(self, channels: int, samples: int, _ts: Any, buffer: Any) -> None:
            frames.append((channels, samples, bytes(buffer)))

    sink = Sink()
    client.registerService("TestSink", sink)
    audio = client.service("ALAudioDevice")
    audio.setClientPreferences("TestSink", 16000, 3, 0)
    audio.subscribe("TestSink")
    deadline = time.monotonic() + 5
    while len(frames) < 2 and time.monotonic() < deadline:
        time.sleep(0.01)
    audio.unsubscribe("TestSink")
    channels, samples, pcm = frames[0]
    assert (channels, samples) == (1, 2720)
    assert isinstance(pcm, bytes) and len(pcm) == 2 * 2720


def test_omitted_services_are_absent() -> None:
    with NaoqiEmulator(omit=("ALTabletService", "ALMood")) as emu:
        session = qi.Session()
        session.connect(emu.url)
        names = {i["name"] for i in session.services()}
        session.close()
    assert "ALTabletService" not in names and "ALMood" not in names and "ALMemory" in names


def test_register_serves_an_unregistered_service_again(
    emulator: NaoqiEmulator, client: Any
) -> None:
    emulator.unregister("ALMood")
    with pytest.raises(ValueError, match="cannot register 'ALMemory'"):
        emulator.register("ALMemory")  # already served
    emulator.register("ALMood")
    assert client.service("ALMood").ping() is True


def test_a_kill_ends_every_audio_subscription(emulator: NaoqiEmulator) -> None:
    emulator.audio_prefs["Client"] = (16000, 3)
    emulator.start_audio("Client")  # the client is not reachable: its stream ends at once
    assert emulator.audio_clients()
    emulator.kill()
    assert not emulator.audio_clients() and not emulator.running
    emulator.restart()
    emulator.start_audio("Client")  # not stale: the kill ended the subscription
    emulator.stop_audio("Client")


def test_a_subscribe_that_lands_after_a_kill_fails_and_streams_nothing(
    emulator: NaoqiEmulator,
) -> None:
    """A subscribe in flight when NAOqi dies: the call fails; no thread reaches a closed session."""
    emulator.audio_prefs["Client"] = (16000, 3)
    emulator.kill()
    with pytest.raises(RuntimeError, match="NAOqi is stopping"):
        emulator.start_audio("Client")
    assert not emulator.audio_clients()
    emulator.restart()
    emulator.start_audio("Client")  # the failed call left no stale subscription
    emulator.stop_audio("Client")


def test_slow_delays_every_call_until_set_back_to_zero(
    emulator: NaoqiEmulator, client: Any
) -> None:
    memory = client.service("ALMemory")
    emulator.slow(0.3)
    started = time.monotonic()
    assert memory.ping() is True
    assert time.monotonic() - started >= 0.3
    emulator.slow(0)
    assert emulator.faults.answer(lambda _obj: 7, None, ()) == 7


def test_each_component_is_built_on_the_emulator_as_its_core(emulator: NaoqiEmulator) -> None:
    for component in (emulator.directory, emulator.faults, emulator.people, emulator.audio):
        assert component.core is emulator
    emulator.person_arrives(4, 0.8)
    assert emulator.people.present[4].distance == 0.8
    assert emulator.visible_people() == [4]
