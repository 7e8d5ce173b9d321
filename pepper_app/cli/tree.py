"""`pepper-app tree list|show|leaves|models`: the behaviour trees, checked, and their leaves.

Examples:
  pepper-app tree list
  pepper-app tree show session
  pepper-app tree show baseline --dot baseline.dot
  pepper-app tree show my_tree.xml --ports --json
  pepper-app tree leaves
  pepper-app tree models --out pepper_nodes.xml

`models` writes BT.CPP's TreeNodesModel of every leaf (ports and parameters), for
Groot2: load it beside a tree to edit the tree there.

`show` loads the tree exactly as `run` does, so it is also the way to check a
tree you edit: a mistake is reported with the file, line, node and what was
expected, and the exit status is 2.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any


def add_parser(sub: Any) -> None:
    """Register `pepper-app tree list|show|leaves|models` on the sub-parsers `sub`."""
    parser = sub.add_parser(
        "tree",
        help="list, show and check behaviour trees",
        description=__doc__.split("\n\n")[0],
        epilog=__doc__.split("\n", 2)[2],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    actions = parser.add_subparsers(dest="tree_verb", metavar="ACTION")
    actions.required = True
    listing = actions.add_parser("list", help="the shipped trees")
    listing.add_argument("--json", action="store_true", help="print a one-line JSON summary last")
    listing.set_defaults(handler=run)
    show = actions.add_parser("show", help="print a tree (unicode), optionally write DOT")
    show.add_argument("tree", metavar="NAME|PATH", help="tree name or XML file")
    show.add_argument("--dot", type=Path, metavar="FILE", help="also write the tree as DOT")
    show.add_argument("--ports", action="store_true", help="also list each port's blackboard key")
    show.add_argument("--json", action="store_true", help="print a one-line JSON summary last")
    show.set_defaults(handler=run)
    leaves = actions.add_parser(
        "leaves", help="the leaves a tree can use, with their ports and parameters"
    )
    leaves.add_argument("--json", action="store_true", help="print a one-line JSON summary last")
    leaves.set_defaults(handler=run)
    models = actions.add_parser(
        "models", help="write the leaves as a BT.CPP TreeNodesModel (for Groot2)"
    )
    models.add_argument(
        "--out", type=Path, metavar="FILE", help="write it here (default: standard output)"
    )
    models.add_argument("--json", action="store_true", help="print a one-line JSON summary last")
    models.set_defaults(handler=run)


def _write(flag: str, path: Path, text: str) -> None:
    from pepper_app.core.errors import UsageError

    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text, encoding="utf-8")
    except OSError as exc:
        raise UsageError(f"{flag} {path}: cannot write ({exc.strerror})") from exc


def run(args: argparse.Namespace) -> int:
    """List, check and show the trees, or describe the leaves, by sub-verb.

    Args:
        args: the parsed command line of `pepper-app tree`.

    Returns:
        The process exit code: 0 on success.

    Raises:
        UsageError: an output file cannot be written.
        PepperAppError: from the libraries it drives; `main` prints it on one line
            and exits with its code.
    """
    verbs = {"list": _list, "leaves": _leaves, "models": _models, "show": _show}
    return verbs[args.tree_verb](args)


def _list(args: argparse.Namespace) -> int:
    from pepper_app.cli.output import emit_json
    from trees import TREES_DIR, tree_names

    names = tree_names()
    for name in names:
        sys.stdout.write(f"{name}\t{TREES_DIR / (name + '.xml')}\n")
    if args.json:
        emit_json({"trees": names, "dir": str(TREES_DIR)})
    return 0


def _leaves(args: argparse.Namespace) -> int:
    from pepper_app.bt.leaf_catalogue import catalogue_text, leaf_catalogue
    from pepper_app.cli.output import emit_json

    catalogue = leaf_catalogue()
    sys.stdout.write(catalogue_text(catalogue))
    if args.json:
        emit_json({"leaves": {tag: entry.attributes for tag, entry in catalogue.items()}})
    return 0


def _show(args: argparse.Namespace) -> int:
    from pepper_app.bt.tree_view import view_tree
    from pepper_app.cli.output import emit_json

    view = view_tree(args.tree)
    sys.stdout.write(view.header() + "\n")
    sys.stdout.write(view.drawing() + "\n")
    if args.ports:
        sys.stdout.write("".join(line + "\n" for line in view.port_lines()))
    if args.dot is not None:
        _write("--dot", args.dot, view.dot())
        sys.stdout.write(f"wrote {args.dot}\n")
    if args.json:
        emit_json(view.to_dict(args.dot))
    return 0


def _models(args: argparse.Namespace) -> int:
    from behaviours.registry import REGISTRY
    from pepper_app.bt.leaf_catalogue import leaves_nodes_model
    from pepper_app.cli.output import emit_json

    text = leaves_nodes_model(REGISTRY)
    if args.out is None:
        sys.stdout.write(text)
    else:
        _write("--out", args.out, text)
        sys.stdout.write(f"wrote {args.out}: {len(REGISTRY)} leaves\n")
    if args.json:
        emit_json({"leaves": len(REGISTRY), "out": None if args.out is None else str(args.out)})
    return 0
