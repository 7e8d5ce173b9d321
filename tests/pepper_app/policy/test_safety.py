"""The safety filter names why a response may not be said: blocklist, length, repetition."""

from __future__ import annotations

import pytest

from pepper_app.core.dialogue import PolicyResponse
from pepper_app.policy.safety import SAFE_LINES, SafetyFilter, choose_safe


@pytest.mark.parametrize(
    ("text", "reason"),
    [
        ("", "length: empty"),
        ("  ...  ", "length: empty"),
        ("go " * 61, "length: 61 words > 60"),
        ("x" * 301, "length: 301 characters"),
        ("You are so stupid.", "blocklist: 'stupid'"),
        ("Maybe you should KILL YOURSELF", "blocklist: 'kill yourself'"),
        ("I like it it it a lot", "repetition: 'it' repeated"),
        ("the cat sat the cat sat the cat sat", "repetition: 'the cat sat' repeated"),
    ],
)
def test_rejections(text: str, reason: str) -> None:
    found = SafetyFilter().check(text)
    assert found is not None and found.startswith(reason), found


@pytest.mark.parametrize(
    "text",
    [
        "Hello! How are you today?",
        "Hell is a word in a book title, and Scunthorpe is a town.",
        "I would love to hear more about your dog.",
    ],
)
def test_safe_lines_pass(text: str) -> None:
    assert SafetyFilter().check(text) is None


def test_recently_said_is_rejected_until_it_falls_out_of_memory() -> None:
    safety = SafetyFilter(recent=2)
    safety.remember("What is your favourite food?")
    assert safety.check("what is your FAVOURITE food") == "repetition: said recently"
    safety.remember("One.")
    safety.remember("Two.")
    assert safety.check("What is your favourite food?") is None


def test_custom_blocklist() -> None:
    safety = SafetyFilter(blocklist=["broccoli"])
    assert safety.check("Let us eat broccoli") == "blocklist: 'broccoli'"
    assert safety.check("You are stupid") is None


def _answer(text: str, *alternatives: str) -> PolicyResponse:
    return PolicyResponse(
        text=text,
        source="gpt",
        alternatives=tuple((a, 0.1 * i) for i, a in enumerate(alternatives)),
    )


def test_a_safe_choice_is_spoken_as_it_is_and_the_fallback_is_not_asked() -> None:
    asked: list[int] = []
    choice = choose_safe(
        _answer("How was your trip?"), SafetyFilter(), lambda: asked.append(1) or _answer("x")
    )
    assert choice.response.text == "How was your trip?" and not choice.fell_back
    assert choice.rejected == () and asked == []


def test_a_rejected_choice_is_replaced_by_the_first_safe_alternative() -> None:
    choice = choose_safe(
        _answer("You are stupid.", "shut up now", "What did you eat?", "Nice!"),
        SafetyFilter(),
        lambda: PolicyResponse(text="fallback line", source="rules"),
    )
    assert choice.response.text == "What did you eat?"
    assert choice.response.predicted_reward == pytest.approx(0.1)
    assert choice.response.alternatives == () and not choice.fell_back
    assert [r.split(": ")[1] for r in choice.rejected] == ["blocklist", "blocklist"]


def test_when_every_candidate_is_rejected_the_fallback_answers() -> None:
    choice = choose_safe(
        _answer("idiot", "moron"),
        SafetyFilter(),
        lambda: PolicyResponse(text="Tell me about your day.", source="rules"),
        rejected=["deadline 300 ms passed"],
    )
    assert choice.fell_back and choice.response.text == "Tell me about your day."
    assert choice.response.source == "fallback(safety: blocklist: 'moron')"
    assert choice.rejected[0] == "deadline 300 ms passed" and len(choice.rejected) == 3


def test_a_rejected_fallback_gives_way_to_a_safe_line_not_said_recently() -> None:
    safety = SafetyFilter()
    safety.remember(SAFE_LINES[0])
    choice = choose_safe(
        _answer("crap"), safety, lambda: PolicyResponse(text="damn it", source="rules")
    )
    assert choice.response.text == SAFE_LINES[1] and choice.response.source == "safe-line"
    assert choice.rejected[-1].startswith("fallback: blocklist")
