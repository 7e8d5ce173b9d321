"""The study's costs: a whole simulated study, and tablet page loads in a browser.

1. `study simulate` of 2 x N participants x T turns (default 2 x 10 x 8) with
   the study's policy (default the GPT policy) on `--jobs` worker processes:
   wall time of the whole study (target: under 10 minutes on 2 cores) and the
   per-participant wall time (median, max), then `study report` on the result.
2. Page load to interactive in headless Chromium (Debian's chromium +
   chromium-driver, Selenium) on loopback: each load opens a fresh one-time
   SAM or NARS page and is timed from `driver.get` until the page's script has
   run (`window.pepperPage` exists); also the browser's own Navigation Timing
   `domInteractive`. Target p95 under 300 ms. Skipped (null) without Chromium.

    python benchmarks/bench_study.py [--per-group N] [--turns N] [--jobs N]
        [--policy gpt|rules] [--page-loads N]

Prints one line per measurement, then a one-line JSON summary last.
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np


def _simulate(per_group: int, turns: int, jobs: int, policy: str, root: Path) -> dict[str, Any]:
    from pepper_app.study.report import write_report
    from pepper_app.study.scaffold import write_study
    from pepper_app.study.simulated_study import simulate_study

    study = write_study(
        root / "study", participants=2 * per_group, seed=11, turns=turns, policy=policy
    )
    started = time.perf_counter()
    results = simulate_study(study.root, jobs=jobs)
    wall = time.perf_counter() - started
    per = [r.wall_s for r in results]
    started = time.perf_counter()
    write_report(study, root / "report")
    report_s = time.perf_counter() - started
    return {
        "participants": len(results),
        "turns": turns,
        "jobs": jobs,
        "policy": policy,
        "study_wall_s": wall,
        "participant_median_s": statistics.median(per),
        "participant_max_s": max(per),
        "report_s": report_s,
    }


def _page_loads(n: int, root: Path) -> dict[str, Any] | None:
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    driver_path = shutil.which("chromedriver")
    if chromium is None or driver_path is None:
        return None
    from selenium import webdriver
    from selenium.webdriver.chrome.options import Options
    from selenium.webdriver.chrome.service import Service
    from selenium.webdriver.support.ui import WebDriverWait

    from pepper_app.study.db import StudyDB
    from pepper_app.study.design import load_study
    from pepper_app.study.scaffold import write_study
    from pepper_app.study.tablet_server import TabletServer

    study = load_study(write_study(root / "pages", participants=2, seed=0).root)
    profile = tempfile.mkdtemp(prefix="bench-chromium-")
    options = Options()
    options.binary_location = chromium
    for flag in (
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-background-networking",
        "--no-first-run",
        "--disable-sync",
        "--disable-component-update",
        f"--user-data-dir={profile}",
    ):
        options.add_argument(flag)
    driver = webdriver.Chrome(service=Service(driver_path), options=options)
    driver.execute_cdp_cmd(
        "Emulation.setDeviceMetricsOverride",
        {"width": 1280, "height": 800, "deviceScaleFactor": 1, "mobile": False},
    )
    wall: list[float] = []
    interactive: list[float] = []
    try:
        with StudyDB(study.db_path) as db:
            db.enrol("P01", "test")
            with TabletServer(db, study.questionnaires) as srv:
                for k in range(n + 2):
                    _, url = srv.issue("P01", 1, "sam" if k % 2 else "nars")
                    t0 = time.perf_counter()
                    driver.get(url)
                    WebDriverWait(driver, 10).until(
                        lambda d: d.execute_script("return !!window.pepperPage")
                    )
                    elapsed = time.perf_counter() - t0
                    nav = driver.execute_script(
                        "var t = performance.timing; return t.domInteractive - t.navigationStart;"
                    )
                    if k >= 2:  # the first loads warm the browser's caches
                        wall.append(elapsed * 1000.0)
                        interactive.append(float(nav))
    finally:
        driver.quit()
        shutil.rmtree(profile, ignore_errors=True)
    return {
        "loads": len(wall),
        "load_p50_ms": float(np.percentile(wall, 50)),
        "load_p95_ms": float(np.percentile(wall, 95)),
        "dom_interactive_p95_ms": float(np.percentile(interactive, 95)),
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--per-group", type=int, default=10)
    parser.add_argument("--turns", type=int, default=8)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--policy", choices=("gpt", "rules"), default="gpt")
    parser.add_argument("--page-loads", type=int, default=50)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench-study-") as tmp:
        root = Path(tmp)
        pages = _page_loads(args.page_loads, root)
        if pages is None:
            print("page loads: skipped (no chromium / chromedriver)")
        else:
            print(
                f"page load to interactive ({pages['loads']} loads): "
                f"p50 {pages['load_p50_ms']:.0f} ms, p95 {pages['load_p95_ms']:.0f} ms "
                f"(target < 300); domInteractive p95 {pages['dom_interactive_p95_ms']:.0f} ms"
            )
        sim = _simulate(args.per_group, args.turns, args.jobs, args.policy, root)
        print(
            f"study simulate: {sim['participants']} participants x {sim['turns']} turns, "
            f"{sim['policy']} policy, {sim['jobs']} jobs: {sim['study_wall_s']:.0f} s wall "
            f"(target < 600); per participant median {sim['participant_median_s']:.1f} s, "
            f"max {sim['participant_max_s']:.1f} s; report {sim['report_s']:.1f} s"
        )
    print(json.dumps({"simulate": sim, "pages": pages}, sort_keys=True))
    return 0


if __name__ == "__main__":
    sys.exit(main())
