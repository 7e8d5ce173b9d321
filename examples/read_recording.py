"""Read a session's rerun recording back: which entities it logged and the transcript.

Give it a recording (`pepper-app run --record runs/demo.rrd`), or let it run a
short simulated session first. The recording is read with `rerun.chunk`, the same
way the tests check it, so no viewer is needed.

    python examples/read_recording.py                  # records a 2-turn session first
    python examples/read_recording.py runs/demo.rrd
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from collections import Counter
from pathlib import Path

import rerun.chunk as rc


def record_a_session(path: Path) -> None:
    """A 2-turn rule-based session on the simulator, recorded to `path`."""
    from pepper_app.policy.config import PolicyConfig
    from pepper_app.session.app_config import AppConfig, RuntimeConfig
    from pepper_app.session.assembly import LaunchOptions, run_session

    config = AppConfig(runtime=RuntimeConfig(turns=2, seed=5), policy=PolicyConfig(kind="rules"))
    options = LaunchOptions(backend="sim", record=path, db=path.with_suffix(".sqlite"))
    run_session(config, options, out=None)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("recording", nargs="?", type=Path, help="an .rrd file")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        path = args.recording
        if path is None:
            path = Path(tmp) / "session.rrd"
            record_a_session(path)
        if not path.is_file():
            sys.stderr.write(f"read_recording: {path}: no such file\n")
            return 2
        rows: Counter[str] = Counter()
        lines: list[tuple[int, str]] = []
        for chunk in rc.RrdReader(path).store().stream().filter(is_static=False).to_chunks():
            for row in chunk.to_record_batch().to_pylist():
                rows[chunk.entity_path] += 1
                text = row.get("TextLog:text")
                if text and chunk.entity_path.startswith("/transcript"):
                    lines.append((int(row.get("tick") or 0), str(text[0])))
    print(f"{path}: {sum(rows.values())} rows over {len(rows)} entities")
    for entity, n in sorted(rows.items())[:15]:
        print(f"  {entity}: {n}")
    print("transcript:")
    for _, text in sorted(lines):
        print(f"  {text}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
