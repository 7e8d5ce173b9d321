"""A loaded tree as a person reads it: the unicode drawing, its ports' keys, DOT, a summary.

`view_tree(name_or_path)` loads the tree exactly as a session does (on a cleared
blackboard), so a mistake is the loader's `ConfigError` naming the file, line
and node; the `TreeView` it returns is what `pepper-app tree show` prints.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import py_trees

from pepper_app.bt.loader import LoadedTree, load_tree, port_keys


@dataclass(frozen=True)
class TreeView:
    """A loaded tree, described.

    Attributes:
        loaded: the tree as `load_tree` built it.
        nodes: how many behaviours the tree has, the root included.
        ports: (node, port, blackboard key) of every port, in tree order.
    """

    loaded: LoadedTree
    nodes: int
    ports: list[tuple[str, str, str]]

    def header(self) -> str:
        """`tree_id (path), N nodes`."""
        return f"{self.loaded.tree_id} ({self.loaded.path}), {self.nodes} nodes"

    def drawing(self) -> str:
        """The tree drawn with unicode box characters (py_trees' `unicode_tree`)."""
        return str(py_trees.display.unicode_tree(self.loaded.root))

    def port_lines(self) -> list[str]:
        """`  node.port -> key` per port."""
        return [f"  {node}.{port} -> {key}" for node, port, key in self.ports]

    def dot(self) -> str:
        """The tree as a Graphviz DOT document."""
        return str(py_trees.display.dot_tree(self.loaded.root).to_string())

    def to_dict(self, dot: Path | None = None) -> dict[str, Any]:
        """The one-line JSON summary of `tree show`; `dot` is where the DOT went, if written."""
        return {
            "tree": self.loaded.name,
            "id": self.loaded.tree_id,
            "path": str(self.loaded.path),
            "nodes": self.nodes,
            "dot": None if dot is None else str(dot),
            "ports": {f"{n}.{p}": k for n, p, k in self.ports},
        }


def view_tree(name_or_path: str | Path) -> TreeView:
    """Load the tree `name_or_path` on a cleared blackboard and describe it.

    Raises:
        ConfigError: the tree's XML is malformed or does not check (file, line, node).
    """
    py_trees.blackboard.Blackboard.clear()
    loaded = load_tree(name_or_path)
    return TreeView(loaded, len(list(loaded.root.iterate())), port_keys(loaded.root))
