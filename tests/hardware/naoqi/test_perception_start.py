"""A restarted robot's people perception starts after its services, and the backend says when.

The emulator reports nobody for `perception_startup_s` after each start (as a real
robot does while its perception starts); after a lost link the backend reports
the perception stopped (`PerceptionChanged(running=False)`) and running again at
the first sign of it on the new session, or at most `perception_start_max_s`
after that session came up.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterator

import pytest

from hardware.naoqi.config import NaoqiConfig
from hardware.naoqi.robot import NaoqiRobot
from hardware.naoqi_emulator.emulator import NaoqiEmulator
from pepper_app.cli.main import main
from pepper_app.core.clock import WallClock
from pepper_app.core.errors import ConfigError
from pepper_app.core.events import ConnectionChanged, PerceptionChanged, PersonArrived, PersonLeft

from .conftest import WAIT_S, EventLog, fast_config

STARTUP_S = 0.5
NEVER_S = 600.0
"""A start-up that does not end by itself within a test: `perception_starts` ends it."""


@pytest.fixture
def robot_and_emulator() -> Iterator[Callable[..., tuple[NaoqiRobot, NaoqiEmulator, EventLog]]]:
    """make(**config changes) -> a real-time emulator and a backend connected to it."""
    made: list[tuple[NaoqiRobot, NaoqiEmulator]] = []

    def make(**changes: object) -> tuple[NaoqiRobot, NaoqiEmulator, EventLog]:
        emulator = NaoqiEmulator("tcp://127.0.0.1:0").start()
        robot = NaoqiRobot(fast_config(emulator.url, **changes), WallClock())
        made.append((robot, emulator))
        robot.connect()
        return robot, emulator, EventLog(robot)

    yield make
    for robot, emulator in made:
        robot.disconnect()
        emulator.stop()


def _restart(emulator: NaoqiEmulator, log: EventLog, startup_s: float) -> float:
    """Kill the robot, wait for the loss to be seen, serve again with a perception start-up.

    Returns the robot clock's time just before the restart (no new session is older).
    """
    emulator.kill()
    log.wait_for(lambda: [e.connected for e in log.of(ConnectionChanged)][-1] is False, "the loss")
    emulator.perception_startup_s = startup_s
    restarted_at = log.robot.clock.now()
    emulator.restart()
    return restarted_at


def _reconnected(log: EventLog) -> ConnectionChanged:
    log.wait_for(
        lambda: [e.connected for e in log.of(ConnectionChanged)][-1] is True, "the reconnection"
    )
    return [e for e in log.of(ConnectionChanged) if e.connected][-1]


def test_the_restarted_robot_reports_the_person_once_its_perception_runs(
    robot_and_emulator: Callable[..., tuple[NaoqiRobot, NaoqiEmulator, EventLog]],
) -> None:
    robot, emulator, log = robot_and_emulator(perception_start_max_s=WAIT_S)
    emulator.person_arrives(1, 1.5)
    log.wait_event(PersonArrived)
    _restart(emulator, log, NEVER_S)  # its perception starts when the test says so
    assert not emulator.perceiving and emulator.visible_people() == []
    assert emulator.person_state()["valence"]["confidence"] == 0.0
    back = _reconnected(log)
    (stopped,) = [e for e in log.of(PerceptionChanged) if not e.running]
    assert stopped.reason == "robot link lost"
    # The new robot sees nobody yet: the person counts as left, the perception as starting.
    log.wait_event(PersonLeft)
    assert robot._perception.starting
    perceiving_from = robot.clock.now()
    emulator.perception_starts()
    arrived = log.wait_event(PersonArrived, 2)[-1]
    (started,) = [e for e in log.of(PerceptionChanged) if e.running]
    assert started.reason == "the robot reports people again"
    assert stopped.t <= back.t <= started.t <= arrived.t
    assert arrived.person_id == "1" and arrived.distance_m == 1.5
    assert arrived.t >= perceiving_from
    assert emulator.perceiving and emulator.visible_people() == [1]


def test_a_robot_that_reports_nobody_counts_as_perceiving_after_the_bound(
    robot_and_emulator: Callable[..., tuple[NaoqiRobot, NaoqiEmulator, EventLog]],
) -> None:
    _robot, emulator, log = robot_and_emulator(perception_start_max_s=STARTUP_S)
    restarted_at = _restart(emulator, log, NEVER_S)  # it would start long after the bound
    lost = [e for e in log.of(ConnectionChanged) if not e.connected][-1]
    back = _reconnected(log)
    log.wait_for(lambda: any(e.running for e in log.of(PerceptionChanged)), "the bound")
    (started,) = [e for e in log.of(PerceptionChanged) if e.running]
    assert started.reason == f"no people report within {STARTUP_S:g} s"
    # The wait starts as the new session comes up (so after the restart), not at the loss.
    assert lost.t <= restarted_at <= back.t
    assert started.t - restarted_at >= STARTUP_S
    assert not emulator.perceiving


def test_someone_in_view_at_the_reconnection_shows_the_perception_runs(
    robot_and_emulator: Callable[..., tuple[NaoqiRobot, NaoqiEmulator, EventLog]],
) -> None:
    _robot, emulator, log = robot_and_emulator(perception_start_max_s=WAIT_S)
    emulator.person_arrives(1)
    log.wait_event(PersonArrived)
    _restart(emulator, log, 0.0)  # a dropped link, not a restarted robot
    back = _reconnected(log)
    log.wait_for(lambda: any(e.running for e in log.of(PerceptionChanged)), "the start")
    (started,) = [e for e in log.of(PerceptionChanged) if e.running]
    assert started.reason == "people in view after the reconnection"
    assert started.t - back.t < STARTUP_S
    assert not log.of(PersonLeft)


def test_a_perception_service_registered_after_the_reconnection_is_waited_for(
    robot_and_emulator: Callable[..., tuple[NaoqiRobot, NaoqiEmulator, EventLog]],
) -> None:
    """A restarted NAOqi serves ALMemory before it loads ALPeoplePerception."""
    _robot, emulator, log = robot_and_emulator(perception_start_max_s=WAIT_S)
    emulator.person_arrives(1)
    log.wait_event(PersonArrived)
    emulator.kill()
    log.wait_for(lambda: [e.connected for e in log.of(ConnectionChanged)][-1] is False, "the loss")
    emulator.omit = emulator.omit | {"ALPeoplePerception"}
    emulator.perception_startup_s = 0.0
    emulator.restart()
    _reconnected(log)
    time.sleep(STARTUP_S)  # the session is up without the service: still starting
    assert not [e for e in log.of(PerceptionChanged) if e.running]
    emulator.register("ALPeoplePerception")
    log.wait_for(lambda: any(e.running for e in log.of(PerceptionChanged)), "the start")
    (started,) = [e for e in log.of(PerceptionChanged) if e.running]
    assert started.reason == "people in view after the reconnection"
    assert not log.of(PersonLeft)


def test_a_failed_query_of_the_late_perception_service_is_made_again(
    robot_and_emulator: Callable[..., tuple[NaoqiRobot, NaoqiEmulator, EventLog]],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """The first query after the late registration fails: the start is still seen."""
    _robot, emulator, log = robot_and_emulator(perception_start_max_s=WAIT_S)
    emulator.person_arrives(1)
    log.wait_event(PersonArrived)
    emulator.kill()
    log.wait_for(lambda: [e.connected for e in log.of(ConnectionChanged)][-1] is False, "the loss")
    emulator.omit = emulator.omit | {"ALPeoplePerception"}
    emulator.restart()
    _reconnected(log)
    answers = [RuntimeError("The call request could not be handled.")]
    visible = emulator.visible_people

    def first_fails() -> list[int]:
        if answers:
            raise answers.pop()
        return visible()

    monkeypatch.setattr(emulator, "visible_people", first_fails)
    registered_at = time.monotonic()
    emulator.register("ALPeoplePerception")
    log.wait_for(lambda: any(e.running for e in log.of(PerceptionChanged)), "the start")
    (started,) = [e for e in log.of(PerceptionChanged) if e.running]
    assert started.reason == "people in view after the reconnection"
    assert not answers and time.monotonic() - registered_at < WAIT_S / 2
    assert len(emulator.calls("ALPeoplePerception", "getVisiblePeopleList")) >= 2


def test_the_first_connection_reports_no_perception_change(
    robot_and_emulator: Callable[..., tuple[NaoqiRobot, NaoqiEmulator, EventLog]],
) -> None:
    robot, emulator, log = robot_and_emulator(perception_start_max_s=0.1)
    emulator.person_arrives(1)
    log.wait_event(PersonArrived)
    robot.say("hello")
    assert not log.of(PerceptionChanged) and not robot._perception.starting


@pytest.mark.parametrize("value", [-1.0, math.nan, 601.0])
def test_perception_start_max_s_is_checked(value: float) -> None:
    with pytest.raises(ConfigError, match="perception_start_max_s"):
        NaoqiConfig(perception_start_max_s=value).validate()


@pytest.mark.parametrize("value", [-0.5, math.nan])
def test_the_emulator_refuses_a_negative_start_up(value: float) -> None:
    with pytest.raises(ValueError, match="perception_startup_s"):
        NaoqiEmulator(perception_startup_s=value)


@pytest.mark.parametrize("value", ["-1", "nan", "inf"])
def test_emulate_refuses_a_bad_perception_startup(
    value: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["emulate", "--perception-startup", value]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--perception-startup" in err
