"""The `[robot.sim]` table: which person visits, when, and how the sim is paced."""

from __future__ import annotations

from dataclasses import dataclass

from hardware.robot import RobotConfig
from pepper_app.core.errors import ConfigError
from pepper_app.core.tables import check_range
from sim.personas import PERSONAS

WHERE = "[robot.sim]"
TASTES: tuple[str, ...] = ("drawn", "typical", "opposite")


@dataclass(frozen=True)
class SimRobotConfig(RobotConfig):
    """Simulator settings; times are sim seconds after the robot was created.

    `person_id` defaults to the persona's name, so a persona keeps one identity
    across sessions (per-user personalisation). `leave_after_s` and
    `disconnect_after_s` force the person away / the link down at that time, for
    the runtime's guard tests; `reconnect_after_s` brings a lost link back that
    long after (as the NAOqi backend's connection manager does), else it stays
    down. `notice_sense` gives the person the appraisal's relevance term (whether
    the robot took up what they said, by `sim.appraisal.lexical_relate`: no
    model); the congruence term is always on. `taste` is the person's hidden
    taste in replies (`sim.taste`): "drawn" (default) an individual's, drawn
    around the persona's means from `seed`; "typical" the persona's means;
    "opposite" the drawn one with every preference negated (the personalisation
    benchmark's swapped-user control).
    """

    persona: str = "enthusiast"
    seed: int = 0
    physics_hz: float = 60.0
    arrive_after_s: float = 2.0
    stay_turns: int | None = None
    leave_after_s: float | None = None
    disconnect_after_s: float | None = None
    reconnect_after_s: float | None = None
    observation_hz: float = 5.0
    speech_words_per_s: float = 2.5
    person_id: str = ""
    notice_sense: bool = True
    taste: str = "drawn"

    def validate(self) -> None:
        if self.persona not in PERSONAS:
            known = ", ".join(sorted(PERSONAS))
            raise ConfigError(WHERE, "persona", self.persona, f"a known persona ({known})")
        if self.taste not in TASTES:
            raise ConfigError(WHERE, "taste", self.taste, f"one of {', '.join(TASTES)}")
        check_range(WHERE, "physics_hz", self.physics_hz, 10.0, 1000.0)
        check_range(WHERE, "arrive_after_s", self.arrive_after_s, 0.0)
        if self.stay_turns is not None:
            check_range(WHERE, "stay_turns", self.stay_turns, 1)
        if self.leave_after_s is not None:
            check_range(WHERE, "leave_after_s", self.leave_after_s, 0.0)
        if self.disconnect_after_s is not None:
            check_range(WHERE, "disconnect_after_s", self.disconnect_after_s, 0.0)
        if self.reconnect_after_s is not None:
            check_range(WHERE, "reconnect_after_s", self.reconnect_after_s, 0.0)
        check_range(WHERE, "observation_hz", self.observation_hz, 0.1, 60.0)
        check_range(WHERE, "speech_words_per_s", self.speech_words_per_s, 0.5, 10.0)

    @property
    def effective_person_id(self) -> str:
        return self.person_id or self.persona
