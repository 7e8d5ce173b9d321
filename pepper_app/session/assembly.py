"""Build everything one session needs from the configuration, run it, close it all.

This is the seam between the CLI (or a study script) and the runtime: it
chooses the clock (a virtual one unless realtime, always a wall clock for a
real robot), the robot through `hardware.factory`, the bus, the store, the
recording, the affect estimator and the policy, then runs a `Runtime`.
"""

from __future__ import annotations

import dataclasses
import os
import sys
from collections.abc import Callable, Iterator, Mapping
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any, TextIO

import py_trees

from behaviours.base import PepperLeaf
from behaviours.learn import Learn
from behaviours.registry import REGISTRY
from behaviours.respond import Respond
from behaviours.services import LeafSettings, LeafTiming, Services
from behaviours.worker import PolicyWorker
from hardware.factory import make_robot
from pepper_app.affect.base import AffectEstimator
from pepper_app.bt.loader import load_tree
from pepper_app.core.clock import Clock, VirtualClock, WallClock
from pepper_app.core.conversation import Conversation
from pepper_app.core.errors import UsageError
from pepper_app.policy.base import Policy
from pepper_app.policy.factory import build_policy
from pepper_app.policy.rules import RulePolicy
from pepper_app.record.recording import Viz
from pepper_app.record.store import DEFAULT_DB_PATH, SessionStore
from pepper_app.record.transcript import TranscriptPrinter
from pepper_app.session.app_config import AppConfig
from pepper_app.session.linkwatch import LinkWatch, bus_peer_watch
from pepper_app.session.runtime import Runtime, SessionSummary
from pepper_app.transport.bus import Bus

if TYPE_CHECKING:
    from pepper_app.affect.text import TextAffectModel

NO_RECORD = Path("-")
"""Pass as `record` to keep no rerun recording."""


@dataclass(frozen=True)
class LaunchOptions:
    """What the command line (or a script) adds to the configuration file.

    Attributes:
        backend: "sim" or "naoqi" instead of the configured `[robot] backend`.
        robot_overrides: fields of the backend's config table to replace.
        record: the rerun recording's path; `NO_RECORD` for none.
        db: the session database instead of `[output] db`.
        viewer: spawn a rerun viewer.
        extra_leaves: XML tag -> leaf class, for trees that use leaves of your own
            beside the shipped ones (a tag may not shadow a shipped leaf).
    """

    backend: str | None = None
    robot_overrides: dict[str, Any] = field(default_factory=dict)
    record: Path | None = None
    db: Path | None = None
    viewer: bool = False
    extra_leaves: dict[str, type[PepperLeaf]] = field(default_factory=dict)


def leaf_registry(extra: Mapping[str, type[PepperLeaf]]) -> dict[str, type[PepperLeaf]]:
    """The shipped leaves plus `extra`.

    Raises:
        UsageError: a tag of `extra` is a shipped leaf's, or a class is not a `PepperLeaf`.
    """
    for tag, cls in extra.items():
        if tag in REGISTRY:
            raise UsageError(f"extra leaf <{tag}>: a shipped leaf has that tag; pick another")
        if not (isinstance(cls, type) and issubclass(cls, PepperLeaf)):
            raise UsageError(f"extra leaf <{tag}>: {cls!r} is not a behaviours.base.PepperLeaf")
    return {**REGISTRY, **extra}


def default_record_path(config: AppConfig, tree: str, persona: str | None) -> Path:
    """runs/<tree>[-<persona>]-<timestamp>.rrd, made unique if it exists."""
    stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
    stem = f"{tree}-{persona}-{stamp}" if persona else f"{tree}-{stamp}"
    path = config.output.runs_dir / f"{stem}.rrd"
    n = 2
    while path.exists():
        path = config.output.runs_dir / f"{stem}-{n}.rrd"
        n += 1
    return path


def leaf_settings(config: AppConfig) -> LeafSettings:
    """The leaves' settings: the `[runtime]` timing, Respond's budgets and `[reward]`."""
    rt = config.runtime
    timing = {f.name: getattr(rt, f.name) for f in dataclasses.fields(LeafTiming)}
    return LeafSettings(
        **timing,
        filler_s=config.policy.filler_ms / 1000.0,
        deadline_s=config.policy.deadline_ms / 1000.0,
        wait_slice_s=1.0 / rt.tick_hz,
        reward=config.reward,
    )


def _text_model(estimator: AffectEstimator) -> TextAffectModel | None:
    """The estimator's MiniLM text model, if it has one, for the policy to share."""
    from pepper_app.affect.text import TextAffectModel

    model = getattr(estimator, "text_model", None)
    return model if isinstance(model, TextAffectModel) else None


def torch_threads(config: AppConfig, tree_uses_policy: bool, backend: str) -> int:
    """The torch thread count of a session: `[runtime] torch_threads`, or auto for 0.

    Auto is every core for a simulated session on the virtual clock without a GPT
    policy, and one thread otherwise.

    One thread keeps the session's threads from oversubscribing the cores: a GPT
    policy samples on its worker beside the tick thread, and on the wall clock the
    robot link's threads (and the NAOqi emulator's, in tests) run beside it while
    every tick is due on time. A virtual-clock session without an LM (the rule
    policy, the baseline tree) is a batch computation whose text model runs
    alone, so it gets every core.
    """
    if config.runtime.torch_threads > 0:
        return config.runtime.torch_threads
    gpt = tree_uses_policy and config.policy.kind == "gpt"
    if gpt or uses_wall_clock(config, backend):
        return 1
    return os.cpu_count() or 1


def uses_configured_policy(root: py_trees.behaviour.Behaviour) -> bool:
    """Whether some leaf asks the configured policy (the baseline tree never does)."""
    return any(
        (isinstance(n, Respond) and n.policy_choice == "configured") or isinstance(n, Learn)
        for n in root.iterate()
    )


def uses_wall_clock(config: AppConfig, backend: str) -> bool:
    """A real robot, or `--realtime`, runs on the wall clock; the simulator on a virtual one."""
    return config.runtime.realtime or backend == "naoqi"


def make_clock(config: AppConfig, backend: str) -> Clock:
    """A wall clock when `uses_wall_clock`, else a virtual clock that runs as fast as ticks."""
    return WallClock() if uses_wall_clock(config, backend) else VirtualClock()


def run_session(
    config: AppConfig,
    options: LaunchOptions | None = None,
    *,
    out: TextIO | None = sys.stdout,
    estimator: AffectEstimator | None = None,
    policy: Policy | None = None,
    clock: Clock | None = None,
    prepare: Callable[[Runtime], None] | None = None,
) -> SessionSummary:
    """Run one whole session; `estimator`/`policy`/`clock` replace the configured ones.

    Args:
        config: the validated configuration.
        options: command-line choices (backend, recording, database) over `config`.
        out: where the live transcript is printed (None: nowhere).
        estimator: an affect estimator instead of the configured one.
        policy: a policy instead of the configured one.
        clock: a clock instead of the one the backend calls for.
        prepare: called with the runtime before the first tick (tests hook
            `runtime.on_tick` there).

    Returns:
        The session's summary (status, end reason, turns); it is also stored.

    Raises:
        PepperAppError: a tree, model, store or robot that cannot be loaded,
            opened or connected. A robot error inside a leaf ends the session
            with a status instead; any other error mid-session is stored as its
            end reason and re-raised.
    """
    with open_session(
        config, options, out=out, estimator=estimator, policy=policy, clock=clock
    ) as runtime:
        if prepare is not None:
            prepare(runtime)
        return runtime.run()


@contextmanager
def open_session(
    config: AppConfig,
    options: LaunchOptions | None = None,
    *,
    out: TextIO | None = sys.stdout,
    estimator: AffectEstimator | None = None,
    policy: Policy | None = None,
    clock: Clock | None = None,
) -> Iterator[Runtime]:
    """A ready `Runtime` (not started); everything it holds is closed on exit.

    Takes the arguments of `run_session` (without `prepare`). The blackboard is
    cleared first: one session per process at a time.

    Raises:
        PepperAppError: as `run_session`, on entry.
    """
    options = options or LaunchOptions()
    backend = options.backend or config.backend
    robot_config = config.robot_config(backend, **options.robot_overrides)
    persona = getattr(robot_config, "persona", None)
    rt = config.runtime
    # One session per process at a time: a fresh blackboard, so nothing of a
    # previous session's keys leaks into this one.
    py_trees.blackboard.Blackboard.clear()
    db = options.db or config.output.db or config.output.runs_dir / DEFAULT_DB_PATH.name
    tree = load_tree(rt.tree, leaf_registry(options.extra_leaves))
    # A store this run could not write (directory, full disk, another writer's lock)
    # ends it now, before models load and before the robot is touched.
    SessionStore(db, preflight=True).close()
    robot_options = _listening(config, backend)
    import torch

    torch.set_num_threads(torch_threads(config, uses_configured_policy(tree.root), backend))
    remote_links: list[Any] = []
    if estimator is None:
        if config.affect.remote is not None:
            from pepper_app.remote.factory import remote_estimator

            estimator = remote_estimator(config.affect, config.remote, robot_config.robot_id)
            remote_links.append(getattr(estimator, "text_model", None))
        else:
            from pepper_app.affect.factory import build_estimator

            estimator = build_estimator(config.affect)
    if policy is None:
        from pepper_app.remote.factory import remote_policy, uses_remote_policy

        if not uses_configured_policy(tree.root):
            policy = RulePolicy(seed=rt.seed)
        elif uses_remote_policy(config.policy):
            policy = remote_policy(config.policy, config.remote, rt.user_id, robot_config.robot_id)
            remote_links.append(policy)
        else:
            policy = build_policy(
                config.policy, seed=rt.seed, user_id=rt.user_id, text_model=_text_model(estimator)
            )
    # After the slow parts, so a wall clock's session time starts near zero.
    clock = clock or make_clock(config, backend)
    if options.record == NO_RECORD:
        record = None
    else:
        record = options.record or config.output.record
        record = record or default_record_path(config, tree.name, persona)
    with ExitStack() as stack:
        for link in remote_links:
            stack.callback(link.close)
        worker = PolicyWorker()
        stack.callback(worker.close, False)
        store = stack.enter_context(SessionStore(db))
        bus = stack.enter_context(Bus(config.bus, robot_config.robot_id))
        viz = stack.enter_context(
            Viz(
                record,
                recording_id=f"{tree.name}-{datetime.now():%Y%m%d-%H%M%S}",
                spawn=options.viewer,
            )
        )
        robot = make_robot(backend, robot_config, clock, **robot_options)
        stack.callback(_disconnect, robot)
        services = Services(
            robot=robot,
            clock=clock,
            estimator=estimator,
            policy=policy,
            conversation=Conversation(budget=rt.turns, user_id=rt.user_id),
            settings=leaf_settings(config),
            fallback=RulePolicy(seed=rt.seed + 1),
            worker=worker,
        )
        runtime = Runtime(
            config=config,
            tree=tree,
            robot=robot,
            clock=clock,
            bus=bus,
            store=store,
            viz=viz,
            services=services,
            printer=TranscriptPrinter(out, robot_name=robot_config.robot_id),
            persona=persona,
            record=record,
            links=_link_watches(config, bus, policy, estimator),
        )
        yield runtime


def _listening(config: AppConfig, backend: str) -> dict[str, Any]:
    """The NAOqi backend's `[listen]` engine as robot options, loaded now.

    A missing package or model is a ConfigError before anything is opened or
    connected.
    """
    if backend != "naoqi":
        return {}
    from hardware.naoqi.stt import build_stream
    from pepper_app.session.listening import ensure_domain_lm

    ensure_domain_lm(config.listen, sys.stderr)
    built = build_stream(config.listen)
    if built is None:
        return {"listen": config.listen}
    return {"listen": config.listen, "stt": built[0], "stt_engine": built[1]}


def _link_watches(
    config: AppConfig, bus: Bus, policy: Policy, estimator: AffectEstimator
) -> list[LinkWatch]:
    """What the session watches beside the robot link: served models, required bus peers."""
    from pepper_app.session.linkwatch import server_watches

    watches = server_watches(policy, estimator, config.remote)
    peers = bus_peer_watch(bus, config.bus)
    return watches if peers is None else [*watches, peers]


def _disconnect(robot: Any) -> None:
    if robot.is_connected:
        robot.disconnect()
