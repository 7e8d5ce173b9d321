"""`pepper-app emulate`: serve a fake Pepper over real libqi until Ctrl-C.

The emulator offers NAOqi's services (ALTextToSpeech, ALMemory, ...) backed by
the simulator's room and one simulated person, so the real NAOqi backend can run
a whole session on a laptop:

    pepper-app emulate --listen tcp://127.0.0.1:9559 --persona introvert --seed 3 --speed 10
    pepper-app run --backend naoqi --url tcp://127.0.0.1:9559

`--speed` runs the person (and the robot's speech) faster than real time.
`--perception-startup` is how long after it starts (and after every restart)
the robot's people perception reports nobody, as a real robot's does while
it starts: emulated seconds, divided by `--speed` like every emulated time.
`--room-noise-snr-db DB` mixes seeded white room noise into the microphone, DB
below the person's speech power over each utterance (and through the silences).
"""

from __future__ import annotations

import argparse
import sys
from typing import Any
from urllib.parse import urlsplit

from pepper_app.core.errors import PepperAppError, UsageError

PERCEPTION_STARTUP_S = 4.0
"""The emulated robot's default people-perception start-up: a few seconds, as a
real robot's, so that a restart under a session reproduces that wait."""


def add_parser(sub: Any) -> None:
    """Register `pepper-app emulate` and its options on the sub-parsers `sub`."""
    parser = sub.add_parser(
        "emulate",
        help="serve a NAOqi emulator (fake Pepper over libqi) backed by the simulator",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--listen", default="tcp://127.0.0.1:9559", help="endpoint to serve on")
    parser.add_argument("--persona", default="enthusiast", help="simulated person's persona")
    parser.add_argument("--seed", type=int, default=0, help="simulation seed")
    parser.add_argument("--speed", type=float, default=1.0, help="times real time (> 0)")
    parser.add_argument(
        "--perception-startup",
        type=float,
        default=PERCEPTION_STARTUP_S,
        metavar="SECONDS",
        help="people perception reports nobody this long after a start "
        f"(>= 0, divided by --speed; default {PERCEPTION_STARTUP_S:g})",
    )
    parser.add_argument(
        "--room-noise-snr-db",
        type=float,
        default=None,
        metavar="DB",
        help="room noise (seeded white) this many dB below the person's speech, -20..80 "
        "(default: a faint hiss)",
    )
    parser.add_argument("--noise-seed", type=int, default=0, help="the room noise's seed")
    parser.add_argument(
        "--no-sim", action="store_true", help="serve the services with nobody in the room"
    )
    parser.add_argument("--duration", type=float, default=None, help="stop after this many seconds")
    parser.add_argument("--json", action="store_true", help="print a one-line JSON summary last")
    parser.set_defaults(handler=run)


def _check(args: argparse.Namespace) -> None:
    parts = urlsplit(args.listen)
    try:
        port = parts.port
    except ValueError:
        port = None
    if parts.scheme != "tcp" or not parts.hostname or port is None:
        raise UsageError(
            f"--listen {args.listen!r}: expected tcp://HOST:PORT (e.g. tcp://127.0.0.1:9559; "
            "port 0 picks a free one)"
        )
    if not args.speed > 0:
        raise UsageError(f"--speed {args.speed}: expected a number > 0")
    if not (args.perception_startup >= 0 and args.perception_startup < float("inf")):
        raise UsageError(
            f"--perception-startup {args.perception_startup}: expected a number of seconds >= 0"
        )
    from hardware.naoqi_emulator.voice import check_snr_db

    try:
        check_snr_db(args.room_noise_snr_db)
    except ValueError as exc:
        raise UsageError(f"--room-noise-snr-db: {exc}") from None
    if args.duration is not None and not args.duration > 0:
        raise UsageError(f"--duration {args.duration}: expected a number of seconds > 0")


def run(args: argparse.Namespace) -> int:
    """Serve the emulated Pepper until Ctrl-C or `--duration`.

    Args:
        args: the parsed command line of `pepper-app emulate`.

    Returns:
        The process exit code: 0 on success.

    Raises:
        UsageError: a malformed `--listen` address, `--speed` or `--duration` <= 0,
            `--perception-startup` < 0, `--room-noise-snr-db` not finite in [-20, 80].
        PepperAppError: from the libraries it drives; `main` prints it on one line
            and exits with its code.
    """
    _check(args)
    from hardware.naoqi_emulator.emulator import NaoqiEmulator
    from hardware.naoqi_emulator.sim_backing import SimBacking
    from pepper_app.cli.foreground import Foreground
    from pepper_app.cli.output import emit_json

    backing = None if args.no_sim else SimBacking(args.persona, args.seed, args.speed)
    emulator = NaoqiEmulator(
        args.listen,
        speed=args.speed,
        backing=backing,
        perception_startup_s=args.perception_startup,
        room_noise_snr_db=args.room_noise_snr_db,
        noise_seed=args.noise_seed,
    )
    try:
        emulator.start()
    except OSError as exc:
        raise PepperAppError(f"{exc} (is another NAOqi or emulator using that port?)") from exc
    who = "nobody" if backing is None else f"persona {args.persona}, seed {args.seed}"
    startup = f"people perception after {args.perception_startup:g} s"
    with Foreground() as foreground:
        foreground.serve(
            f"NAOqi emulator serving on {emulator.url} ({who}, speed {args.speed:g}x, {startup})",
            emulator.stop,
            args.duration,
        )
    served = foreground.served_s
    sys.stdout.write(f"NAOqi emulator stopped after {served:.1f} s\n")
    if args.json:
        emit_json(
            {
                "verb": "emulate",
                "url": emulator.url,
                "served_s": round(served, 3),
                "calls": len(emulator.calls()),
                "said": len(emulator.said),
                "heard": len(backing.heard) if backing is not None else 0,
            }
        )
    return 0
