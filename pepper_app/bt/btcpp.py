"""BehaviorTree.CPP v4 compatibility: its spellings read as py_trees', and a Groot2 model.

The trees in `trees/` are written in py_trees 2.6's XML dialect (a
`BTCPP_format="4"` root, `<Include file>`, composites with `memory`,
`FailureIsSuccess`, `Repeat num_success`). Trees written with BT.CPP's own
spellings load too: `normalise` rewrites, in place, every element that has a
py_trees equivalent, so the checker and the builder only ever see one dialect:

    BT.CPP                            py_trees 2.6
    <include path="f.xml"/>           <Include file="f.xml"/>
    <SequenceWithMemory>              <Sequence memory="true">
    <ReactiveSequence>                <Sequence memory="false">
    <Fallback>                        <Selector memory="true">
    <ReactiveFallback>                <Selector memory="false">
    <ForceSuccess>                    <FailureIsSuccess>
    <ForceFailure>                    <SuccessIsFailure>
    <Repeat num_cycles="N">           <Repeat num_success="N">
    <RetryUntilSuccessful num_attempts="N">  <Retry num_failures="N">

`nodes_model` writes the `<TreeNodesModel>` of the leaf registry (every leaf with
its input and output ports and its constructor parameters), so Groot2 can load
and edit the trees that use them. Pure functions; no state.
"""

from __future__ import annotations

import inspect
import sys
import xml.etree.ElementTree as ET
from collections.abc import Callable, Mapping
from typing import Any

from py_trees.ports import PortsMixin

BTCPP_COMPOSITES: dict[str, tuple[str, str | None]] = {
    "SequenceWithMemory": ("Sequence", "true"),
    "ReactiveSequence": ("Sequence", "false"),
    "ReactiveFallback": ("Selector", "false"),
}
"""BT.CPP composite -> (py_trees tag, memory); None keeps the element's own `memory`."""

BTCPP_DECORATORS: dict[str, tuple[str, dict[str, str]]] = {
    "ForceSuccess": ("FailureIsSuccess", {}),
    "ForceFailure": ("SuccessIsFailure", {}),
    "RetryUntilSuccessful": ("Retry", {"num_attempts": "num_failures"}),
}
"""BT.CPP decorator -> (py_trees tag, attribute renames)."""

REPEAT_RENAMES: dict[str, str] = {"num_cycles": "num_success"}
CONDITIONS: frozenset[str] = frozenset({"LinksUp", "PersonPresent", "RobotConnected", "TurnBudget"})
"""Leaves that only check (Groot2 draws them as conditions); every other leaf is an action."""


def normalise(root: ET.Element) -> None:
    """Rewrite BT.CPP spellings under `root` into py_trees' dialect, in place.

    A `<Fallback>` without `memory` gets BT.CPP's semantics (`memory="true"`: a
    RUNNING child is resumed, not re-ticked from the first). A `<Sequence>` must
    still say `memory` (the loader's rule): BT.CPP's plain Sequence is
    `memory="true"`, its ReactiveSequence `memory="false"`, and the two are easy
    to confuse.
    Elements keep their identity, so line numbers recorded per element stay valid.
    """
    for child in root:
        if child.tag == "include":
            child.tag = "Include"
            if "path" in child.attrib:
                child.attrib["file"] = child.attrib.pop("path")
    for elem in root.iter():
        tag = elem.tag
        if tag in BTCPP_COMPOSITES:
            new, memory = BTCPP_COMPOSITES[tag]
            elem.tag = new
            if memory is not None:
                elem.attrib["memory"] = memory
        elif tag == "Fallback":
            elem.tag = "Selector"
            elem.attrib.setdefault("memory", "true")
        elif tag in BTCPP_DECORATORS:
            new, renames = BTCPP_DECORATORS[tag]
            elem.tag = new
            _rename(elem, renames)
        elif tag == "Repeat":
            _rename(elem, REPEAT_RENAMES)


def _rename(elem: ET.Element, renames: Mapping[str, str]) -> None:
    for old, new in renames.items():
        if old in elem.attrib:
            elem.attrib[new] = elem.attrib.pop(old)


def nodes_model(
    registry: Mapping[str, type[PortsMixin]],
    params: Mapping[str, Mapping[str, Any]],
    type_name: Callable[[Any], str],
) -> str:
    """The BT.CPP v4 `<TreeNodesModel>` of `registry`, as an XML document.

    Args:
        registry: XML tag -> leaf class.
        params: XML tag -> the leaf's constructor parameters (`inspect.Parameter`
            by name), written as input ports with their defaults.
        type_name: how a port's or parameter's type is named (the tree loader's
            `type_name`, so Groot2 shows the names its error messages use); an
            unannotated parameter is a "string".

    Returns:
        `<root BTCPP_format="4"><TreeNodesModel>...</TreeNodesModel></root>`, indented.
    """
    root = ET.Element("root", {"BTCPP_format": "4"})
    model = ET.SubElement(root, "TreeNodesModel")
    for tag, cls in registry.items():
        kind = "Condition" if tag in CONDITIONS else "Action"
        node = ET.SubElement(model, kind, {"ID": tag})
        for name, info in cls.input_ports().items():
            attrs = {"name": name, "type": type_name(info.data_type)}
            if info.has_default:
                attrs["default"] = str(info.default_value)
            ET.SubElement(node, "input_port", attrs).text = info.description or None
        for name, info in cls.output_ports().items():
            attrs = {"name": name, "type": type_name(info.data_type)}
            ET.SubElement(node, "output_port", attrs).text = info.description or None
        for name, param in params.get(tag, {}).items():
            annotation = param.annotation
            kind = "string" if annotation is inspect.Parameter.empty else type_name(annotation)
            attrs = {"name": name, "type": kind}
            if param.default is not inspect.Parameter.empty:
                attrs["default"] = str(param.default)
            ET.SubElement(node, "input_port", attrs).text = "parameter"
        doc = _summary(cls)
        if doc:
            ET.SubElement(node, "MetadataFields").append(
                ET.Element("Metadata", {"description": " ".join(doc.split())})
            )
    ET.indent(root)
    return ET.tostring(root, encoding="unicode", xml_declaration=True) + "\n"


def _summary(cls: type) -> str:
    """The leaf's one-line description: its own docstring's, else its module's."""
    own = cls.__dict__.get("__doc__") or sys.modules[cls.__module__].__doc__ or ""
    return " ".join(own.strip().split("\n\n")[0].split())
