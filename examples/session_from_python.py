"""Drive a simulated session from Python: configure it, watch it tick, read what was stored.

The configuration is the same typed object a TOML file becomes; `run_session`
returns the summary the CLI prints, and every turn is in the SQLite store.
`prepare` hooks the runtime before its first tick (here: count ticks and note
when each turn was stored).

    python examples/session_from_python.py --persona introvert --turns 3
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from pepper_app.policy.config import PolicyConfig
from pepper_app.record.store import SessionStore
from pepper_app.session.app_config import AppConfig, RuntimeConfig
from pepper_app.session.assembly import NO_RECORD, LaunchOptions, run_session
from pepper_app.session.runtime import Runtime


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--persona", default="introvert")
    parser.add_argument("--turns", type=int, default=3)
    parser.add_argument("--policy", choices=("rules", "gpt"), default="rules")
    args = parser.parse_args()
    config = AppConfig(
        runtime=RuntimeConfig(tree="session", turns=args.turns, seed=3),
        policy=PolicyConfig(kind=args.policy),
    )
    ticks = 0

    def prepare(runtime: Runtime) -> None:
        def count(_: Runtime) -> None:
            nonlocal ticks
            ticks += 1

        runtime.on_tick(count)

    with tempfile.TemporaryDirectory() as tmp:
        db = Path(tmp) / "sessions.sqlite"
        options = LaunchOptions(
            backend="sim", robot_overrides={"persona": args.persona}, record=NO_RECORD, db=db
        )
        summary = run_session(config, options, out=None, prepare=prepare)
        with SessionStore(db, readonly=True) as store:
            turns = store.turns(summary.session_id)
    print(f"session {summary.session_id}: {summary.status} after {ticks} ticks")
    for turn in turns:
        valence = None if turn.user_affect is None else turn.user_affect.get("valence")
        print(f"  turn {turn.index + 1} [{turn.topic}] valence {valence}")
        print(f"    person: {turn.user_text}")
        print(f"    robot:  {turn.robot_text}  ({turn.response_source})")
    return 0 if turns else 1


if __name__ == "__main__":
    raise SystemExit(main())
