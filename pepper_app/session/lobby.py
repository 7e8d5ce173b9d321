"""All-day operation: one conversation after another in one process, as a robot in a lobby.

`run_sessions` loads the models once (the text model the affect estimator and
the GPT policy share, and the policy itself, whose per-user adapters carry over
from one visitor to the next) and then runs `launch.run_session` again and
again: wait for someone, converse, farewell, wait for the next person. Each
session is its own row set in the store and its own recording (a given
`--record` path gets a `-NNN` suffix per session). On the simulator each session
gets the next seed, so visitors differ. Between sessions the finished session's
objects are collected and the C heap's freed pages handed back
(`pepper_app.session.heap`), so resident memory stays flat over a day.

Ctrl-C: during a session the runtime closes that session's record as
`interrupted` and the launcher leaves the robot safe (speech stopped, LEDs reset,
link closed) before the interrupt reaches here; between sessions nothing is
open. Either way `run_sessions` returns what ran, with `interrupted` set.
Single-threaded: call it from the main thread (that is where Ctrl-C lands).
"""

from __future__ import annotations

import signal
import sys
import threading
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from typing import Any, TextIO

from pepper_app.affect.base import AffectEstimator
from pepper_app.bt.loader import load_tree
from pepper_app.core.errors import PepperAppError
from pepper_app.policy.base import Policy
from pepper_app.session.app_config import AppConfig
from pepper_app.session.assembly import (
    NO_RECORD,
    LaunchOptions,
    _text_model,
    leaf_registry,
    run_session,
    uses_configured_policy,
)
from pepper_app.session.heap import release_session_memory
from pepper_app.session.runtime import Runtime, SessionSummary

SEED_LIMIT = 2**32


@dataclass
class LobbySummary:
    """What a run of many sessions did: per-session summaries and totals."""

    sessions: list[SessionSummary] = field(default_factory=list)
    interrupted: bool = False
    wall_s: float = 0.0

    @property
    def exit_code(self) -> int:
        """130 when interrupted, else the first failing session's code, else 0."""
        if self.interrupted:
            return 130
        return next((s.exit_code for s in self.sessions if s.exit_code), 0)

    def to_dict(self) -> dict[str, Any]:
        return {
            "sessions": len(self.sessions),
            "turns": sum(s.turns for s in self.sessions),
            "statuses": dict(Counter(s.status for s in self.sessions)),
            "session_ids": [s.session_id for s in self.sessions],
            "users": sorted({s.user_id for s in self.sessions}),
            "interrupted": self.interrupted,
            "wall_s": round(self.wall_s, 3),
            "last": asdict(self.sessions[-1]) if self.sessions else None,
        }


def _session_options(options: LaunchOptions, k: int, seed: int | None) -> LaunchOptions:
    overrides = dict(options.robot_overrides)
    if seed is not None:
        overrides["seed"] = seed
    record = options.record
    if record is not None and record != NO_RECORD:
        record = record.with_name(f"{record.stem}-{k + 1:03d}{record.suffix}")
    return replace(options, robot_overrides=overrides, record=record)


def run_sessions(
    config: AppConfig,
    options: LaunchOptions | None = None,
    count: int = 1,
    *,
    out: TextIO | None = sys.stdout,
    estimator_factory: Callable[[], AffectEstimator] | None = None,
    policy: Policy | None = None,
    on_session: Callable[[SessionSummary], None] | None = None,
) -> LobbySummary:
    """Run `count` sessions one after another (0: until Ctrl-C), models loaded once.

    Args:
        config: the configuration; session k runs with `[runtime] seed` + k.
        options: as for `run_session`; a sim backend's seed advances per session.
        count: how many sessions; 0 runs until interrupted.
        out: where the transcripts stream (None: nowhere).
        estimator_factory: a fresh affect estimator per session (default: the
            configured one, sharing one loaded text model).
        policy: the policy every session uses (default: the configured one,
            built once).
        on_session: called with each session's summary as it ends.

    Returns:
        The sessions that ran; `interrupted` when Ctrl-C ended the run.

    Raises:
        PepperAppError: a session could not start (store, robot, tree); the
            sessions before it are kept in the store.
    """
    options = options or LaunchOptions()
    if count < 0:
        raise ValueError(f"count={count}: expected >= 0 (0 = until interrupted)")
    started = time.perf_counter()
    rt = config.runtime
    backend = options.backend or config.backend
    tree = load_tree(rt.tree, leaf_registry(options.extra_leaves))
    if estimator_factory is None and config.affect.remote is None:
        from pepper_app.affect.factory import build_estimator, load_text_model

        text_model = load_text_model(config.affect) if "text" in config.affect.modalities else None

        def estimator_factory() -> AffectEstimator:
            return build_estimator(config.affect, text_model=text_model)

    if policy is None and uses_configured_policy(tree.root) and config.policy.kind == "gpt":
        from pepper_app.policy.factory import build_policy

        shared = _text_model(estimator_factory()) if estimator_factory is not None else None
        policy = build_policy(config.policy, seed=rt.seed, user_id=rt.user_id, text_model=shared)
    base_seed = options.robot_overrides.get("seed", rt.seed) if backend == "sim" else None
    summary = LobbySummary()
    k = 0
    interrupt = threading.Event()
    previous = _watch_sigint(interrupt)
    try:
        while count == 0 or k < count:
            if interrupt.is_set():
                summary.interrupted = True
                break
            seed = None if base_seed is None else (int(base_seed) + k) % SEED_LIMIT
            session_config = config.with_runtime(seed=(rt.seed + k) % SEED_LIMIT)
            result = run_session(
                session_config,
                _session_options(options, k, seed),
                out=out,
                estimator=estimator_factory() if estimator_factory is not None else None,
                policy=policy,
                prepare=lambda runtime: runtime.on_tick(_stop_when(interrupt)),
            )
            release_session_memory()
            summary.sessions.append(result)
            if on_session is not None:
                on_session(result)
            k += 1
    except KeyboardInterrupt:
        summary.interrupted = True
    except PepperAppError:
        # A Ctrl-C that lands inside a C extension (a model being loaded) can come
        # out as that library's own error; the person asked to stop, so it is one.
        if not interrupt.is_set():
            raise
        summary.interrupted = True
    finally:
        summary.wall_s = time.perf_counter() - started
        if previous is not None:
            signal.signal(signal.SIGINT, previous)
    return summary


def _stop_when(interrupt: threading.Event) -> Callable[[Runtime], None]:
    """A tick callback that raises KeyboardInterrupt on the tick thread once Ctrl-C came."""

    def check(runtime: Runtime) -> None:
        if interrupt.is_set():
            raise KeyboardInterrupt

    return check


def _watch_sigint(interrupt: threading.Event) -> Any:
    """Note a first Ctrl-C in `interrupt`; a second one raises KeyboardInterrupt at once.

    The first Ctrl-C is acted on between ticks (`_stop_when`) and between
    sessions, not where the signal lands: raised inside a weakref or finaliser
    callback (the collector runs them, and `release_session_memory` collects
    after every session) Python prints the KeyboardInterrupt as ignored and the
    run would go on. A second Ctrl-C is for a run that does not stop.

    Returns the previous handler to restore, or None where nothing is changed: off
    the main thread (handlers cannot be installed there) or where Ctrl-C is not
    Python's default KeyboardInterrupt (ignored, or handled by the embedding program).
    """
    if threading.current_thread() is not threading.main_thread():
        return None
    if signal.getsignal(signal.SIGINT) is not signal.default_int_handler:
        return None

    def on_sigint(signum: int, frame: Any) -> None:
        if interrupt.is_set():
            raise KeyboardInterrupt
        interrupt.set()

    return signal.signal(signal.SIGINT, on_sigint)
