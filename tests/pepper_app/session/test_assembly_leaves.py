"""Extra leaves for a session's trees: added beside the shipped ones, never over them."""

from __future__ import annotations

import pytest

from behaviours.end_turn import EndTurn
from behaviours.registry import REGISTRY
from pepper_app.core.errors import UsageError
from pepper_app.session.assembly import leaf_registry


class MyLeaf(EndTurn, register=False):
    """A leaf of a user's own (its behaviour is EndTurn's)."""


def test_an_extra_leaf_joins_the_shipped_ones() -> None:
    registry = leaf_registry({"MyLeaf": MyLeaf})
    assert registry["MyLeaf"] is MyLeaf and set(REGISTRY) < set(registry)
    assert "MyLeaf" not in REGISTRY


def test_an_extra_leaf_may_not_shadow_a_shipped_one() -> None:
    with pytest.raises(UsageError, match="<Respond>: a shipped leaf has that tag"):
        leaf_registry({"Respond": MyLeaf})


def test_an_extra_leaf_must_be_a_pepper_leaf() -> None:
    with pytest.raises(UsageError, match=r"is not a behaviours\.base\.PepperLeaf"):
        leaf_registry({"Thing": dict})  # type: ignore[dict-item]
