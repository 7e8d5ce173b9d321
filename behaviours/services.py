"""What the runtime injects into every leaf through `tree.setup(services=...)`.

Leaves configure themselves in `__init__` from XML attributes and receive their
collaborators here, so the same tree runs on the simulator, the emulator or a
real Pepper, with any estimator and policy.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from behaviours.worker import PolicyWorker
from hardware.robot import Robot
from pepper_app.affect.base import AffectEstimator
from pepper_app.clock import Clock
from pepper_app.conversation import Conversation
from pepper_app.policy.base import Policy
from pepper_app.policy.rules import RulePolicy
from pepper_app.policy.safety import SafetyFilter


@dataclass(frozen=True)
class LeafSettings:
    """Timing and weighting the leaves share (from `[runtime]` and `[reward]`)."""

    listen_timeout_s: float = 8.0
    reprompts: int = 1
    wait_for_person_s: float = 60.0
    self_report_timeout_s: float = 30.0
    speech_timeout_s: float = 30.0
    deadline_s: float = 0.3
    wait_slice_s: float = 0.1
    affect_weight: float = 1.0
    self_report_weight: float = 0.5
    reaction: Literal["change", "level", "valence-change"] = "change"
    reconnect_wait_s: float = 30.0
    person_lost_grace_s: float = 5.0


@dataclass
class Services:
    robot: Robot
    clock: Clock
    estimator: AffectEstimator
    policy: Policy
    conversation: Conversation
    settings: LeafSettings = field(default_factory=LeafSettings)
    fallback: Policy = field(default_factory=RulePolicy)
    safety: SafetyFilter = field(default_factory=SafetyFilter)
    worker: PolicyWorker = field(default_factory=PolicyWorker)
