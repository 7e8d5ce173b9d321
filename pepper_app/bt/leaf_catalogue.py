"""The leaves a tree can use: each one's summary, ports and parameters, and Groot2's model.

`leaf_catalogue()` describes every registered leaf (the first line of its
module's docstring, and what its XML element accepts, by kind); `catalogue_text`
is that catalogue as `pepper-app tree leaves` prints it; `leaves_nodes_model()`
is BT.CPP's TreeNodesModel of the leaves (ports and parameters), for Groot2.
"""

from __future__ import annotations

import sys
from collections.abc import Mapping
from dataclasses import dataclass

from py_trees.ports import PortsMixin

from behaviours.registry import REGISTRY
from pepper_app.bt.btcpp import nodes_model
from pepper_app.bt.loader import leaf_attributes, leaf_parameters, type_name


@dataclass(frozen=True)
class LeafEntry:
    """One leaf of the catalogue.

    Attributes:
        summary: the first line of the leaf's module docstring ("" without one).
        attributes: kind (ports, parameters) -> what the XML element accepts.
    """

    summary: str
    attributes: dict[str, list[str]]


def leaf_catalogue(
    registry: Mapping[str, type[PortsMixin]] = REGISTRY,
) -> dict[str, LeafEntry]:
    """XML tag -> its `LeafEntry`, in registry order."""
    catalogue = {}
    for tag, cls in registry.items():
        doc = (sys.modules[cls.__module__].__doc__ or "").strip().splitlines()
        catalogue[tag] = LeafEntry(doc[0] if doc else "", leaf_attributes(cls))
    return catalogue


def catalogue_text(catalogue: Mapping[str, LeafEntry]) -> str:
    """`<tag>  summary` per leaf, then one indented line per non-empty kind."""
    lines = []
    for tag, entry in catalogue.items():
        lines.append(f"<{tag}>  {entry.summary}")
        for kind, items in entry.attributes.items():
            if items:
                lines.append(f"    {kind:<11} " + "; ".join(items))
    return "".join(line + "\n" for line in lines)


def leaves_nodes_model(registry: Mapping[str, type[PortsMixin]] = REGISTRY) -> str:
    """BT.CPP's TreeNodesModel XML of every leaf of `registry`, for Groot2."""
    params = {tag: leaf_parameters(cls) for tag, cls in registry.items()}
    return nodes_model(registry, params, type_name)
