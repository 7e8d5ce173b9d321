"""What one run asks for on top of the configuration file, and the config it makes.

`RunRequest` holds the choices of `pepper-app run` (or of a script that holds a
session): the tree, turn budget, seed, user, clock, policy and robot options.
`prepare_run(config, request)` folds them into the `AppConfig` and the
`LaunchOptions` that `run_session` and `run_sessions` take: runtime fields
validated like the file's, the policy chosen (`lm` means the GPT policy, `remote`
the served one) and validated, the seed given to a backend whose config has one.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any, Literal

from hardware.factory import config_class
from pepper_app.session.app_config import AppConfig
from pepper_app.session.assembly import NO_RECORD, LaunchOptions


@dataclass(frozen=True)
class RunRequest:
    """One run's choices; None (or False) keeps what the configuration says.

    Attributes:
        backend: the robot backend ("sim", "naoqi"); None: `[robot] backend`.
        tree: a tree name or XML file.
        turns: the turn budget.
        seed: the policy's and (where its config has one) the robot's seed.
        user_id: the user the policy personalises for.
        realtime: run on the wall clock.
        policy: "gpt", "rules" or "remote".
        remote: a served policy's endpoint (implies the remote policy).
        lm: the GPT policy's language model (implies the GPT policy).
        insecure: accept a non-loopback remote endpoint without TLS.
        persona, url, user, token: fields of the backend's config table.
        record: the rerun recording's path.
        no_record: keep no rerun recording.
        db: the session database.
        viewer: spawn a rerun viewer.
    """

    backend: str | None = None
    tree: str | None = None
    turns: int | None = None
    seed: int | None = None
    user_id: str | None = None
    realtime: bool = False
    policy: Literal["gpt", "rules", "remote"] | None = None
    remote: str | None = None
    lm: str | None = None
    insecure: bool = False
    persona: str | None = None
    url: str | None = None
    user: str | None = None
    token: str | None = None
    record: Path | None = None
    no_record: bool = False
    db: Path | None = None
    viewer: bool = False


def _runtime(config: AppConfig, request: RunRequest) -> AppConfig:
    runtime: dict[str, Any] = {}
    for name in ("tree", "turns", "seed", "user_id"):
        value = getattr(request, name)
        if value is not None:
            runtime[name] = value
    if request.realtime:
        runtime["realtime"] = True
    return config.with_runtime(**runtime)


def _policy(config: AppConfig, request: RunRequest) -> AppConfig:
    policy = config.policy
    if request.lm is not None:
        policy = replace(policy, kind="gpt", lm=request.lm, remote=None)
    elif request.remote is not None:
        policy = replace(policy, kind="remote", remote=request.remote)
    elif request.policy is not None:
        remote = policy.remote if request.policy == "remote" else None
        policy = replace(policy, kind=request.policy, remote=remote)
    if request.insecure:
        config = replace(config, remote=replace(config.remote, insecure=True))
    policy.validate()
    return replace(config, policy=policy)


def prepare_run(config: AppConfig, request: RunRequest) -> tuple[AppConfig, LaunchOptions]:
    """The configuration and launch options of the run `request` asks for.

    Args:
        config: the configuration file's (`load_config`).
        request: what this run changes.

    Returns:
        (the config with the runtime and policy changes, the launch options).

    Raises:
        ConfigError: a runtime or policy value out of range.
    """
    backend = request.backend or config.backend
    config = _policy(_runtime(config, request), request)
    overrides: dict[str, Any] = {}
    robot_fields = {f.name for f in fields(config_class(backend))}
    if request.seed is not None and "seed" in robot_fields:
        overrides["seed"] = request.seed
    for name in ("persona", "url", "user", "token"):
        value = getattr(request, name)
        if value is not None:
            overrides[name] = value
    options = LaunchOptions(
        backend=backend,
        robot_overrides=overrides,
        record=NO_RECORD if request.no_record else request.record,
        db=request.db,
        viewer=request.viewer,
    )
    return config, options
