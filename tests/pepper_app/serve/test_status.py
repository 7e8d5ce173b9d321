"""`pepper-app serve status`: a live server is listed; an address with nothing there fails fast."""

from __future__ import annotations

import json
import subprocess
import sys
import time

from tests.pepper_app.serve.conftest import REPO, ServerProcess, free_port


def status(endpoint: str) -> subprocess.CompletedProcess[str]:
    verb = ["serve", "status", "--json", "--connect", endpoint]
    return subprocess.run(
        [sys.executable, "-m", "pepper_app.cli.main", *verb],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=60,
    )


def test_status_against_an_endpoint_where_nothing_listens_fails_at_once_on_one_line() -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    started = time.monotonic()
    done = status(endpoint)
    assert time.monotonic() - started < 30  # it used to wait for a server forever
    assert done.returncode == 2, done.stdout + done.stderr
    assert "Traceback" not in done.stderr
    (line,) = [line for line in done.stderr.splitlines() if line.strip()]
    assert "nothing answered at " + endpoint in line


def test_status_lists_a_live_policy_server() -> None:
    port = free_port()
    server = ServerProcess(
        ["serve", "policy", "--policy", "rules", "--listen", f"tcp/127.0.0.1:{port}"]
    )
    try:
        done = status(f"tcp/127.0.0.1:{port}")
    finally:
        server.stop()
    assert done.returncode == 0, done.stdout + done.stderr
    report = json.loads(done.stdout.strip().splitlines()[-1])
    (listed,) = report["servers"]
    assert listed["service"] == "policy" and listed["users"] == {}
    assert len(listed["zid"]) >= 8
    assert done.stdout.startswith("policy  server ")
