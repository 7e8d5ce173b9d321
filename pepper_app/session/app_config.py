"""The whole app's configuration: one TOML file, validated into typed tables.

    [runtime]        RuntimeConfig: tree, turns, tick rate, clock, listening, seed
    [reward]         RewardConfig: weights of the reward sources Learn combines
    [output]         OutputConfig: the session database and the rerun recording
    [bus]            pepper_app.transport.bus.BusConfig
    [affect]         pepper_app.affect.config.AffectConfig
    [policy]         pepper_app.policy.config.PolicyConfig
    [listen]         pepper_app.speech.config.ListenConfig: the speech-to-text engine
    [remote]         pepper_app.remote.config.RemoteConfig: TLS and limits for served models
    [robot]          backend = "sim" | "naoqi", plus one table per backend:
    [robot.sim]      sim.config.SimRobotConfig        (validated by hardware.factory)
    [robot.naoqi]    hardware.naoqi.config.NaoqiConfig

Every section and field is optional; an unknown one, or a bad value, is a
ConfigError naming the file, the field, the value and what was expected.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from behaviours.services import LeafTiming
from hardware.factory import BACKENDS, make_config
from hardware.robot import RobotConfig
from pepper_app.affect.config import AffectConfig
from pepper_app.core.conversation import ANONYMOUS
from pepper_app.core.errors import ConfigError
from pepper_app.core.tables import check_range, from_table, read_sections
from pepper_app.policy.config import PolicyConfig
from pepper_app.policy.reaction import RewardConfig
from pepper_app.remote.config import RemoteConfig
from pepper_app.speech.config import ListenConfig
from pepper_app.transport.bus import BusConfig

SECTIONS: tuple[str, ...] = (
    "runtime",
    "reward",
    "output",
    "bus",
    "affect",
    "policy",
    "remote",
    "listen",
    "robot",
)


@dataclass(frozen=True)
class RuntimeConfig(LeafTiming):
    """`[runtime]`: how the conversation runs. Times are seconds on the session clock.

    The leaves' timing fields (listen timeout, re-prompts, waits, the reconnect
    wait and the person-lost grace) come from `behaviours.services.LeafTiming`.

    Attributes:
        tree: the tree's name (in `trees/`) or an XML path.
        turns: the turn budget.
        tick_hz: tree ticks per second.
        realtime: the wall clock instead of the virtual clock (a real robot always uses it).
        seed: seeds the simulator, the policy's sampling and the fallback.
        max_session_s: a session is ended (status timeout) after this long.
        user_id: whom the policy personalises for; left "anonymous", the id of the
            person the robot perceives is used (stable on the simulator, not on a
            real robot: give participants an id there).
        torch_threads: caps torch's intra-op threads for the session's models; 0
            (auto) is every core for a simulated session on the virtual clock
            without the GPT policy, one thread otherwise, because threads running
            side by side with oversubscribed OpenMP threads slow each other down
            many times over (see `launch.torch_threads`).

    `reconnect_wait_s`: a lost robot link stops the running turn and the tree
    waits (RobotConnected RUNNING); the conversation resumes when the backend
    reconnects, and only a link down that long ends the session
    (robot_disconnected, exit 4). `person_lost_grace_s`: how long the engaged
    person may go unseen (looking away, occluded, re-detected after a robot
    restart) before they count as gone; the turn pauses meanwhile and, after a
    reconnection, the grace starts afresh once the robot's people perception
    runs again (`pepper_app.core.events.PerceptionChanged`; a restarted robot's starts
    after its services). 0 ends the conversation the first tick nobody is seen.
    """

    tree: str = "session"
    turns: int = 6
    tick_hz: float = 10.0
    realtime: bool = False
    seed: int = 0
    max_session_s: float = 1800.0
    user_id: str = ANONYMOUS
    torch_threads: int = 0

    def validate(self) -> None:
        where = "[runtime]"
        if not self.tree.strip():
            raise ConfigError(where, "tree", self.tree, "a tree name or an XML path")
        check_range(where, "turns", self.turns, 1, 1000)
        check_range(where, "tick_hz", self.tick_hz, 1.0, 200.0)
        check_range(where, "listen_timeout_s", self.listen_timeout_s, 0.5, 600.0)
        check_range(where, "reprompts", self.reprompts, 0, 10)
        check_range(where, "seed", self.seed, 0, 2**32 - 1)
        check_range(where, "wait_for_person_s", self.wait_for_person_s, 0.0, 86_400.0)
        check_range(where, "self_report_timeout_s", self.self_report_timeout_s, 0.0, 3600.0)
        check_range(where, "speech_timeout_s", self.speech_timeout_s, 1.0, 600.0)
        check_range(where, "max_session_s", self.max_session_s, 1.0, 86_400.0)
        if not self.user_id.strip():
            raise ConfigError(where, "user_id", self.user_id, "a non-empty id")
        check_range(where, "torch_threads", self.torch_threads, 0, 256)
        check_range(where, "reconnect_wait_s", self.reconnect_wait_s, 0.0, 3600.0)
        check_range(where, "person_lost_grace_s", self.person_lost_grace_s, 0.0, 3600.0)


@dataclass(frozen=True)
class OutputConfig:
    """Where sessions are kept (the `[output]` table).

    None means the default: `<runs_dir>/sessions.sqlite` (appended to) and
    `<runs_dir>/<tree>-<persona>-<time>.rrd`.
    """

    db: Path | None = None
    record: Path | None = None
    runs_dir: Path = Path("runs")


@dataclass(frozen=True)
class AppConfig:
    """The whole configuration file: one field per table, validated as a whole.

    `backend` picks the robot; `robot_tables` holds the raw `[robot.<backend>]`
    tables, validated by the backend's own config class (`hardware.factory`);
    `source` is the file it was read from (None for defaults).
    """

    runtime: RuntimeConfig = field(default_factory=RuntimeConfig)
    reward: RewardConfig = field(default_factory=RewardConfig)
    output: OutputConfig = field(default_factory=OutputConfig)
    bus: BusConfig = field(default_factory=BusConfig)
    affect: AffectConfig = field(default_factory=AffectConfig)
    policy: PolicyConfig = field(default_factory=PolicyConfig)
    listen: ListenConfig = field(default_factory=ListenConfig)
    remote: RemoteConfig = field(default_factory=RemoteConfig)
    backend: str = "sim"
    robot_tables: dict[str, dict[str, Any]] = field(default_factory=dict)
    source: Path | None = None

    def where(self, section: str) -> str:
        return f"{self.source}: [{section}]" if self.source else f"[{section}]"

    def robot_config(self, backend: str | None = None, **overrides: Any) -> RobotConfig:
        """The validated `[robot.<backend>]` table, with command-line `overrides` on top."""
        name = backend or self.backend
        table = {**self.robot_tables.get(name, {}), **overrides}
        return make_config(name, table, self.where(f"robot.{name}"))

    def with_runtime(self, **changes: Any) -> AppConfig:
        """A copy with runtime fields changed (validated like the file's)."""
        runtime = replace(self.runtime, **changes)
        runtime.validate()
        return replace(self, runtime=runtime)


def load_config(path: Path | None) -> AppConfig:
    """Read and validate the TOML configuration file `path`; None gives the defaults.

    Raises:
        ConfigError: the file is unreadable or not TOML, has an unknown table, or a
            value is out of range; the message names the file, table and field.
    """
    if path is None:
        return AppConfig()
    try:
        return _load(path)
    except ConfigError as exc:
        if exc.where.startswith(str(path)):
            raise
        # validate() methods name only their table: add the file.
        raise ConfigError(f"{path}: {exc.where}", exc.field, exc.value, exc.expected) from exc


def _load(path: Path) -> AppConfig:
    data = read_sections(path, SECTIONS)

    def table(name: str, cls: type[Any]) -> Any:
        return from_table(cls, data.get(name, {}), f"{path}: [{name}]")

    robot = dict(data.get("robot", {}))
    backend = robot.pop("backend", "sim")
    if not isinstance(backend, str) or backend not in BACKENDS:
        raise ConfigError(
            f"{path}: [robot]", "backend", backend, "one of " + ", ".join(sorted(BACKENDS))
        )
    for name, value in robot.items():
        if name not in BACKENDS:
            raise ConfigError(
                f"{path}: [robot]",
                name,
                value,
                'backend = "..." or a backend table ('
                + ", ".join(f"[robot.{b}]" for b in sorted(BACKENDS))
                + ")",
            )
        if not isinstance(value, dict):
            raise ConfigError(f"{path}: [robot]", name, value, f"a table [robot.{name}]")
    config = AppConfig(
        runtime=table("runtime", RuntimeConfig),
        reward=table("reward", RewardConfig),
        output=table("output", OutputConfig),
        bus=table("bus", BusConfig),
        affect=table("affect", AffectConfig),
        policy=table("policy", PolicyConfig),
        listen=table("listen", ListenConfig),
        remote=table("remote", RemoteConfig),
        backend=backend,
        robot_tables=robot,
        source=path,
    )
    config.robot_config(backend)
    return config
