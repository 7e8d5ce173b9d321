"""Import libqi with its log level set first.

libqi's console handler writes to stdout (which carries the CLI's JSON summary),
and it logs a warning as soon as the first `qi.Session` is created, so the level
from config must be in place before any session exists.
"""

from __future__ import annotations

import atexit
import time
from collections import deque
from types import ModuleType
from typing import Any

from hardware.errors import BackendUnavailable
from hardware.naoqi.config import QiLogLevel


def import_qi(level: QiLogLevel = "silent") -> ModuleType:
    """Return the `qi` module with logging at `level`.

    Raises:
        BackendUnavailable: libqi's Python binding is not installed.
    """
    try:
        import qi  # type: ignore[import-untyped]
        import qi.logging as qilogging  # type: ignore[import-untyped]
    except ImportError as exc:
        raise BackendUnavailable(
            f"the NAOqi backend needs libqi's Python binding (PyPI 'qi' 3.1.5): {exc}"
        ) from exc
    qilogging.setLevel(getattr(qilogging, level.upper()))
    return qi


_RETIRED: deque[Any] = deque(maxlen=512)


def retire(obj: Any) -> None:
    """Keep a closed qi session (and its services) referenced instead of destroying it.

    Destroying a libqi session while another thread registers services on a new
    one crashed the process here (a segfault in registerService); closed sessions
    are small, so the last few hundred are kept alive.
    """
    _RETIRED.append(obj)


@atexit.register
def _release_retired() -> None:
    """Destroy retired sessions at exit, while the interpreter can still run callbacks.

    libqi's threads get a moment to finish releasing Python objects.
    """
    if _RETIRED:
        _RETIRED.clear()
        time.sleep(0.05)
