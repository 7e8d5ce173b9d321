"""benchmarks/bench_stt.py: bad arguments are refused on one line, before any audio is made."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_stt.py"


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--beam-size", "0"], "--beam-size: [listen]: field 'beam_size' = 0: expected a number"),
        (["--beam-size", "17"], "--beam-size: [listen]: field 'beam_size' = 17"),
        (["--early-decode-s", "0.4"], "--early-decode-s: [listen]: field 'early_decode_s' = 0.4"),
        (["--voices", "choir"], "unknown or no voices/engines ['choir']"),
        (["--dev", "--long"], "--dev and --long are two sentence sets"),
    ],
)
def test_bad_arguments_are_refused_on_one_line(argv: list[str], message: str) -> None:
    proc = subprocess.run(
        [sys.executable, str(BENCH), *argv], capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 2, proc.stderr
    assert message in proc.stderr
    assert "Traceback" not in proc.stderr
    assert proc.stdout == ""  # nothing rendered or decoded
