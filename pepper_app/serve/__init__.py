"""Model servers over zenoh (policy, affect), the router, certificates and access control.

The top layer: it builds policies and affect models and serves them to the
robots' runtimes, which reach them through `pepper_app.remote`.
"""

from __future__ import annotations

from typing import Any

from pepper_app.serve.config import ServeConfig
from pepper_app.serve.server import ModelServer


def load_access_control(config: ServeConfig) -> dict[str, Any] | None:
    """The `[serve] access_control` JSON5 file as zenoh's `access_control` object."""
    if config.serve.access_control is None:
        return None
    from pepper_app.serve.acl import read_acl

    return read_acl(config.serve.access_control)


def start_policy_server(config: ServeConfig, *, seed: int = 0) -> tuple[ModelServer, Any]:
    """The policy server of `config`, serving; (server, its PolicyService)."""
    from pepper_app.core.errors import ConfigError
    from pepper_app.serve.batch import Batcher
    from pepper_app.serve.policy import PolicyService, UserTable, gpt_factory, rules_factory

    policy = config.policy
    if policy.kind == "remote":
        raise ConfigError("[policy]", "kind", policy.kind, "'gpt' or 'rules' on a server")
    config.check_exposure()
    shared = None
    if policy.kind == "rules":
        factory = rules_factory(seed)
    else:
        factory, shared = gpt_factory(policy, seed)
    users = UserTable(factory, config.serve.max_users)
    service = PolicyService(users, seed=seed, shared_model=shared)
    if config.serve.batching and config.serve.max_batch > 1:
        service.batcher = Batcher(
            service, max_batch=config.serve.max_batch, max_wait_ms=config.serve.max_wait_ms
        )
    server = ModelServer(
        "policy",
        config,
        service.handlers(),
        access_control=load_access_control(config),
        status_extra=service.status,
    )
    return server, service


def start_affect_server(config: ServeConfig, *, model: Any = None) -> tuple[ModelServer, Any]:
    """The affect server of `config` (its text model, or `model`); (server, AffectService)."""
    from pepper_app.affect.factory import load_text_model
    from pepper_app.core.errors import DataError
    from pepper_app.serve.affect import AffectService

    config.check_exposure()
    if model is None:
        model = load_text_model(config.affect)
        if model is None:
            raise DataError("no text affect model could be loaded: set [affect] text_model")
    from pepper_app.affect.fusion import build_fusion

    service = AffectService(model, build_fusion(config.affect.fusion, config.affect.fusion_model))
    server = ModelServer(
        "affect",
        config,
        service.handlers(),
        access_control=load_access_control(config),
        status_extra=service.status,
    )
    return server, service
