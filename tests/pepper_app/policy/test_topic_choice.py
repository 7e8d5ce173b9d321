"""The topic choice without a tree: sequential turns, the adaptive stay/leave rule,
a topic the person asks for, and the introduction."""

from __future__ import annotations

import pytest

from pepper_app.policy.rules import FOLLOW_UPS
from pepper_app.policy.topic_choice import TopicChooser, introduction, mentioned_topics
from pepper_app.policy.vocabulary import TOPICS


def _run(chooser: TopicChooser, rewards: dict[str, list[float]], turns: int) -> list[str]:
    used: list[str] = []
    topics = []
    for _ in range(turns):
        choice = chooser.next("", used, rewards)
        if choice.changed:
            used.append(choice.topic)
        topics.append(choice.topic)
    return topics


def test_sequential_changes_topic_every_n_turns_in_a_seeded_order() -> None:
    topics = _run(TopicChooser("sequential", turns_per_topic=2, seed=4), {}, 6)
    assert topics[0] == topics[1] != topics[2] == topics[3] != topics[4] == topics[5]
    assert topics == _run(TopicChooser("sequential", turns_per_topic=2, seed=4), {}, 6)
    assert set(topics) <= set(TOPICS)


def test_adaptive_stays_twice_as_long_on_a_topic_the_person_likes() -> None:
    chooser = TopicChooser("adaptive", turns_per_topic=2, stay_above=0.3, seed=1)
    first = chooser.next("", [], {}).topic
    liked = {first: [0.8, 0.9]}
    assert [chooser.next("", [first], liked).topic for _ in range(3)] == [first] * 3
    assert chooser.next("", [first], liked).topic != first


def test_adaptive_leaves_a_disliked_topic_at_once() -> None:
    chooser = TopicChooser("adaptive", turns_per_topic=3, seed=1)
    first = chooser.next("", [], {}).topic
    choice = chooser.next("", [first], {first: [-0.4]})
    assert choice.changed and choice.topic != first


def test_a_topic_asked_for_is_taken_when_the_topic_changes() -> None:
    chooser = TopicChooser("adaptive", turns_per_topic=1, seed=0)
    first = chooser.next("", [], {}).topic
    wanted = next(t for t in TOPICS if t != first)
    choice = chooser.next(f"can we talk about {wanted} instead?", [first], {})
    assert choice == type(choice)(wanted, changed=True, requested=True)


def test_the_sequential_control_ignores_what_the_person_asks_for() -> None:
    chooser = TopicChooser("sequential", turns_per_topic=1, seed=0)
    first = chooser.next("", [], {}).topic
    order = _run(TopicChooser("sequential", turns_per_topic=1, seed=0), {}, 2)
    asked = next(t for t in TOPICS if t not in order)
    assert chooser.next(f"let's talk about {asked}", [first], {}).topic == order[1]


def test_bad_settings_are_refused() -> None:
    with pytest.raises(ValueError, match="strategy='random'"):
        TopicChooser("random")
    with pytest.raises(ValueError, match="turns_per_topic=0"):
        TopicChooser(turns_per_topic=0)


def test_the_introduction_asks_a_question_not_asked_yet() -> None:
    first, second = FOLLOW_UPS["food"][:2]
    assert introduction("food", False, []) == f"Let's talk about food. {first}"
    assert introduction("food", True, [f"... {first}"]) == f"Sure, let's talk about food. {second}"


def test_mentioned_topics_in_the_order_named() -> None:
    assert mentioned_topics("I love travelling with my pet") == ["travel", "pets"]
    assert mentioned_topics("hello there") == []
