"""SimRobot speaks the Robot interface: connection guards, event order, the
person's replies, leaving, SAM self-reports, determinism for a seed."""

from __future__ import annotations

from collections.abc import Callable

import pytest

from hardware.errors import RobotNotConnected
from hardware.factory import make_robot
from pepper_app.core.clock import VirtualClock
from pepper_app.core.events import (
    ConnectionChanged,
    Heard,
    PersonArrived,
    PersonLeft,
    RobotAffect,
    RobotEvent,
    SamRating,
    SpeechDone,
)
from pepper_app.core.observations import BodyObservation, FaceObservation, VoiceObservation
from sim.config import SimRobotConfig
from sim.robot import SimRobot

LINES = (
    "Hello! I am Pepper. Nice to meet you!",
    "What would you like to talk about? Maybe music?",
    "Wow, that sounds great! What do you love most about it?",
    "I see. Tell me more.",
    "Did you know that most pop songs last about three minutes, because of old records?",
    "Thank you for talking with me. Goodbye!",
)


def _run(
    robot: SimRobot,
    clock: VirtualClock,
    seconds: float,
    on_event: Callable[[RobotEvent], None] | None = None,
) -> list[RobotEvent]:
    events: list[RobotEvent] = []
    for _ in range(round(seconds / 0.1)):
        clock.sleep(0.1)
        for event in robot.poll_events():
            events.append(event)
            if on_event is not None:
                on_event(event)
    return events


def _conversation(robot: SimRobot, clock: VirtualClock, seconds: float = 90.0) -> list[RobotEvent]:
    """A minimal dialogue loop: speak on arrival and after each answer, listen after speaking."""
    queue = list(LINES)

    def react(event: RobotEvent) -> None:
        if not robot.is_connected:  # an answer polled after the link dropped
            return
        if isinstance(event, PersonArrived | Heard) and queue:
            robot.say(queue.pop(0))
        elif isinstance(event, SpeechDone) and not event.interrupted:
            robot.listen()

    return _run(robot, clock, seconds, react)


def _robot(clock: VirtualClock, **kwargs: object) -> SimRobot:
    robot = SimRobot(SimRobotConfig(**kwargs), clock)  # type: ignore[arg-type]
    robot.connect()
    return robot


def _kinds(events: list[RobotEvent]) -> list[str]:
    skip = (FaceObservation, BodyObservation, VoiceObservation, RobotAffect)
    return [type(e).__name__ for e in events if not isinstance(e, skip)]


def test_factory_builds_a_sim_robot(clock: VirtualClock) -> None:
    robot = make_robot("sim", SimRobotConfig(), clock)
    assert isinstance(robot, SimRobot) and robot.backend == "sim"
    caps = robot.capabilities
    assert caps.face_observations and caps.body_observations and caps.voice_observations
    assert caps.tablet and caps.free_speech and caps.robot_affect


def test_calls_on_a_disconnected_robot_raise(clock: VirtualClock) -> None:
    robot = SimRobot(SimRobotConfig(), clock)
    assert not robot.is_connected
    for call in (
        lambda: robot.say("hi"),
        robot.stop,
        lambda: robot.listen(),
        robot.stop_listening,
        lambda: robot.show_tablet("http://x/sam"),
        robot.hide_tablet,
        lambda: robot.set_leds("FaceLeds", (1.0, 0.0, 0.0)),
        lambda: robot.gesture("hey"),
        lambda: robot.go_to_posture("Stand"),
    ):
        with pytest.raises(RobotNotConnected):
            call()
    robot.connect()
    robot.say("hi")
    robot.disconnect()
    with pytest.raises(RobotNotConnected):
        robot.say("hi again")
    kinds = _kinds(robot.poll_events())
    assert kinds == ["ConnectionChanged", "SpeechDone", "ConnectionChanged"]


def test_context_manager_connects_and_disconnects(clock: VirtualClock) -> None:
    with SimRobot(SimRobotConfig(), clock) as robot:
        assert robot.is_connected
    assert not robot.is_connected


def test_a_person_arrives_and_is_observed(clock: VirtualClock) -> None:
    robot = _robot(clock, arrive_after_s=1.0)
    events = _run(robot, clock, 15.0)
    arrived = [e for e in events if isinstance(e, PersonArrived)]
    assert len(arrived) == 1 and arrived[0].person_id == "enthusiast"
    assert arrived[0].t > 1.0
    faces = [e for e in events if isinstance(e, FaceObservation)]
    bodies = [e for e in events if isinstance(e, BodyObservation)]
    assert faces and bodies
    assert min(f.t for f in faces) >= arrived[0].t
    # observation_hz = 5: about five faces per second once perceived
    span = 15.0 - arrived[0].t
    assert abs(len(faces) - 5 * span) <= 2
    assert not [e for e in events if isinstance(e, VoiceObservation)]
    estimates = [e for e in events if isinstance(e, RobotAffect)]
    assert abs(len(estimates) - span) <= 1
    assert all(e.affect.source == "pepper" and e.t >= arrived[0].t for e in estimates)
    assert [e.t for e in events] == sorted(e.t for e in events)


def test_say_then_speech_done_then_heard(clock: VirtualClock) -> None:
    robot = _robot(clock)
    events = _conversation(robot, clock)
    kinds = _kinds(events)
    assert kinds[:2] == ["ConnectionChanged", "PersonArrived"]
    talk = kinds[2:]
    assert talk[: 2 * len(LINES) - 1] == ["SpeechDone", "Heard"] * (len(LINES) - 1) + ["SpeechDone"]
    done = [e for e in events if isinstance(e, SpeechDone)]
    assert [d.text for d in done] == list(LINES)
    assert not any(d.interrupted for d in done)
    heard = [e for e in events if isinstance(e, Heard)]
    assert all(h.text and 0.0 < h.confidence <= 1.0 and h.person_id == "enthusiast" for h in heard)
    # the answer starts only after the robot has finished speaking; voice accompanies it
    for d, h in zip(done, heard, strict=False):
        assert h.t > d.t
        voices = [e for e in events if isinstance(e, VoiceObservation) and d.t < e.t <= h.t]
        assert voices


def test_speech_lasts_word_count_over_rate(clock: VirtualClock) -> None:
    robot = _robot(clock, speech_words_per_s=2.0)
    start = clock.now()
    robot.say("one two three four five six")
    assert robot.is_speaking()
    events = _run(robot, clock, 5.0)
    (done,) = [e for e in events if isinstance(e, SpeechDone)]
    assert done.t == pytest.approx(start + 3.0, abs=robot.world.dt + 1e-9)
    assert not robot.is_speaking()


def test_stop_interrupts_and_is_not_appraised(clock: VirtualClock) -> None:
    robot = _robot(clock, arrive_after_s=0.0)
    _run(robot, clock, 10.0)
    human = robot.humans[0]
    before = (human.valence, human.arousal)
    robot.say("Wow, amazing, fantastic, wonderful! What do you love most about music?")
    _run(robot, clock, 1.0)
    robot.stop()
    events = _run(robot, clock, 10.0)
    done = [e for e in events if isinstance(e, SpeechDone)]
    assert len(done) == 1 and done[0].interrupted
    assert human.last_heard is None
    assert abs(human.valence - before[0]) < 0.05


def test_no_answer_without_listening_and_a_late_listen_still_gets_one(
    clock: VirtualClock,
) -> None:
    robot = _robot(clock, arrive_after_s=0.0)
    _run(robot, clock, 10.0)
    robot.say("What is your favourite song?")
    events = _run(robot, clock, 10.0)
    assert not [e for e in events if isinstance(e, Heard)]
    robot.listen()
    events = _run(robot, clock, 10.0)
    assert len([e for e in events if isinstance(e, Heard)]) == 1


def test_word_spotting_returns_a_vocabulary_word(clock: VirtualClock) -> None:
    robot = _robot(clock, arrive_after_s=0.0)
    _run(robot, clock, 10.0)
    robot.say("Shall we talk about music?")
    robot.listen(["yes", "no"])
    events = _run(robot, clock, 10.0)
    (heard,) = [e for e in events if isinstance(e, Heard)]
    assert heard.text in ("yes", "no")


def test_leave_after_s_walks_the_person_away_mid_session(clock: VirtualClock) -> None:
    robot = _robot(clock, leave_after_s=20.0)
    events = _conversation(robot, clock, 60.0)
    left = [e for e in events if isinstance(e, PersonLeft)]
    assert len(left) == 1 and left[0].t > 20.0
    assert not [e for e in events if isinstance(e, Heard) and e.t > 20.0]
    assert not [e for e in events if isinstance(e, FaceObservation) and e.t > 20.5]
    assert [e for e in events if isinstance(e, BodyObservation) and 20.5 < e.t < left[0].t]
    assert robot.world_snapshot().people == () or not robot.world_snapshot().people[0].perceived


def test_stay_turns_limits_the_answers(clock: VirtualClock) -> None:
    robot = _robot(clock, stay_turns=2)
    events = _conversation(robot, clock, 90.0)
    assert len([e for e in events if isinstance(e, Heard)]) == 2
    assert _kinds(events)[-1] == "PersonLeft"


def test_disconnect_after_s_drops_the_link(clock: VirtualClock) -> None:
    robot = _robot(clock, disconnect_after_s=12.0)
    events = _conversation(robot, clock, 30.0)
    assert not robot.is_connected
    lost = [e for e in events if isinstance(e, ConnectionChanged) and not e.connected]
    assert len(lost) == 1 and lost[0].t == pytest.approx(12.0, abs=0.05)
    assert events[-1] is lost[0]
    with pytest.raises(RobotNotConnected):
        robot.say("anyone there?")


def test_reconnect_after_s_brings_the_link_back(clock: VirtualClock) -> None:
    robot = _robot(clock, disconnect_after_s=12.0, reconnect_after_s=2.0)
    events = _conversation(robot, clock, 40.0)
    assert robot.is_connected
    links = [e for e in events if isinstance(e, ConnectionChanged)][1:]  # after connect()
    assert [e.connected for e in links] == [False, True]
    assert links[0].t == pytest.approx(12.0, abs=0.05)
    assert links[1].t == pytest.approx(14.0, abs=0.05)
    assert not [e for e in events if 12.05 < e.t < 13.95]
    back = events.index(links[1])
    assert isinstance(events[back + 1], PersonArrived)
    assert [e for e in events[back:] if isinstance(e, Heard)]


def test_sam_tablet_gives_a_self_report(clock: VirtualClock) -> None:
    robot = _robot(clock, arrive_after_s=0.0)
    _run(robot, clock, 10.0)
    robot.show_tablet("http://198.18.0.1/apps/pepper-app/sam.html")
    events = _run(robot, clock, 6.0)
    (report,) = [e for e in events if isinstance(e, SamRating)]
    assert 1 <= report.valence <= 9 and 1 <= report.arousal <= 9
    robot.show_tablet("http://198.18.0.1/apps/pepper-app/welcome.html")
    assert not [e for e in _run(robot, clock, 6.0) if isinstance(e, SamRating)]
    robot.show_tablet("http://x/sam")
    robot.hide_tablet()
    assert not [e for e in _run(robot, clock, 6.0) if isinstance(e, SamRating)]


def test_leds_gestures_and_postures_are_checked(clock: VirtualClock) -> None:
    robot = _robot(clock)
    robot.set_leds("ChestLeds", (0.0, 1.0, 0.0))
    robot.gesture("explain")
    robot.go_to_posture("StandInit")
    assert robot.leds["ChestLeds"] == (0.0, 1.0, 0.0)
    assert robot.gestures == ["explain"] and robot.posture == "StandInit"
    with pytest.raises(ValueError, match="Belly"):
        robot.set_leds("BellyLeds", (0.0, 1.0, 0.0))
    with pytest.raises(ValueError, match="dance"):
        robot.gesture("dance")


def test_world_snapshot_shows_the_person_and_their_affect(clock: VirtualClock) -> None:
    robot = _robot(clock)
    _run(robot, clock, 15.0)
    snap = robot.world_snapshot()
    (person,) = snap.people
    human = robot.humans[0]
    assert person.perceived and person.person_id == human.person_id
    assert (person.valence, person.arousal) == (human.valence, human.arousal)
    assert snap.t == pytest.approx(clock.now(), abs=robot.world.dt)


def test_mood_reacts_to_what_the_robot_says(clock: VirtualClock) -> None:
    liked = _robot(clock, persona="introvert", arrive_after_s=0.0)
    other = VirtualClock()
    disliked = _robot(other, persona="introvert", arrive_after_s=0.0)
    _run(liked, clock, 10.0)
    _run(disliked, other, 10.0)
    for _ in range(4):
        liked.say("I see. A good book?")
        disliked.say("Wow! Amazing! Fantastic! Tell me everything, I love it, how exciting!")
        _run(liked, clock, 8.0)
        _run(disliked, other, 8.0)
    assert liked.humans[0].valence > disliked.humans[0].valence + 0.3


def test_same_seed_same_session_other_seed_differs() -> None:
    def session(seed: int) -> list[RobotEvent]:
        clock = VirtualClock()
        return _conversation(_robot(clock, seed=seed, persona="empath"), clock, 60.0)

    first, again, other = session(7), session(7), session(8)
    assert first == again
    assert first != other


def test_one_long_sleep_equals_many_short_ones() -> None:
    coarse_clock, fine_clock = VirtualClock(), VirtualClock()
    coarse, fine = _robot(coarse_clock), _robot(fine_clock)
    coarse_clock.sleep(20.0)
    for _ in range(200):
        fine_clock.sleep(0.1)
    a, b = coarse.poll_events(), fine.poll_events()
    assert [type(e) for e in a] == [type(e) for e in b]
    assert [e.t for e in a] == pytest.approx([e.t for e in b])


def test_times_count_from_when_the_robot_was_created() -> None:
    clock = VirtualClock(start=100.0)
    robot = _robot(clock, arrive_after_s=1.0, leave_after_s=15.0)
    events = _run(robot, clock, 30.0)
    (arrived,) = [e for e in events if isinstance(e, PersonArrived)]
    (left,) = [e for e in events if isinstance(e, PersonLeft)]
    assert 101.0 < arrived.t < 115.0 < left.t < 130.0
