"""Load an XML behaviour tree into py_trees, or say precisely what is wrong with it.

Trees are py_trees 2.6's XML dialect under a `<root BTCPP_format="4">`; BT.CPP's
own spellings are rewritten into it first (`pepper_app.bt.btcpp.normalise`). py_trees
2.6's experimental parser builds the tree (typed ports, `{key}`
remapping, `<SubTree>`, `<Include>`), but its errors are generic and some
mistakes only surface at tick time. So the XML is checked first, with line
numbers: the root element, every tag against the behaviour registry and the
built-in composites/decorators, every node named (names become rerun entity
paths, so they must be stable), every attribute a declared port or constructor
parameter, constants convertible to the declared type, required input ports
given. After building, each blackboard key's writers and readers must agree
on the type. Every problem is a `TreeError` naming the file, the line and node,
and what was expected.
"""

from __future__ import annotations

import codecs
import copy
import inspect
import tempfile
import types
import typing
import xml.etree.ElementTree as ET
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, get_args, get_origin
from xml.parsers import expat

import py_trees
from py_trees.parsers import behaviour_tree_xml as btxml
from py_trees.ports import PortsMixin
from py_trees.ports_utils import convert_str_to_type

from behaviours.registry import REGISTRY
from pepper_app.bt import btcpp
from pepper_app.core.errors import PepperAppError
from trees import find_tree

COMPOSITES: dict[str, frozenset[str]] = {
    "sequence": frozenset({"name", "memory"}),
    "selector": frozenset({"name", "memory"}),
    "fallback": frozenset({"name", "memory"}),
    "parallel": frozenset({"name", "policy"}),
}
PARALLEL_POLICIES = ("success_on_all", "success_on_one")
REJECTED_DECORATORS: dict[str, str] = {
    "eternalguard": 'it needs a Python callable; put a guard leaf first in a memory="false" '
    "Sequence instead",
    "timeout": "it reads the wall clock, not the session clock; use the leaf's own timeout "
    "(e.g. Listen timeout_s)",
}
DECORATORS: dict[str, type[py_trees.decorators.Decorator]] = {
    tag: cls for tag, cls in btxml.DECORATOR_NODES.items() if tag not in REJECTED_DECORATORS
}
TOP_LEVEL = ("BehaviorTree", "Include", "Import", "TreeNodesModel")
_RESERVED_PARAMS = frozenset(
    {"self", "name", "behaviour_class_name", "kwargs", "child", "children"}
)


MAX_DEPTH = 200
"""Deepest element nesting a tree file may have (py_trees builds trees recursively)."""


class TreeError(PepperAppError):
    """A tree file is malformed or does not fit the behaviours it names."""

    exit_code = 2

    def __init__(
        self, path: Path | str, message: str, *, line: int | None = None, node: str | None = None
    ) -> None:
        self.path = Path(path)
        self.line = line
        self.node = node
        self.detail = message
        where = f"{path}:{line}" if line is not None else str(path)
        what = f"{node}: " if node else ""
        super().__init__(f"{where}: {what}{message}")


@dataclass(frozen=True)
class LoadedTree:
    """A tree built from its XML file: the root behaviour, the file and its tree id."""

    root: py_trees.behaviour.Behaviour
    path: Path
    tree_id: str

    @property
    def name(self) -> str:
        return self.path.stem


@dataclass
class _Document:
    path: Path
    root: ET.Element
    lines: dict[ET.Element, int]


def load_tree(
    name_or_path: str | Path, registry: Mapping[str, type[PortsMixin]] = REGISTRY
) -> LoadedTree:
    """Check and build the tree named `name_or_path` (a shipped name or an XML path).

    Args:
        name_or_path: a tree in `trees/` by name, or a path to an XML file.
        registry: the leaves a tree may use, by XML tag.

    Returns:
        The built tree, not yet set up (its leaves have no services).

    Raises:
        TreeError: the file is missing, malformed or in an encoding it cannot be
            read in, names an unknown node, or its ports or attributes do not fit;
            the message names file, node and line.
    """
    path = find_tree(name_or_path)
    documents = _read_with_includes(path)
    main = documents[0]
    trees: dict[str, tuple[_Document, ET.Element]] = {}
    for doc in documents:
        for bt in doc.root.findall("BehaviorTree"):
            tree_id = bt.attrib.get("ID")
            if not tree_id:
                raise TreeError(
                    doc.path, "<BehaviorTree> needs an ID attribute", line=doc.lines[bt]
                )
            if tree_id in trees:
                raise TreeError(
                    doc.path,
                    f"<BehaviorTree ID={tree_id!r}> is defined twice "
                    f"(also in {trees[tree_id][0].path.name})",
                    line=doc.lines[bt],
                )
            trees[tree_id] = (doc, bt)
    tree_id = _main_tree_id(main, trees)
    checker = _Checker(registry, trees)
    for doc, bt in trees.values():
        checker.check_behaviour_tree(doc, bt)
    try:
        with tempfile.TemporaryDirectory(prefix="pepper-tree-") as tmp:
            main_copy = _write_normalised(documents, Path(tmp))
            root = btxml.parse_behaviour_tree_xml(
                str(main_copy), main_tree_id=tree_id, node_registry=dict(registry)
            )
    except (ValueError, KeyError, TypeError, AssertionError, RuntimeError, OSError) as exc:
        raise TreeError(path, f"cannot build the tree: {exc}") from exc
    except btxml.XMLParserError as exc:
        raise TreeError(path, f"cannot build the tree: {exc}") from exc
    _check_wiring(path, root)
    return LoadedTree(root=root, path=path, tree_id=tree_id)


def _write_normalised(documents: list[_Document], into: Path) -> Path:
    """Write the checked, normalised documents for py_trees' builder; the main one's path.

    py_trees reads files, not elements, so each document is written under `into`
    with its includes pointing at the other copies.
    """
    copies = {doc.path.resolve(): into / f"{i}-{doc.path.name}" for i, doc in enumerate(documents)}
    for doc in documents:
        root = copy.deepcopy(doc.root)
        for inc in root:
            if inc.tag in ("Include", "Import"):
                src = inc.attrib.pop("src", None) or inc.attrib["file"]
                inc.attrib["file"] = str(copies[(doc.path.resolve().parent / src).resolve()])
        ET.ElementTree(root).write(copies[doc.path.resolve()], encoding="utf-8")
    return copies[documents[0].path.resolve()]


ENCODINGS_EXPECTED = (
    "expected UTF-8 (or UTF-16, or a single-byte encoding such as ISO-8859-1 or windows-1252)"
)
"""What a tree file's encoding must be, as the loader's messages say it."""

_UTF8_BOM = codecs.BOM_UTF8


def _shown(text: str, limit: int = 40) -> str:
    """`text` quoted for a one-line message, cut to `limit` characters."""
    return repr(text if len(text) <= limit else text[:limit] + "...")


def _read(path: Path) -> _Document:
    """Parse one tree file with expat directly, to keep each element's line number.

    Raises:
        TreeError: for any bytes that are not a well-formed tree document: an
            unreadable file, an encoding that the XML declaration names but that
            Python does not know, cannot decode here (a multi-byte codec other than
            UTF-8/UTF-16) or that contradicts the file's byte-order mark, bytes not
            valid in the encoding, malformed XML, a DTD, nesting deeper than
            `MAX_DEPTH`, or a top level that is not `<root BTCPP_format="4">`.
            Never another exception.
    """
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise TreeError(path, f"cannot read the tree file ({exc.strerror})") from exc
    parser = expat.ParserCreate()
    builder = ET.TreeBuilder()
    lines: dict[ET.Element, int] = {}
    depth = 0

    def start(tag: str, attrs: dict[str, str]) -> None:
        nonlocal depth
        depth += 1
        if depth > MAX_DEPTH:
            raise TreeError(
                path, f"elements nested more than {MAX_DEPTH} deep", line=parser.CurrentLineNumber
            )
        lines[builder.start(tag, attrs)] = parser.CurrentLineNumber

    def end(tag: str) -> None:
        nonlocal depth
        depth -= 1
        builder.end(tag)

    def doctype(name: str, *_: object) -> None:
        # Entities (a billion laughs, an external file) are never needed by a tree.
        raise TreeError(
            path,
            f"a DOCTYPE/DTD (<!DOCTYPE {name} ...>) is not allowed in a tree file: "
            "no entity declarations",
            line=parser.CurrentLineNumber,
        )

    declared: list[str] = []

    def xml_declaration(version: str, encoding: str | None, standalone: int) -> None:
        # Called before expat looks the encoding up, so a failure can name it.
        if encoding is None:
            return
        declared.append(encoding)
        if data.startswith(_UTF8_BOM):
            try:
                name = codecs.lookup(encoding).name
            except LookupError:
                return  # expat's own lookup fails next, and is reported below
            if name not in ("utf-8", "utf-8-sig"):
                raise TreeError(
                    path,
                    f"the file starts with a UTF-8 byte-order mark, but its XML declaration "
                    f"says encoding={_shown(encoding)}: expected the two to agree "
                    '(encoding="UTF-8", or no byte-order mark)',
                    line=parser.CurrentLineNumber,
                )

    parser.StartElementHandler = start
    parser.EndElementHandler = end
    parser.CharacterDataHandler = builder.data
    parser.StartDoctypeDeclHandler = doctype
    parser.EntityDeclHandler = lambda name, *_: doctype(name)
    parser.XmlDeclHandler = xml_declaration
    try:
        parser.Parse(data, True)
    except LookupError as exc:
        # The declared encoding is unknown to Python, or not a text encoding (rot13, hex).
        named = f"encoding {_shown(declared[0])}" if declared else "the file's encoding"
        raise TreeError(
            path,
            f"the XML declaration names {named}, which is not a known text encoding: "
            + ENCODINGS_EXPECTED,
            line=parser.CurrentLineNumber,
        ) from exc
    except ValueError as exc:
        # UnicodeError included: a codec expat cannot use ("multi-byte encodings are
        # not supported": shift_jis, utf-7, utf-32) or one that fails on any byte (idna).
        named = f"encoding {_shown(declared[0])}" if declared else "the file's encoding"
        raise TreeError(
            path,
            f"the XML declaration names {named}, which cannot be read here "
            f"({_shown(str(exc), 80)}): " + ENCODINGS_EXPECTED,
            line=parser.CurrentLineNumber,
        ) from exc
    except expat.ExpatError as exc:
        raise TreeError(
            path,
            f"malformed XML: {expat.ErrorString(exc.code)} (column {exc.offset + 1})",
            line=exc.lineno,
        ) from exc
    root = builder.close()
    btcpp.normalise(root)
    _check_top_level(path, root, lines)
    return _Document(path, root, lines)


def _check_top_level(path: Path, root: ET.Element, lines: dict[ET.Element, int]) -> None:
    """Raise `TreeError` unless `root` is `<root BTCPP_format="4">` over known elements."""
    if root.tag != "root":
        raise TreeError(
            path, f'top element is <{root.tag}>: expected <root BTCPP_format="4">', line=1
        )
    if root.attrib.get("BTCPP_format") != "4":
        raise TreeError(
            path,
            f'BTCPP_format={root.attrib.get("BTCPP_format")!r}: expected BTCPP_format="4"',
            line=lines[root],
        )
    for child in root:
        if child.tag not in TOP_LEVEL:
            raise TreeError(
                path,
                f"unexpected <{child.tag}> under <root>: expected one of "
                + ", ".join(f"<{t}>" for t in TOP_LEVEL),
                line=lines[child],
            )


def _read_with_includes(path: Path) -> list[_Document]:
    documents: list[_Document] = []
    seen: set[Path] = set()
    pending = [path]
    while pending:
        current = pending.pop(0).resolve()
        if current in seen:
            continue
        seen.add(current)
        doc = _read(current)
        documents.append(doc)
        for inc in doc.root:
            if inc.tag not in ("Include", "Import"):
                continue
            src = inc.attrib.get("file") or inc.attrib.get("src")
            if not src:
                raise TreeError(
                    current, f'<{inc.tag}> needs a file="..." attribute', line=doc.lines[inc]
                )
            target = (current.parent / src).resolve()
            if not target.is_file():
                raise TreeError(
                    current,
                    f"<{inc.tag} file={src!r}>: no such file {target}",
                    line=doc.lines[inc],
                )
            pending.append(target)
    return documents


def _main_tree_id(main: _Document, trees: Mapping[str, tuple[_Document, ET.Element]]) -> str:
    own = [bt.attrib.get("ID", "") for bt in main.root.findall("BehaviorTree")]
    tree_id = main.root.attrib.get("main_tree_to_execute")
    if tree_id is None:
        if len(own) != 1:
            raise TreeError(
                main.path,
                f"{len(own)} <BehaviorTree> elements and no main_tree_to_execute: "
                'expected main_tree_to_execute="ID" on <root>',
                line=main.lines[main.root],
            )
        return own[0]
    if tree_id not in trees:
        raise TreeError(
            main.path,
            f"main_tree_to_execute={tree_id!r}: expected one of {', '.join(sorted(trees))}",
            line=main.lines[main.root],
        )
    return tree_id


def leaf_parameters(cls: type) -> dict[str, inspect.Parameter]:
    """Constructor parameters an XML attribute may set, across the MRO, by name."""
    found: dict[str, inspect.Parameter] = {}
    for klass in cls.__mro__:
        init = klass.__dict__.get("__init__")
        if init is None:
            continue
        hints = typing.get_type_hints(init)
        for pname, param in inspect.signature(init).parameters.items():
            if pname in _RESERVED_PARAMS or param.kind in (param.VAR_POSITIONAL, param.VAR_KEYWORD):
                continue
            found.setdefault(pname, param.replace(annotation=hints.get(pname, param.empty)))
    return found


def leaf_attributes(cls: type[PortsMixin]) -> dict[str, list[str]]:
    """What an XML element of this leaf accepts: its ports and parameters, described."""

    def port(name: str, info: Any) -> str:
        need = "" if info.required and not info.has_default else " (optional)"
        default = f" = {info.default_value!r}" if info.has_default else ""
        return f"{name}: {type_name(info.data_type)}{default}{need}"

    def param(name: str, p: Any) -> str:
        default = "" if p.default is inspect.Parameter.empty else f" = {p.default!r}"
        return f"{name}: {type_name(p.annotation)}{default}"

    return {
        "inputs": [port(n, i) for n, i in cls.input_ports().items()],
        "outputs": [port(n, i) for n, i in cls.output_ports().items()],
        "parameters": [param(n, p) for n, p in leaf_parameters(cls).items()],
    }


def port_keys(root: py_trees.behaviour.Behaviour) -> list[tuple[str, str, str]]:
    """(node, port, blackboard key) for every port in the built tree, in tree order.

    A port the XML does not wire gets a key private to its node: shown as "-".
    """
    rows: list[tuple[str, str, str]] = []
    for node in root.iterate():
        if isinstance(node, PortsMixin):
            for name in (*node.input_ports(), *node.output_ports()):
                key = node._get_blackboard_key(name)
                rows.append((node.name, name, "-" if str(node.id) in key else key))
    return rows


def type_name(tp: Any) -> str:
    """A type as a person reads it (`str`, `int | None`, `list[str]`): error messages, models."""
    origin = get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        return " | ".join(type_name(a) for a in get_args(tp))
    if origin is not None:
        return f"{origin.__name__}[{', '.join(type_name(a) for a in get_args(tp))}]"
    if tp is type(None):
        return "None"
    return getattr(tp, "__name__", str(tp))


def _converts(value: str, tp: Any) -> bool:
    try:
        ok, _ = convert_str_to_type(value, tp)
    except (ValueError, TypeError):
        return False
    return bool(ok)


class _Checker:
    def __init__(
        self,
        registry: Mapping[str, type[PortsMixin]],
        trees: Mapping[str, tuple[_Document, ET.Element]],
    ) -> None:
        self.registry = registry
        self.trees = trees

    def check_behaviour_tree(self, doc: _Document, bt: ET.Element) -> None:
        children = list(bt)
        if len(children) != 1:
            raise TreeError(
                doc.path,
                f"<BehaviorTree ID={bt.attrib['ID']!r}> has {len(children)} children: "
                "expected exactly one root node",
                line=doc.lines[bt],
            )
        self._check(doc, children[0])

    def _fail(self, doc: _Document, elem: ET.Element, message: str) -> TreeError:
        name = elem.attrib.get("name")
        node = f"<{elem.tag} name={name!r}>" if name else f"<{elem.tag}>"
        return TreeError(doc.path, message, line=doc.lines.get(elem), node=node)

    def _check(self, doc: _Document, elem: ET.Element) -> None:
        tag = elem.tag
        low = tag.lower()
        if "name" not in elem.attrib or not elem.attrib["name"].strip():
            raise self._fail(
                doc, elem, 'has no name: every node needs name="..." (stable rerun entity paths)'
            )
        if tag in self.registry:
            self._check_leaf(doc, elem, self.registry[tag])
        elif low in COMPOSITES:
            self._check_composite(doc, elem, low)
        elif low in REJECTED_DECORATORS:
            raise self._fail(
                doc, elem, f"<{tag}> is not supported here: {REJECTED_DECORATORS[low]}"
            )
        elif low in DECORATORS:
            self._check_decorator(doc, elem, DECORATORS[low])
        elif low == "subtree":
            self._check_subtree(doc, elem)
        else:
            leaves = ", ".join(sorted(self.registry))
            raise self._fail(
                doc,
                elem,
                f"unknown node type <{tag}>: expected a behaviour ({leaves}), a composite "
                "(Sequence, Selector, Fallback, Parallel), a decorator "
                f"({', '.join(sorted(c.__name__ for c in DECORATORS.values()))}) or <SubTree>",
            )
        for child in elem:
            self._check(doc, child)

    def _check_leaf(self, doc: _Document, elem: ET.Element, cls: type[PortsMixin]) -> None:
        if len(elem):
            raise self._fail(doc, elem, f"<{elem.tag}> is a leaf: expected no child nodes")
        inputs = cls.input_ports()
        outputs = cls.output_ports()
        params = leaf_parameters(cls)
        for key, value in elem.attrib.items():
            if key == "name":
                continue
            if key in inputs or key in outputs:
                port = inputs.get(key) or outputs[key]
                try:
                    is_ref = btxml.is_key(value) is not None
                except ValueError:
                    raise self._fail(
                        doc, elem, f"port {key!r} = {value!r}: malformed key, expected {{name}}"
                    ) from None
                if is_ref:
                    continue
                if key in outputs:
                    raise self._fail(
                        doc,
                        elem,
                        f"output port {key!r} = {value!r}: expected a key like {{{key}}}",
                    )
                if not _converts(value, port.data_type):
                    raise self._fail(
                        doc,
                        elem,
                        f"port {key!r} = {value!r}: expected a {type_name(port.data_type)} "
                        f"value or a {{key}}",
                    )
            elif key in params:
                annotation = params[key].annotation
                if "{" in value or "}" in value:
                    raise self._fail(
                        doc, elem, f"parameter {key!r} = {value!r}: expected a constant, not a key"
                    )
                if annotation is not inspect.Parameter.empty and not _converts(value, annotation):
                    raise self._fail(
                        doc,
                        elem,
                        f"parameter {key!r} = {value!r}: expected a {type_name(annotation)}",
                    )
            else:
                known = sorted(set(inputs) | set(outputs))
                raise self._fail(
                    doc,
                    elem,
                    f"unknown attribute {key!r}: expected a port ({', '.join(known) or 'none'}) "
                    f"or a parameter ({', '.join(sorted(params)) or 'none'})",
                )
        for key, port in inputs.items():
            if port.required and not port.has_default and key not in elem.attrib:
                raise self._fail(
                    doc,
                    elem,
                    f'missing input port {key!r}: expected {key}="{{key}}" or a '
                    f"{type_name(port.data_type)} value",
                )

    def _check_composite(self, doc: _Document, elem: ET.Element, low: str) -> None:
        allowed = COMPOSITES[low]
        for key in elem.attrib:
            if key not in allowed:
                raise self._fail(
                    doc, elem, f"unknown attribute {key!r}: expected {', '.join(sorted(allowed))}"
                )
        if low != "parallel":
            memory = elem.attrib.get("memory")
            if memory not in ("true", "false"):
                raise self._fail(
                    doc,
                    elem,
                    f'memory={memory!r}: expected memory="true" (resume the running child) '
                    'or memory="false" (re-check every child each tick)',
                )
        elif elem.attrib.get("policy", "success_on_one") not in PARALLEL_POLICIES:
            raise self._fail(
                doc,
                elem,
                f"policy={elem.attrib['policy']!r}: expected one of {', '.join(PARALLEL_POLICIES)}",
            )
        if not len(elem):
            raise self._fail(doc, elem, f"<{elem.tag}> has no children: expected at least one")

    def _check_decorator(self, doc: _Document, elem: ET.Element, cls: type) -> None:
        if len(elem) != 1:
            raise self._fail(
                doc, elem, f"decorator <{elem.tag}> has {len(elem)} children: expected exactly one"
            )
        params = leaf_parameters(cls)
        for key, value in elem.attrib.items():
            if key == "name":
                continue
            if key not in params:
                raise self._fail(
                    doc,
                    elem,
                    f"unknown attribute {key!r}: expected {', '.join(sorted(params)) or 'none'}",
                )
            annotation = params[key].annotation
            if annotation is not inspect.Parameter.empty and not _converts(value, annotation):
                raise self._fail(
                    doc, elem, f"parameter {key!r} = {value!r}: expected a {type_name(annotation)}"
                )
        for key, param in params.items():
            if param.default is inspect.Parameter.empty and key not in elem.attrib:
                raise self._fail(doc, elem, f"missing parameter {key!r} of <{elem.tag}>")

    def _check_subtree(self, doc: _Document, elem: ET.Element) -> None:
        if len(elem):
            raise self._fail(doc, elem, "<SubTree> takes no child nodes")
        tree_id = elem.attrib.get("ID")
        if tree_id not in self.trees:
            raise self._fail(
                doc,
                elem,
                f"ID={tree_id!r}: expected the ID of a <BehaviorTree> "
                f"({', '.join(sorted(self.trees))})",
            )
        for key, value in elem.attrib.items():
            if key in ("ID", "name"):
                continue
            try:
                btxml.is_key(value)
            except ValueError:
                raise self._fail(
                    doc, elem, f"remapping {key}={value!r}: malformed key, expected {{name}}"
                ) from None


def _accepts(reader: Any, writer: Any) -> bool:
    """Whether every value a `writer` port may hold is valid for a `reader` port."""
    writers = get_args(writer) if get_origin(writer) is not None else (writer,)
    readers = get_args(reader) if get_origin(reader) is not None else (reader,)
    return all(
        any(isinstance(w, type) and isinstance(r, type) and issubclass(w, r) for r in readers)
        for w in writers
    )


def _check_wiring(path: Path, root: py_trees.behaviour.Behaviour) -> None:
    """Each blackboard key: its writers' types must suit its readers; readers need a writer."""
    writers: dict[str, list[tuple[str, str, Any]]] = {}
    readers: dict[str, list[tuple[str, str, Any]]] = {}
    for node in root.iterate():
        if not isinstance(node, PortsMixin):
            continue
        for port, info in node.output_ports().items():
            writers.setdefault(node._get_blackboard_key(port), []).append(
                (node.name, port, info.data_type)
            )
        for port, info in node.input_ports().items():
            key = node._get_blackboard_key(port)
            if not key.endswith("__const"):
                readers.setdefault(key, []).append((node.name, port, info.data_type))
    for key, reads in readers.items():
        for r_node, r_port, r_type in reads:
            for w_node, w_port, w_type in writers.get(key, []):
                if not _accepts(r_type, w_type):
                    raise TreeError(
                        path,
                        f"port {r_port!r} reads {key} as {type_name(r_type)}, but "
                        f"'{w_node}' writes it from port {w_port!r} as {type_name(w_type)}",
                        node=f"'{r_node}'",
                    )
    for key, reads in readers.items():
        if key in writers:
            continue
        for r_node, r_port, _ in reads:
            node = next(n for n in root.iterate() if n.name == r_node)
            assert isinstance(node, PortsMixin)
            info = node.input_ports()[r_port]
            if info.required and not info.has_default:
                raise TreeError(
                    path,
                    f"input port {r_port!r} reads {key}, but no node writes it: expected an "
                    "output port wired to the same {key}",
                    node=f"'{r_node}'",
                )
