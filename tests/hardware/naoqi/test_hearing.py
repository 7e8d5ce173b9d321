"""Free speech end to end over libqi: the emulator's person speaks (espeak-ng), the
backend hears it through processRemote -> self-hearing gate -> endpointer -> the default
`[listen]` engine (Whisper tiny.en where faster-whisper is installed, else pocketsphinx)."""

from __future__ import annotations

import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import pytest

from hardware.naoqi.robot import NaoqiRobot
from hardware.naoqi_emulator.emulator import NaoqiEmulator
from hardware.naoqi_emulator.sim_backing import SimBacking
from pepper_app.core.clock import WallClock
from pepper_app.core.events import Heard, HeardPartial
from pepper_app.core.observations import VoiceObservation
from pepper_app.record.store import SessionStore
from pepper_app.session.app_config import load_config
from pepper_app.session.assembly import NO_RECORD, LaunchOptions, run_session
from pepper_app.speech import synth
from pepper_app.speech.config import ListenConfig
from pepper_app.speech.wer import word_error_rate

pytestmark = pytest.mark.skipif(
    not synth.available(), reason="espeak-ng is not installed (apt-get install espeak-ng)"
)

# Bound on the word error rate over the sentences below, end to end (synthetic speech
# in the default voice over the emulator's room noise, the default engine).
WER_BOUND = 0.35
SENTENCES = (
    "I went to the coast last summer.",
    "My colleagues threw me a surprise party, it was great!",
)
SPEED = 3.0


@pytest.fixture(scope="module")
def lm_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from pepper_app.session.listening import domain_texts
    from pepper_app.speech.ngram_lm import build_lm

    out = tmp_path_factory.mktemp("lm")
    build_lm(domain_texts(), out)
    return out


@pytest.fixture
def hearing_robot(lm_dir: Path, make_config: Any) -> Any:
    emulator = NaoqiEmulator(speed=SPEED).start()
    robot = NaoqiRobot(
        make_config(emulator.url, min_confidence=0.0),
        WallClock(),
        listen=ListenConfig(lm_dir=lm_dir),
    )
    robot.connect()
    emulator.person_arrives(1)
    yield emulator, robot
    robot.disconnect()
    emulator.stop()


def test_the_persons_sentences_come_back_as_transcripts(hearing_robot: Any, event_log: Any) -> None:
    emulator, robot = hearing_robot
    log = event_log(robot)
    robot.listen(None)
    pairs = []
    for count, sentence in enumerate(SENTENCES, 1):
        emulator.person_says(sentence, person_id=1)
        heard = log.wait_event(Heard, count)[-1]
        assert heard.engine == ListenConfig().engine and heard.person_id == "1"
        pairs.append((sentence, heard.text))
    assert word_error_rate(pairs) <= WER_BOUND, pairs
    assert any(isinstance(e, HeardPartial) and e.text for e in log.events)
    voices = log.of(VoiceObservation)
    assert len(voices) >= len(SENTENCES) and all(60 < v.pitch_hz < 500 for v in voices)
    assert robot.frames.bad == 0 and robot.hearing is not None
    robot.stop_listening()


def test_the_robot_does_not_hear_itself_or_the_person_while_it_speaks(
    hearing_robot: Any, event_log: Any
) -> None:
    emulator, robot = hearing_robot
    log = event_log(robot)
    robot.listen(None)
    robot.say(
        "Let me tell you a long story about the robots who lived in a small house by the sea "
        "and talked every evening about the weather.",
        animated=False,
    )
    log.wait_for(lambda: robot.frames.muted > 0, "frames muted while the robot speaks")
    emulator.person_says("I went to the coast last summer.", person_id=1)
    log.wait_for(lambda: not robot.is_speaking(), "the robot's speech to end")
    time.sleep(1.0)
    assert not log.of(Heard), "heard while the robot spoke"
    emulator.person_says("My parents live in the countryside.", person_id=1)
    heard = log.wait_event(Heard)
    assert len(heard) == 1 and "countryside" in heard[0].text.replace(" ", "").lower()


def test_a_whole_session_hears_every_user_turn_through_real_audio(
    tmp_path: Path, lm_dir: Path
) -> None:
    backing = SimBacking("introvert", seed=3, speed=SPEED)
    config = load_config(None).with_runtime(turns=2, seed=3, listen_timeout_s=12.0)
    config = replace(
        config, policy=replace(config.policy, kind="rules"), listen=ListenConfig(lm_dir=lm_dir)
    )
    options = LaunchOptions(
        backend="naoqi",
        robot_overrides={"heartbeat_s": 0.1, "heartbeat_timeout_s": 1.0, "min_confidence": 0.0},
        record=NO_RECORD,
        db=tmp_path / "s.sqlite",
    )
    with NaoqiEmulator(speed=SPEED, backing=backing) as emulator:
        summary = run_session(
            config,
            replace(options, robot_overrides={**options.robot_overrides, "url": emulator.url}),
            out=None,
        )
        assert not emulator.calls("ALSpeechRecognition", "setVocabulary")
        assert emulator.microphone.rendered >= 2
    assert summary.status == "completed" and summary.turns == 2, summary
    assert summary.heard >= 1
    with SessionStore(tmp_path / "s.sqlite", readonly=True) as store:
        heard = [p for _, kind, p in store.events(summary.session_id) if kind == "heard"]
        turns = store.turns(summary.session_id)
    assert heard and all(h["engine"] == ListenConfig().engine for h in heard)
    assert all(0.0 <= h["confidence"] <= 1.0 for h in heard)
    said = {t.index: t.user_text for t in turns}
    assert all(said[h["turn"]] == h["text"] for h in heard)


@pytest.mark.parametrize("rate", [16000, 48000])
def test_both_audio_rates_are_heard_at_16_khz(rate: int, lm_dir: Path, make_config: Any) -> None:
    """48 kHz frames are downsampled before the engine (they once went in as if 16 kHz)."""
    from tests.hardware.naoqi.conftest import EventLog

    sentence = SENTENCES[0]
    with NaoqiEmulator(speed=SPEED) as emulator:
        robot = NaoqiRobot(
            make_config(emulator.url, min_confidence=0.0, audio_sample_rate=rate),
            WallClock(),
            listen=ListenConfig(lm_dir=lm_dir),
        )
        robot.connect()
        try:
            log = EventLog(robot)
            emulator.person_arrives(1)
            robot.listen(None)
            prefs = emulator.calls("ALAudioDevice", "setClientPreferences")[0].args
            assert prefs[1] == rate
            emulator.person_says(sentence, person_id=1)
            heard = log.wait_event(Heard)[-1]
            assert word_error_rate([(sentence, heard.text)]) <= WER_BOUND, heard
            assert robot.frames.bad == 0
        finally:
            robot.disconnect()


def test_a_session_with_malformed_frames_warns_once_and_counts_them_in_the_summary(
    tmp_path: Path, lm_dir: Path
) -> None:
    """Bad frames among good ones: one transcript line, one stored event, the count summed up."""
    import io

    from pepper_app.session.summary_text import session_text

    backing = SimBacking("introvert", seed=3, speed=SPEED)
    config = load_config(None).with_runtime(turns=1, seed=3, listen_timeout_s=12.0)
    config = replace(
        config, policy=replace(config.policy, kind="rules"), listen=ListenConfig(lm_dir=lm_dir)
    )
    out = io.StringIO()
    with NaoqiEmulator(speed=SPEED, backing=backing) as emulator:
        emulator.malform_audio(5, every=2)  # from the first frames the robot gets
        summary = run_session(
            config,
            LaunchOptions(
                backend="naoqi",
                robot_overrides={
                    "heartbeat_s": 0.1,
                    "heartbeat_timeout_s": 1.0,
                    "min_confidence": 0.0,
                    "url": emulator.url,
                },
                record=NO_RECORD,
                db=tmp_path / "s.sqlite",
            ),
            out=out,
        )
        sent = emulator.audio.malformed_sent
    assert sent == 5
    assert summary.status == "completed" and summary.turns == 1, summary
    assert summary.input_faults == {"bad_audio_frames": sent}
    assert summary.to_dict()["input_faults"] == {"bad_audio_frames": sent}
    assert "\n  robot input left out: 5 bad audio frames\n" in session_text(summary)
    warned = [line for line in out.getvalue().splitlines() if "malformed audio frames" in line]
    assert len(warned) == 1, out.getvalue()
    assert "robot: malformed audio frames from ALAudioDevice (" in warned[0]
    assert warned[0].endswith("; counting them in the summary")
    with SessionStore(tmp_path / "s.sqlite", readonly=True) as store:
        faults = [p for _, kind, p in store.events(summary.session_id) if kind == "InputFault"]
        row = store.get_session(summary.session_id)
    assert [(f["source"], f["fault"]) for f in faults] == [
        ("ALAudioDevice", "malformed audio frames")
    ]
    assert "samples in" in faults[0]["detail"]
    assert row.summary["input_faults"] == {"bad_audio_frames": sent}
