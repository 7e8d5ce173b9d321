"""`pepper-app policy prepare`: convert the default base LM for live use, once, offline.

Example::

    pepper-app policy prepare            # what `make demo` runs before the first turn
    pepper-app policy prepare --rebuild  # convert again, replacing the cached copy

gemma-3-270m ships as a quantized GGUF file in its wheel; this converts it into
the per-user model cache (`$PEPPER_APP_CACHE`, else `$XDG_CACHE_HOME/pepper-app`,
else `~/.cache/pepper-app`): a transformers directory (torch: PPO, adapters) and
a CTranslate2 int8 directory (live sampling). A complete cache is left as it
is, so running it again is quick. Progress goes to stderr; stdout gets one
JSON object with both directories and the seconds taken.
"""

from __future__ import annotations

import argparse
import sys
import time
from typing import Any


def add_parser(sub: Any) -> None:
    """Register `pepper-app policy prepare` on the sub-parsers `sub`."""
    parser = sub.add_parser(
        "prepare",
        help="convert the default base LM (gemma-3-270m) into the model cache, offline",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "--rebuild", action="store_true", help="convert again even if the cache is complete"
    )
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    """Build (or check) the cached conversions and print where they are.

    Args:
        args: the parsed command line of `pepper-app policy prepare`.

    Returns:
        The process exit code: 0 on success.

    Raises:
        GemmaMissing: the gemma-3-270m wheel is not installed.
        ModelCacheError: the cache cannot be written.
        EngineError: the CTranslate2 conversion failed.
    """
    from pepper_app.cli.output import emit_json
    from pepper_app.policy import ct2_engine, gemma

    def say(line: str) -> None:
        print(line, file=sys.stderr, flush=True)

    start = time.perf_counter()
    if args.rebuild:
        gemma.invalidate(gemma.model_root() / "transformers")
        gemma.invalidate(gemma.model_root() / ct2_engine.CT2_FORMAT)
    transformers_dir = gemma.model_dir(progress=say)
    engine_dir = ct2_engine.gemma_ct2_dir(progress=say)
    emit_json(
        {
            "lm": gemma.NAME,
            "transformers": str(transformers_dir),
            "ctranslate2": str(engine_dir),
            "seconds": round(time.perf_counter() - start, 1),
        }
    )
    return 0
