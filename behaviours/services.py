"""What the runtime injects into every leaf through `tree.setup(services=...)`.

Leaves configure themselves in `__init__` from XML attributes and receive their
collaborators here, so the same tree runs on the simulator, the emulator or a
real Pepper, with any estimator and policy.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from behaviours.tablet_forms import TabletForms
from behaviours.worker import PolicyWorker
from hardware.robot import Robot
from pepper_app.affect.base import AffectEstimator
from pepper_app.core.clock import Clock
from pepper_app.core.conversation import Conversation
from pepper_app.policy.base import Policy
from pepper_app.policy.config import PolicyConfig
from pepper_app.policy.reaction import RewardConfig
from pepper_app.policy.rules import RulePolicy
from pepper_app.policy.safety import SafetyFilter


@dataclass(frozen=True)
class LeafTiming:
    """The `[runtime]` fields the leaves read, in seconds of the session clock.

    The one place their defaults are written: `pepper_app.session.app_config.RuntimeConfig`
    extends this class, and validates the values.
    """

    listen_timeout_s: float = 8.0
    reprompts: int = 1
    wait_for_person_s: float = 60.0
    self_report_timeout_s: float = 30.0
    speech_timeout_s: float = 30.0
    reconnect_wait_s: float = 30.0
    person_lost_grace_s: float = 5.0


@dataclass(frozen=True)
class LeafSettings(LeafTiming):
    """Everything the leaves share that comes from configuration.

    Attributes:
        filler_s: when Respond says a filler while the policy thinks
            (`[policy] filler_ms`, in seconds; 0 or >= deadline_s: never).
        deadline_s: Respond's deadline (`[policy] deadline_ms`, in seconds).
        wait_slice_s: how long a leaf blocks on a worker within one tick (a tick period).
        reward: `[reward]`, for Learn.
    """

    filler_s: float = PolicyConfig().filler_ms / 1000.0
    deadline_s: float = PolicyConfig().deadline_ms / 1000.0
    wait_slice_s: float = 0.1
    reward: RewardConfig = field(default_factory=RewardConfig)


@dataclass
class Services:
    """The collaborators every leaf receives in `setup(services=...)`.

    Built by the runtime per session; leaves read it on the tick thread only.
    `worker` is the one thread on which policy calls run.
    """

    robot: Robot
    clock: Clock
    estimator: AffectEstimator
    policy: Policy
    conversation: Conversation
    settings: LeafSettings = field(default_factory=LeafSettings)
    fallback: Policy = field(default_factory=RulePolicy)
    safety: SafetyFilter = field(default_factory=SafetyFilter)
    worker: PolicyWorker = field(default_factory=PolicyWorker)
    forms: TabletForms | None = None
    """The study's tablet forms (None outside a study: SelfReport shows its own URL)."""
