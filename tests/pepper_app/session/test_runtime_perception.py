"""The tick thread's perception state: presence, the engaged person, marks, the link."""

from __future__ import annotations

from pepper_app.core.events import ConnectionChanged, Heard, PersonArrived, PersonLeft, SpeechDone
from pepper_app.core.perception import Perception


def test_presence_follows_the_first_person() -> None:
    p = Perception()
    assert not p.person_present and p.engaged is None
    p.update([PersonArrived(1.0, "ann", 1.5), PersonArrived(1.2, "bob", 2.0)])
    assert p.engaged == "ann" and p.person_present
    p.update([PersonLeft(2.0, "bob")])
    assert p.person_present
    p.update([PersonLeft(3.0, "ann")])
    assert not p.person_present and p.engaged == "ann"
    p.update([PersonArrived(4.0, "ann", 1.0)])
    assert p.person_present


def test_since_a_mark_by_kind() -> None:
    p = Perception()
    p.update([Heard(0.5, "early", 0.9)])
    mark = p.mark()
    assert p.since(mark, Heard) == []
    assert p.update([SpeechDone(1.0, "hi"), Heard(1.1, "one", 0.8), Heard(1.2, "two", 0.7)]) == 3
    assert [h.text for h in p.since(mark, Heard)] == ["one", "two"]
    assert [e.text for e in p.since(mark, SpeechDone)] == ["hi"]
    assert p.seq == 4


def test_bounded_log_keeps_the_newest() -> None:
    p = Perception(capacity=3)
    p.update([Heard(float(i), str(i), 1.0) for i in range(10)])
    assert [h.text for h in p.since(0, Heard)] == ["7", "8", "9"]


def test_connection_changes() -> None:
    p = Perception(connected=False)
    p.update([ConnectionChanged(0.0, True)])
    assert p.connected
    p.update([ConnectionChanged(1.0, False, "lost")])
    assert not p.connected


def test_a_drop_and_return_in_one_tick_counts_as_a_loss() -> None:
    p = Perception(connected=True)
    p.update([ConnectionChanged(1.0, False, "lost"), ConnectionChanged(1.1, True, "back")])
    assert p.connected and p.link_losses == 1
    p.update([ConnectionChanged(2.0, False, "lost")])
    assert not p.connected and p.link_losses == 2


def test_since_by_exact_type_and_by_base_class_agree() -> None:
    p = Perception()
    p.update([SpeechDone(0.1, "a"), Heard(0.2, "x", 0.9)])
    mark = p.mark()
    p.update([Heard(0.3, "y", 0.9)])
    assert p.since(mark, SpeechDone) == []
    assert [h.text for h in p.since(mark, Heard)] == ["y"]
    assert [type(e).__name__ for e in p.since(0, object)] == ["SpeechDone", "Heard", "Heard"]
    p.update([SpeechDone(0.4, "b")])
    assert [e.text for e in p.since(mark, SpeechDone)] == ["b"]
