"""The `LinkWatch`es of a session's served models: `[remote] away_limit_s` bounds each.

While a served model is away its callers fall back by themselves
(`pepper_app.remote.client`: Respond speaks the rule fallback, the estimator
leaves the text out, learn calls are queued); these watches add what a
session needs on top: each loss and return noted, and an end past the bound.
"""

from __future__ import annotations

from typing import Any

from pepper_app.conversation import EndReason
from pepper_app.linkwatch import LinkWatch
from pepper_app.remote.client import RemoteLink, RemotePolicy, RemoteTextModel
from pepper_app.remote.config import RemoteConfig

MEANWHILE = {
    "policy": "speaking rule fallbacks",
    "affect": "estimating affect without the text",
}


def server_watch(link: RemoteLink, config: RemoteConfig) -> LinkWatch:
    """The watch on one served model's link (its liveliness tokens)."""
    return LinkWatch(
        name=f"{link.service} server",
        is_up=lambda: link.available,
        limit_s=config.away_limit_s,
        end_reason=EndReason.SERVER_LOST,
        meanwhile=MEANWHILE[link.service],
    )


def server_watches(policy: Any, estimator: Any, config: RemoteConfig) -> list[LinkWatch]:
    """A watch for each served model the session uses: the policy's, the estimator's text model.

    Args:
        policy: the session's policy (watched when it is a `RemotePolicy`).
        estimator: the session's affect estimator (watched when its
            `text_model` is a `RemoteTextModel`; its served fusion shares that link).
        config: `[remote]`, for the bound.
    """
    links: list[RemoteLink] = []
    if isinstance(policy, RemotePolicy):
        links.append(policy.link)
    text_model = getattr(estimator, "text_model", None)
    if isinstance(text_model, RemoteTextModel) and all(text_model.link is not x for x in links):
        links.append(text_model.link)
    return [server_watch(link, config) for link in links]
