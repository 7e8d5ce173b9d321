"""The rule-based baseline: keyword acknowledgement + a follow-up on the topic; seeded."""

from __future__ import annotations

import pytest

from pepper_app.core.dialogue import DialogueTurn, PolicyContext
from pepper_app.policy.config import PolicyConfig
from pepper_app.policy.factory import build_policy
from pepper_app.policy.rules import ACKS, FOLLOW_UPS, RulePolicy, classify
from pepper_app.policy.vocabulary import TOPICS


@pytest.mark.parametrize(
    ("text", "kind"),
    [
        ("", "none"),
        ("   ", "none"),
        ("Do you like it?", "question"),
        ("I hate rainy days, they are awful", "negative"),
        ("I love it, it is great", "positive"),
        ("hm okay", "short"),
        ("we went there last year with friends", "other"),
    ],
)
def test_classify(text: str, kind: str) -> None:
    assert classify(text) == kind


def test_every_topic_has_follow_ups_that_name_it() -> None:
    assert set(FOLLOW_UPS) == set(TOPICS)
    for topic, lines in FOLLOW_UPS.items():
        assert len(lines) >= 3
        assert any(topic in line.lower() for line in lines), topic


def test_answers_with_acknowledgement_and_a_topic_question() -> None:
    policy = RulePolicy(seed=3)
    ctx = PolicyContext(user_id="u", topic="music", user_text="I love jazz so much")
    response = policy.respond(ctx)
    assert any(response.text.startswith(a) for a in ACKS["positive"])
    assert response.text.endswith(("?", "."))
    assert response.source == "rules" and response.query == "I love jazz so much"
    assert response.latency_s >= 0


def test_seeded_and_not_repeating_itself() -> None:
    ctx = PolicyContext(user_id="u", topic="food", user_text="pasta")
    a = [RulePolicy(seed=5).respond(ctx).text for _ in range(1)]
    b = [RulePolicy(seed=5).respond(ctx).text for _ in range(1)]
    assert a == b
    policy = RulePolicy(seed=5)
    texts = [policy.respond(ctx).text for _ in range(6)]
    assert len(set(texts)) == 6


def test_avoids_what_was_already_said() -> None:
    opener = FOLLOW_UPS["pets"][0]
    history = (DialogueTurn("robot", f"Let's talk about pets. {opener}"),)
    for seed in range(20):
        ctx = PolicyContext(user_id="u", topic="pets", user_text="yes", history=history)
        assert opener not in RulePolicy(seed=seed).respond(ctx).text


def test_unknown_topic_still_answers() -> None:
    response = RulePolicy(seed=0).respond(PolicyContext("u", "quantum", "hello there"))
    assert response.text


def test_factory_builds_rules_and_reports_a_missing_gpt(monkeypatch: pytest.MonkeyPatch) -> None:
    assert isinstance(build_policy(PolicyConfig(kind="rules"), seed=1, user_id="u"), RulePolicy)
    import sys

    monkeypatch.setitem(sys.modules, "pepper_app.policy.gpt", None)
    from pepper_app.policy.factory import PolicyUnavailable

    with pytest.raises(PolicyUnavailable, match="kind = 'gpt' cannot be imported"):
        build_policy(PolicyConfig(kind="gpt"), seed=1, user_id="u")
