"""`pepper-app policy pretrain|train|eval|respond|prepare`: build, tune, evaluate, try the policy.

Each sub-verb lives in its own module `pepper_app.cli.policy_<sub>` with
`add_parser(subparsers)` and `run(args)`.
"""

from __future__ import annotations

import argparse
import importlib
from typing import Any

SUBVERBS: tuple[str, ...] = ("pretrain", "train", "eval", "respond", "prepare")


def add_parser(sub: Any) -> None:
    """Register `pepper-app policy pretrain|train|eval|respond|prepare` on the sub-parsers."""
    parser = sub.add_parser(
        "policy",
        help="pretrain, PPO-train and evaluate the GPT response policy",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    policy_sub = parser.add_subparsers(dest="policy_verb", metavar="SUBVERB")
    policy_sub.required = True
    for name in SUBVERBS:
        importlib.import_module(f"pepper_app.cli.policy_{name}").add_parser(policy_sub)
