"""The runtime's choice of served models: `[policy] remote` and `[affect] remote`."""

from __future__ import annotations

from pepper_app.affect.config import AffectConfig
from pepper_app.affect.factory import MultimodalEstimator
from pepper_app.policy.config import PolicyConfig
from pepper_app.remote.client import RemoteFusion, RemoteLink, RemotePolicy, RemoteTextModel
from pepper_app.remote.config import RemoteConfig
from pepper_app.remote.link import DEFAULT_PORT

DEFAULT_ENDPOINT = f"tcp/127.0.0.1:{DEFAULT_PORT}"
CONNECT_WAIT_S = 2.0
"""How long a session start waits for a server's token before it begins on the fallback."""


def uses_remote_policy(config: PolicyConfig) -> bool:
    """Whether `[policy]` asks for a served policy (kind "remote")."""
    return config.kind == "remote"


def remote_policy(
    config: PolicyConfig, remote: RemoteConfig, user_id: str, robot_id: str | None = None
) -> RemotePolicy:
    """The served policy at `[policy] remote` (default: loopback port 7447), `user_id` loaded.

    The session does not need the server to start: without one alive within
    `CONNECT_WAIT_S` it begins on the rule fallback and switches when it comes.
    """
    link = RemoteLink("policy", config.remote or DEFAULT_ENDPOINT, remote, robot_id=robot_id)
    policy = RemotePolicy(link, deadline_s=config.deadline_ms / 1000.0)
    if link.wait_available(CONNECT_WAIT_S):
        policy.load_user(user_id)
    return policy


def remote_estimator(
    config: AffectConfig, remote: RemoteConfig, robot_id: str | None = None
) -> MultimodalEstimator:
    """The estimator whose text model and fusion are served at `[affect] remote`.

    Face, body and voice are read here (their per-user baselines stay with the
    robot). While the server is away the text modality is left out and the
    readings are fused by the local decision fusion.
    """
    assert config.remote is not None
    link = RemoteLink("affect", config.remote, remote, robot_id=robot_id)
    link.wait_available(CONNECT_WAIT_S)
    return MultimodalEstimator(
        config,
        RemoteFusion(link, kind=config.fusion, timeout_s=remote.timeout_s),
        text_model=RemoteTextModel(link, timeout_s=remote.timeout_s),
    )
