"""`pepper-app` exits with its verb's code, not SIGABRT from a native thread at shutdown.

zenoh's (and libqi's) threads call Python callbacks; one that took the GIL while the
interpreter finalized was ended with `pthread_exit`, whose forced unwind aborted the
process ("FATAL: exception not rethrown", exit -6) after a correct run.
`pepper_app.cli.main.run` ends the process without that phase. Verbs that open a
zenoh session, run side by side (their wall time is about one run's).
"""

from __future__ import annotations

import subprocess
import sys

from tests.pepper_app.serve.conftest import REPO, free_port

RUNS = 3


def test_a_zenoh_verb_exits_with_its_own_code_every_time() -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    verb = ["serve", "status", "--json", "--connect", endpoint]
    procs = [
        subprocess.Popen(
            [sys.executable, "-m", "pepper_app.cli.main", *verb],
            cwd=REPO,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for _ in range(RUNS)
    ]
    for proc in procs:
        out, err = proc.communicate(timeout=120)
        assert proc.returncode == 2, (proc.returncode, out, err)  # nothing answered; not -6
        assert "FATAL" not in err and "Traceback" not in err, err
        assert "nothing answered at " + endpoint in err
