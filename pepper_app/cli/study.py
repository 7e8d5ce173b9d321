"""`pepper-app study`: run a two-group user study, on Pepper or simulated participants.

Examples:
  pepper-app study init studies/pilot --participants 24 --seed 7
  pepper-app study run studies/pilot --participant P07
  pepper-app study run studies/pilot --participant P07 --backend naoqi --url tcp://10.0.0.5:9559
  pepper-app study simulate studies/pilot --jobs 2
  pepper-app study export studies/pilot --csv answers.csv
  pepper-app study report studies/pilot --out studies/pilot/report

`init` writes study.toml (conditions and their trees, questionnaires, turns,
sessions), assignment.csv (block-randomised, balanced) and the codebook.
`run` takes one participant through the pre-questionnaire, their sessions
and the post-questionnaire on the tablet; `simulate` runs every participant on
the simulator with modelled answers (they test the pipeline, not the
hypothesis). `export` writes one row per answer; `report` the statistics.
Exit status: 0 done, 2 bad arguments, 3 bad study files or database, 4 robot lost.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from pepper_app.cli.run import _positive_int, _seed


def add_parser(sub: Any) -> None:
    """Register `pepper-app study` and its options on the sub-parsers `sub`."""
    parser = sub.add_parser(
        "study",
        help="run a user study (init, run, simulate, export, report)",
        description=__doc__.split("\n\n")[0],
        epilog=__doc__.split("\n", 2)[2],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    verbs = parser.add_subparsers(dest="study_verb", metavar="STEP", parser_class=type(parser))
    verbs.required = True

    init = verbs.add_parser("init", help="create a study folder")
    init.add_argument("study_dir", type=Path, metavar="STUDY_DIR")
    init.add_argument("--participants", type=_positive_int, required=True, metavar="N")
    init.add_argument("--seed", type=_seed, default=0, metavar="N")
    init.add_argument("--turns", type=_positive_int, default=8, metavar="N")
    init.add_argument("--sessions", type=_positive_int, default=1, metavar="N")
    init.add_argument("--policy", choices=("gpt", "rules"), default="gpt")
    init.set_defaults(handler=_init)

    run = verbs.add_parser("run", help="run one participant on the robot (or sim)")
    run.add_argument("study_dir", type=Path, metavar="STUDY_DIR")
    run.add_argument("--participant", required=True, metavar="ID")
    run.add_argument("--again", action="store_true", help="rerun a finished participant")
    run.add_argument("--backend", choices=("sim", "naoqi"), default="sim")
    run.add_argument("--url", help="NAOqi URL, e.g. tcp://IP:9559")
    run.add_argument("--user", help="NAOqi 2.9 user name")
    run.add_argument("--token", help="NAOqi 2.9 token")
    run.add_argument("--host", help="tablet server address (default [tablet] host)")
    run.add_argument("--port", type=int, help="tablet server port (0 = any free port)")
    run.add_argument("--config", type=Path, metavar="FILE.toml", help="configuration file")
    run.set_defaults(handler=_run)

    sim = verbs.add_parser("simulate", help="run every participant on the simulator")
    sim.add_argument("study_dir", type=Path, metavar="STUDY_DIR")
    sim.add_argument("--jobs", type=_positive_int, default=1, metavar="N")
    sim.set_defaults(handler=_simulate)

    export = verbs.add_parser("export", help="write every answer as CSV")
    export.add_argument("study_dir", type=Path, metavar="STUDY_DIR")
    export.add_argument("--csv", type=Path, required=True, metavar="FILE.csv")
    export.set_defaults(handler=_export)

    report = verbs.add_parser("report", help="statistics, plots, report.html")
    report.add_argument("study_dir", type=Path, metavar="STUDY_DIR")
    report.add_argument("--out", type=Path, required=True, metavar="REPORT_DIR")
    report.set_defaults(handler=_report)

    for p in (init, run, sim, export, report):
        p.add_argument("--json", action="store_true", help="print a one-line JSON summary last")


def _init(args: argparse.Namespace) -> int:
    from pepper_app.cli.output import emit_json
    from pepper_app.study.scaffold import write_study

    study = write_study(
        args.study_dir,
        participants=args.participants,
        seed=args.seed,
        turns=args.turns,
        sessions=args.sessions,
        policy=args.policy,
    )
    lines = [f"study {study.name} in {study.root}: {len(study.assignment)} participants"]
    lines += [f"  {a.participant}  {a.condition:8s} block {a.block}" for a in study.assignment]
    lines.append(f"  codebook: {study.root / 'codebook.csv'}, {study.root / 'codebook.md'}")
    sys.stdout.write("\n".join(lines) + "\n")
    if args.json:
        emit_json(
            {
                "study": str(study.root),
                "participants": len(study.assignment),
                "assignment": {a.participant: a.condition for a in study.assignment},
            }
        )
    return 0


def _run(args: argparse.Namespace) -> int:
    from pepper_app.cli.output import emit_json
    from pepper_app.core.errors import UsageError
    from pepper_app.session.app_config import load_config
    from pepper_app.study.design import load_study
    from pepper_app.study.participant_run import run_participant

    if args.config is not None and not args.config.is_file():
        raise UsageError(f"--config {args.config}: no such file (expected a TOML file)")
    for flag in ("url", "user", "token"):
        if args.backend != "naoqi" and getattr(args, flag) is not None:
            raise UsageError(f"--{flag} is for the naoqi backend (this run uses {args.backend})")
    study = load_study(args.study_dir)
    result = run_participant(
        study,
        args.participant,
        again=args.again,
        backend=args.backend,
        robot_overrides={k: v for k in ("url", "user", "token") if (v := getattr(args, k))},
        host=args.host,
        port=args.port,
        out=sys.stdout,
        config=load_config(args.config),
    )
    sys.stdout.write(
        f"participant {result['participant']} ({result['condition']}): {result['status']}, "
        f"{result['answers']} answers stored in {study.db_path}\n"
    )
    if args.json:
        emit_json(result)
    return int(result.get("exit_code", 0))


def _simulate(args: argparse.Namespace) -> int:
    from pepper_app.cli.output import emit_json
    from pepper_app.study.design import load_study
    from pepper_app.study.simulated_study import ParticipantResult, simulate_study

    study = load_study(args.study_dir)

    def done(r: ParticipantResult) -> None:
        state = "already finished" if r.skipped else f"{r.turns} turns, {r.wall_s:.1f} s"
        sys.stdout.write(f"  {r.participant} {r.condition:8s} {r.persona:10s} {state}\n")
        sys.stdout.flush()

    results = simulate_study(study.root, jobs=args.jobs, on_done=done)
    ran = [r for r in results if not r.skipped]
    sys.stdout.write(
        f"simulated {len(ran)} participants ({len(results) - len(ran)} already finished) "
        f"into {study.db_path}\n"
    )
    if args.json:
        emit_json(
            {
                "study": str(study.root),
                "simulated": len(ran),
                "skipped": len(results) - len(ran),
                "wall_s": sum(r.wall_s for r in ran),
            }
        )
    return 0


def _export(args: argparse.Namespace) -> int:
    from pepper_app.cli.output import emit_json
    from pepper_app.study.analysis import export_csv
    from pepper_app.study.design import load_study

    study = load_study(args.study_dir)
    rows = export_csv(study, args.csv)
    sys.stdout.write(f"{rows} answers written to {args.csv}\n")
    if args.json:
        emit_json({"csv": str(args.csv), "rows": rows})
    return 0


def _report(args: argparse.Namespace) -> int:
    from pepper_app.cli.output import emit_json
    from pepper_app.study.design import load_study
    from pepper_app.study.report import write_report

    study = load_study(args.study_dir)
    report = write_report(study, args.out)
    for m in report["measures"]:
        p = "n/a" if m["p"] is None else f"{m['p']:.3f}"
        g = "n/a" if m["hedges_g"] is None else f"{m['hedges_g']:+.2f}"
        sys.stdout.write(f"  {m['measure']:14s} n={m['n_test']}/{m['n_control']}  p={p}  g={g}\n")
    sys.stdout.write(f"report: {args.out / 'report.html'}\n")
    if args.json:
        emit_json({"report": str(args.out / "report.html"), "measures": len(report["measures"])})
    return 0
