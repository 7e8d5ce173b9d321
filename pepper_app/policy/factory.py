"""Build the configured response policy; the GPT policy is imported only when asked for."""

from __future__ import annotations

from typing import TYPE_CHECKING

from pepper_app.core.errors import PepperAppError
from pepper_app.policy.base import Policy
from pepper_app.policy.config import PolicyConfig
from pepper_app.policy.rules import RulePolicy

if TYPE_CHECKING:
    from pepper_app.affect.text import TextAffectModel


class PolicyUnavailable(PepperAppError):
    """The configured policy cannot be built here (e.g. its code or model is missing)."""

    exit_code = 3


def build_policy(
    config: PolicyConfig, *, seed: int, user_id: str, text_model: TextAffectModel | None = None
) -> Policy:
    """The policy of `config.kind`, with what it learnt about `user_id` restored.

    `text_model` is shared with the GPT policy's candidate ranking (one copy per session).

    Raises:
        PolicyUnavailable: kind "remote" (served policies are reached through the
            remote client, not built here), or the GPT policy cannot be imported.
    """
    if config.kind == "rules":
        return RulePolicy(seed=seed)
    if config.kind == "remote":
        raise PolicyUnavailable(
            "[policy] kind = 'remote' is a served policy: the runtime reaches it through"
            " pepper_app.remote (pepper-app run), not build_policy"
        )
    try:
        from pepper_app.policy.gpt import GptPolicy
    except ImportError as exc:
        raise PolicyUnavailable(
            f"[policy] kind = 'gpt' cannot be imported ({exc}); "
            "use --policy rules or install the project with its dependencies"
        ) from exc
    policy: Policy = GptPolicy.from_config(config, seed=seed, text_model=text_model)
    if config.personalise:
        policy.load_user(user_id)
    return policy
