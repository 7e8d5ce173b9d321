"""A scripted robot (a real `Robot` implementation) and a harness that ticks one XML tree.

The robot speaks at a fixed word rate and answers `listen()` from a script
(None = stays silent), all on the test's virtual clock, so each leaf's timing
can be asserted exactly without the simulator's randomness.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import py_trees
import pytest
from py_trees.common import Access, Status

from behaviours.services import LeafSettings, Services
from hardware.capabilities import Capabilities
from hardware.robot import BodyLanguage, Robot, RobotConfig, requires_connection
from pepper_app.affect.base import AffectEstimator
from pepper_app.affect.config import AffectConfig
from pepper_app.affect.factory import build_estimator
from pepper_app.bt.loader import load_tree
from pepper_app.core.affect_types import Affect
from pepper_app.core.clock import VirtualClock
from pepper_app.core.conversation import Conversation, Note
from pepper_app.core.dialogue import PolicyContext, PolicyResponse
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
from pepper_app.core.perception import PERCEPTION_KEY, Perception
from pepper_app.policy.base import Policy
from pepper_app.policy.rules import RulePolicy


class ScriptedRobot(Robot):
    backend = "scripted"

    def __init__(
        self,
        clock: VirtualClock,
        *,
        answers: Sequence[str | None] = (),
        words_per_s: float = 5.0,
        answer_delay_s: float = 1.0,
        tablet: bool = True,
        sam: tuple[int, int] | None = None,
        affect: Affect | Sequence[Affect] | None = None,
    ) -> None:
        """`affect`: Pepper's reading with every answer; a sequence gives one per answer."""
        super().__init__(RobotConfig(robot_id="scripted"), clock)
        self.answers = list(answers)
        self.words_per_s = words_per_s
        self.answer_delay_s = answer_delay_s
        self.tablet = tablet
        self.sam = sam
        self.affect = affect
        self.said: list[str] = []
        self.vocabularies: list[list[str] | None] = []
        self.calls: list[str] = []
        self.leds: dict[str, tuple[float, float, float]] = {}
        self._connected = False
        self._events: list[RobotEvent] = []
        self._due: list[tuple[float, RobotEvent]] = []
        self._speech: str | None = None
        clock.on_advance(self._advance)

    @property
    def capabilities(self) -> Capabilities:
        return Capabilities(free_speech=True, tablet=self.tablet)

    @property
    def is_connected(self) -> bool:
        return self._connected

    def connect(self, timeout_s: float = 5.0) -> None:
        self._connected = True
        self._events.append(ConnectionChanged(self.clock.now(), True))

    def disconnect(self) -> None:
        self._connected = False

    def lose_link(self) -> None:
        self._connected = False
        self._events.append(ConnectionChanged(self.clock.now(), False, "test"))

    def arrive(self, person: str = "ann") -> None:
        self._events.append(PersonArrived(self.clock.now(), person, 1.2))

    def leave(self, person: str = "ann") -> None:
        self._events.append(PersonLeft(self.clock.now(), person))

    @requires_connection
    def say(
        self, text: str, *, animated: bool = True, body_language: BodyLanguage = "contextual"
    ) -> None:
        self.said.append(text)
        self.calls.append("say")
        self._speech = text
        duration = max(0.3, len(text.split()) / self.words_per_s)
        self._due.append((self.clock.now() + duration, SpeechDone(0.0, text)))

    def is_speaking(self) -> bool:
        return self._speech is not None

    @requires_connection
    def stop(self) -> None:
        self.calls.append("stop")
        if self._speech is not None:
            self._due = [(t, e) for t, e in self._due if not isinstance(e, SpeechDone)]
            self._events.append(SpeechDone(self.clock.now(), self._speech, interrupted=True))
            self._speech = None

    @requires_connection
    def set_leds(
        self, group: str, rgb: tuple[float, float, float], duration_s: float = 0.3
    ) -> None:
        self.leds[group] = rgb

    @requires_connection
    def go_to_posture(self, name: str, speed: float = 0.5) -> None:
        self.calls.append(f"posture:{name}")

    @requires_connection
    def gesture(self, name: str) -> None:
        self.calls.append(f"gesture:{name}")

    @requires_connection
    def show_tablet(self, url: str) -> None:
        self.calls.append(f"show:{url}")
        if self.sam is not None:
            v, a = self.sam
            self._due.append((self.clock.now() + 2.0, SamRating(0.0, "ann", v, a)))

    @requires_connection
    def hide_tablet(self) -> None:
        self.calls.append("hide")

    @requires_connection
    def listen(self, vocabulary: Sequence[str] | None = None) -> None:
        self.calls.append("listen")
        self.vocabularies.append(None if vocabulary is None else list(vocabulary))
        answer = self.answers.pop(0) if self.answers else None
        if answer is not None:
            due = self.clock.now() + self.answer_delay_s
            self._due.append((due, Heard(0.0, answer, 0.9, "ann")))
            affect = self.affect
            if isinstance(affect, Sequence):
                affect = affect[min(len(self.vocabularies), len(affect)) - 1]
            if affect is not None:
                self._due.append((due, RobotAffect(0.0, "ann", affect)))

    @requires_connection
    def stop_listening(self) -> None:
        self.calls.append("stop_listening")
        self._due = [(t, e) for t, e in self._due if not isinstance(e, Heard)]

    def poll_events(self) -> list[RobotEvent]:
        events, self._events = self._events, []
        return events

    def _advance(self, elapsed: float) -> None:
        now = self.clock.now()
        due = [(t, e) for t, e in self._due if t <= now]
        self._due = [(t, e) for t, e in self._due if t > now]
        for t, event in sorted(due, key=lambda d: d[0]):
            if isinstance(event, SpeechDone):
                self._speech = None
            self._events.append(replace(event, t=t))


class DelayedRules(RulePolicy):
    """The rule policy answering only after `delay_s` of real time (a slow model's stand-in).

    `released` cuts the wait short, so a test never leaves a long sleep behind.
    """

    name = "delayed"

    def __init__(self, delay_s: float) -> None:
        super().__init__(seed=4)
        self.delay_s = delay_s
        self.released = threading.Event()
        self.calls = 0

    def respond(self, ctx: PolicyContext) -> PolicyResponse:
        self.calls += 1
        self.released.wait(self.delay_s)
        return replace(super().respond(ctx), source=self.name)


@dataclass
class Harness:
    """Ticks one tree against a ScriptedRobot at 10 Hz, as the runtime does (minus the bus)."""

    root: py_trees.behaviour.Behaviour
    robot: ScriptedRobot
    clock: VirtualClock
    services: Services
    perception: Perception
    notes: list[Note] = field(default_factory=list)
    ticks: int = 0

    def tick(self) -> Status:
        self.perception.update(self.robot.poll_events())
        self.root.tick_once()
        self.ticks += 1
        self.notes.extend(self.services.conversation.drain_notes())
        self.clock.sleep(0.1)
        return self.root.status

    def run(self, max_ticks: int = 3000, until: Callable[[Harness], bool] | None = None) -> Status:
        for _ in range(max_ticks):
            status = self.tick()
            if until is not None and until(self):
                return status
            if status != Status.RUNNING:
                return status
        raise AssertionError(f"still running after {max_ticks} ticks")

    def node(self, suffix: str) -> py_trees.behaviour.Behaviour:
        (found,) = [n for n in self.root.iterate() if n.name.endswith(suffix)]
        return found


@pytest.fixture(scope="session")
def estimator() -> AffectEstimator:
    return build_estimator(AffectConfig(modalities=("face", "body", "voice", "pepper")))


@pytest.fixture
def harness(
    tmp_path: Path, clock: VirtualClock, estimator: AffectEstimator
) -> Iterator[Callable[..., Harness]]:
    """`harness(xml_body, robot=..., policy=..., settings=...)` -> a set-up Harness."""
    made: list[Harness] = []

    def make(
        body: str,
        *,
        robot: ScriptedRobot | None = None,
        policy: Policy | None = None,
        settings: LeafSettings | None = None,
        budget: int = 3,
    ) -> Harness:
        py_trees.blackboard.Blackboard.clear()
        path = tmp_path / "tree.xml"
        path.write_text(
            '<root BTCPP_format="4" main_tree_to_execute="T"><BehaviorTree ID="T">'
            + body
            + "</BehaviorTree></root>"
        )
        tree = load_tree(path)
        robot = robot or ScriptedRobot(clock)
        robot.connect()
        perception = Perception(connected=True)
        client = py_trees.blackboard.Client(name="harness")
        client.register_key(key=PERCEPTION_KEY, access=Access.WRITE)
        client.set(PERCEPTION_KEY, perception)
        services = Services(
            robot=robot,
            clock=clock,
            estimator=estimator,
            policy=policy or RulePolicy(seed=1),
            conversation=Conversation(budget=budget, user_id="ann"),
            settings=settings or LeafSettings(listen_timeout_s=3.0, reprompts=1),
        )
        py_trees.trees.setup(tree.root, services=services)
        made.append(Harness(tree.root, robot, clock, services, perception))
        return made[-1]

    yield make
    for h in made:
        h.services.worker.close(wait=False)
