"""Runtime costs, measured side by side in one run (these machines are noisy).

1. Tick overhead. The same session (session.xml, same seed, same simulated
   person, same estimator, the rule policy so that model inference does not
   drown the runtime's own cost) is ticked twice, interleaved:
     bare     root.tick_once() fed straight from robot.poll_events();
     runtime  Runtime.tick(): events through the zenoh bus and back, perception
              on the blackboard, notes routed to the transcript, the store
              (every turn committed and fsynced) and rerun (disabled here:
              see the RTF with a recording below).
   Only the tick is timed (the simulator's physics, in clock.sleep, is the same
   for both and excluded). `tick_ratio` = total runtime tick time / total bare
   tick time (target <= 1.2); `tick_ratio_median` compares the median tick;
   the time spent in the store (fsynced commits) and on the bus is reported
   apart, with `tick_ratio_without_store`.
2. Simulator real-time factor of a whole session: session seconds / wall
   seconds for `Runtime.run()`, tree at 10 Hz, physics at 60 Hz, headless and
   with a rerun recording (target >= 200x), with the rule policy; `rtf_gpt` is
   the same with the GPT policy (the default), `rtf_no_text` without the text
   affect model (the simulator and runtime alone). `rtf_cpu` divides by this
   process's CPU time instead, which a busy shared machine does not inflate.
3. Bus round trip: `benchmarks/bench_bus.py`'s figures (codec + Bus vs raw
   zenoh, target <= 1.3).

    python benchmarks/bench_runtime.py [--repeats N] [--turns N] [--bus-iterations N]

Prints one line per measurement, then a one-line JSON summary last.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import py_trees
from py_trees.common import Access, Status
from tqdm import tqdm  # type: ignore[import-untyped]

from pepper_app.affect.config import AffectConfig
from pepper_app.affect.factory import TextModel, build_estimator, load_text_model
from pepper_app.core.perception import PERCEPTION_KEY, Perception
from pepper_app.policy.config import PolicyConfig
from pepper_app.session.app_config import AppConfig, RuntimeConfig
from pepper_app.session.assembly import NO_RECORD, LaunchOptions, open_session
from pepper_app.session.runtime import Runtime

TARGET_TICK_RATIO = 1.2
TARGET_RTF = 200.0
TARGET_BUS_RATIO = 1.3


def _config(turns: int, seed: int, policy: str = "rules") -> AppConfig:
    return AppConfig(
        runtime=RuntimeConfig(tree="session", turns=turns, seed=seed),
        policy=PolicyConfig(kind=policy),  # type: ignore[arg-type]
    )


def _options(tmp: Path, name: str, seed: int, record: bool) -> LaunchOptions:
    return LaunchOptions(
        backend="sim",
        robot_overrides={"seed": seed, "persona": "enthusiast"},
        record=tmp / f"{name}.rrd" if record else NO_RECORD,
        db=tmp / f"{name}.sqlite",
    )


def _bare_session(runtime: Runtime) -> list[float]:
    """Tick the runtime's tree with plain py_trees; the robot's events fed directly."""
    robot, root, clock = runtime.robot, runtime.tree.root, runtime.clock
    robot.connect()
    perception = Perception(connected=robot.is_connected)
    client = py_trees.blackboard.Client(name="bare")
    client.register_key(key=PERCEPTION_KEY, access=Access.WRITE)
    client.set(PERCEPTION_KEY, perception)
    py_trees.trees.setup(root, services=runtime.services)
    conversation = runtime.services.conversation
    period = 1.0 / runtime.config.runtime.tick_hz
    times: list[float] = []
    while True:
        start = time.perf_counter()
        perception.update(robot.poll_events())
        root.tick_once()
        conversation.drain_notes()
        times.append(time.perf_counter() - start)
        if root.status in (Status.SUCCESS, Status.FAILURE):
            break
        clock.sleep(period)
    return times


def _timed(obj: Any, names: tuple[str, ...], spent: list[float]) -> None:
    """Wrap `obj`'s methods `names` (on the instance) to add their time to spent[0]."""
    for name in names:
        method = getattr(obj, name)

        def wrapper(*args: Any, _method: Any = method, **kwargs: Any) -> Any:
            start = time.perf_counter()
            try:
                return _method(*args, **kwargs)
            finally:
                spent[0] += time.perf_counter() - start

        setattr(obj, name, wrapper)


def _runtime_session(runtime: Runtime, store_s: list[float], bus_s: list[float]) -> list[float]:
    _timed(runtime.store, ("start_session", "add_turn", "add_event"), store_s)
    _timed(runtime.bus, ("publish", "drain"), bus_s)
    times: list[float] = []
    runtime.start()
    while True:
        start = time.perf_counter()
        going = runtime.tick()
        times.append(time.perf_counter() - start)
        if not going:
            break
        runtime.clock.sleep(runtime._period)
    runtime.finish()
    return times


def _estimator(text_model: TextModel | None) -> Any:
    """Fusion over every modality; without a text model, over the non-text ones."""
    if text_model is None:
        return build_estimator(AffectConfig(modalities=("face", "body", "voice", "pepper")))
    return build_estimator(AffectConfig(), text_model=text_model)


def measure_ticks(
    tmp: Path, repeats: int, turns: int, text_model: TextModel | None
) -> dict[str, Any]:
    bare_total: list[float] = []
    runtime_total: list[float] = []
    bare_ticks: list[float] = []
    runtime_ticks: list[float] = []
    store_total: list[float] = []
    bus_total: list[float] = []
    for i in tqdm(range(repeats), desc="tick overhead", unit="pair", file=sys.stderr):
        for mode in ("bare", "runtime") if i % 2 == 0 else ("runtime", "bare"):
            with open_session(
                _config(turns, seed=1),
                _options(tmp, f"{mode}{i}", seed=1, record=False),
                out=None,
                estimator=_estimator(text_model),
            ) as runtime:
                if mode == "bare":
                    times = _bare_session(runtime)
                    bare_total.append(sum(times))
                    bare_ticks.extend(times)
                else:
                    store_s, bus_s = [0.0], [0.0]
                    times = _runtime_session(runtime, store_s, bus_s)
                    runtime_total.append(sum(times))
                    runtime_ticks.extend(times)
                    store_total.append(store_s[0])
                    bus_total.append(bus_s[0])
    bare = statistics.median(bare_total)
    rt = statistics.median(runtime_total)
    store = statistics.median(store_total)
    return {
        "store_session_s": store,
        "bus_session_s": statistics.median(bus_total),
        "tick_ratio_without_store": (rt - store) / bare,
        "bare_session_tick_s": bare,
        "runtime_session_tick_s": rt,
        "bare_tick_median_us": statistics.median(bare_ticks) * 1e6,
        "runtime_tick_median_us": statistics.median(runtime_ticks) * 1e6,
        "ticks_per_session": len(bare_ticks) // repeats,
        "tick_ratio": rt / bare,
        "tick_ratio_median": statistics.median(runtime_ticks) / statistics.median(bare_ticks),
    }


def measure_rtf(
    tmp: Path,
    repeats: int,
    turns: int,
    text_model: TextModel | None,
    record: bool,
    policy: str = "rules",
) -> dict[str, float]:
    wall: list[float] = []
    cpu: list[float] = []
    label = f"RTF ({'recording' if record else 'headless'}, {policy}"
    label += ")" if text_model is not None else ", no text model)"
    for i in tqdm(range(repeats), desc=label, unit="session", file=sys.stderr):
        with open_session(
            _config(turns, seed=2 + i, policy=policy),
            _options(
                tmp, f"rtf{int(record)}{policy}{text_model is None}{i}", seed=2 + i, record=record
            ),
            out=None,
            estimator=_estimator(text_model),
        ) as runtime:
            cpu_start = time.process_time()
            summary = runtime.run()
            cpu_s = time.process_time() - cpu_start
        wall.append(summary.duration_s / summary.wall_s)
        cpu.append(summary.duration_s / cpu_s)
    return {"rtf": statistics.median(wall), "rtf_cpu": statistics.median(cpu)}


def measure_bus(iterations: int) -> dict[str, Any]:
    path = Path(__file__).with_name("bench_bus.py")
    spec = importlib.util.spec_from_file_location("bench_bus", path)
    if spec is None or spec.loader is None:
        raise RuntimeError(f"cannot import {path}")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    figures: dict[str, Any] = module.run(iterations)
    return figures


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3, help="sessions per measurement")
    parser.add_argument("--turns", type=int, default=6, help="turns per session")
    parser.add_argument("--bus-iterations", type=int, default=1000, help="bus round trips")
    args = parser.parse_args(argv)
    for name in ("repeats", "turns", "bus_iterations"):
        if getattr(args, name) < 1:
            parser.error(f"--{name.replace('_', '-')} must be >= 1")
    text_model = load_text_model(AffectConfig())
    summary: dict[str, Any] = {"text_model": text_model is not None}
    with tempfile.TemporaryDirectory() as tmp_dir:
        tmp = Path(tmp_dir)
        ticks = measure_ticks(tmp, args.repeats, args.turns, text_model)
        headless = measure_rtf(tmp, args.repeats, args.turns, text_model, record=False)
        recorded = measure_rtf(tmp, args.repeats, args.turns, text_model, record=True)
        gpt = measure_rtf(tmp, args.repeats, args.turns, text_model, record=False, policy="gpt")
        no_text = measure_rtf(tmp, args.repeats, args.turns, None, record=False)
    bus = measure_bus(args.bus_iterations)
    summary.update(ticks)
    summary.update({"rtf": headless["rtf"], "rtf_cpu": headless["rtf_cpu"]})
    summary.update({"rtf_recording": recorded["rtf"], "rtf_recording_cpu": recorded["rtf_cpu"]})
    summary.update({"rtf_gpt": gpt["rtf"], "rtf_gpt_cpu": gpt["rtf_cpu"]})
    summary.update({"rtf_no_text": no_text["rtf"], "rtf_no_text_cpu": no_text["rtf_cpu"]})
    summary.update({k if k.startswith("bus_") else f"bus_{k}": v for k, v in bus.items()})
    summary["tick_ratio_ok"] = summary["tick_ratio"] <= TARGET_TICK_RATIO
    summary["rtf_ok"] = summary["rtf"] >= TARGET_RTF
    if "ratio" in bus:
        summary["bus_ratio_ok"] = bus["ratio"] <= TARGET_BUS_RATIO
    out = sys.stdout
    out.write(
        f"tick   bare {ticks['bare_session_tick_s'] * 1e3:8.1f} ms/session  "
        f"runtime {ticks['runtime_session_tick_s'] * 1e3:8.1f} ms/session  "
        f"ratio {ticks['tick_ratio']:.3f} (target <= {TARGET_TICK_RATIO})\n"
        f"tick   of which store (durable commits) {ticks['store_session_s'] * 1e3:.1f} ms, bus "
        f"{ticks['bus_session_s'] * 1e3:.1f} ms; ratio without the store "
        f"{ticks['tick_ratio_without_store']:.3f}\n"
        f"tick   median bare {ticks['bare_tick_median_us']:7.1f} us  runtime "
        f"{ticks['runtime_tick_median_us']:7.1f} us  ratio {ticks['tick_ratio_median']:.3f}\n"
        f"rtf    headless {headless['rtf']:7.1f}x wall  {headless['rtf_cpu']:7.1f}x cpu   "
        f"recording {recorded['rtf']:7.1f}x wall  {recorded['rtf_cpu']:7.1f}x cpu  "
        f"(target >= {TARGET_RTF:.0f}x)\n"
        f"rtf    GPT policy headless {gpt['rtf']:7.1f}x wall  {gpt['rtf_cpu']:7.1f}x cpu\n"
        f"rtf    without the text model (simulator + runtime) {no_text['rtf']:7.1f}x wall  "
        f"{no_text['rtf_cpu']:7.1f}x cpu\n"
    )
    if "ratio" in bus:
        out.write(f"bus    ratio {bus['ratio']:.3f} (target <= {TARGET_BUS_RATIO})\n")
    out.write(json.dumps(summary, sort_keys=True, default=str) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
