"""Several robots, one model server: remote overhead, batching, a fleet of simulated robots.

Four measurements, side by side in one run, servers in subprocesses on loopback:
  transport the rule policy in process vs served: the link's own cost (codec, zenoh,
            the server's worker hand-off), with no model competing for the CPU.
  overhead  Respond p50 of the GPT policy in process vs the same policy served
            (`pepper-app serve policy`, batching off) through `RemotePolicy`
            (target: <= 5 ms extra at p50).
  batching  respond throughput and per-request p95 with 1, 2, 4, 8 concurrent
            robot clients (threads, one zenoh session each), against the batched
            and the unbatched server of the same model (target at 8 clients:
            batched >= 2x unbatched on CPU).
  fleet     N simulated robots (`pepper-app run --policy remote` processes) against
            one batched server: turns per second (all robots) and the fallback rate,
            N = 1, 2, 4.

The model is the shipped tiny GPT (one candidate, no personalisation), so the
figures are about serving, not the model; `--lm` picks another.

    python benchmarks/bench_fleet.py [--requests N] [--turns N] [--lm DIR]

Prints one line per measurement, then a one-line JSON summary last.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
TINY = REPO / "pepper_app" / "policy" / "models" / "tiny-gpt"
TEXTS = (
    "I just got back from Lisbon!",
    "my cat knocked over a plant again",
    "work has been hard this week",
    "we watched a film about space",
)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def pct(values: list[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(q * len(ordered)))]


class Server:
    def __init__(self, serve_toml: Path, batching: bool) -> None:
        self.port = free_port()
        self.endpoint = f"tcp/127.0.0.1:{self.port}"
        args = ["serve", "policy", "--config", str(serve_toml), "--listen", self.endpoint]
        if not batching:
            args.append("--no-batching")
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "pepper_app.cli.main", *args],
            cwd=REPO,
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            if line.startswith("serving"):
                return
        raise RuntimeError("server did not start")

    def stop(self) -> None:
        self.proc.terminate()
        self.proc.communicate(timeout=60)


def _context(user: str, turn: int) -> Any:
    from pepper_app.core.dialogue import PolicyContext

    return PolicyContext(
        user_id=user, topic="travel", user_text=TEXTS[turn % len(TEXTS)], turn_index=turn
    )


def overhead(serve_toml: Path, lm: str, requests: int) -> dict[str, float]:
    from pepper_app.policy.config import PolicyConfig
    from pepper_app.policy.gpt import GptPolicy
    from pepper_app.remote.client import RemoteLink, RemotePolicy
    from pepper_app.remote.config import RemoteConfig
    from pepper_app.serve.policy import request_seed, reseed

    local = GptPolicy.from_config(
        PolicyConfig(lm=lm, candidates=1, personalise=False, device="cpu"), seed=0
    )
    server = Server(serve_toml, batching=False)
    link = RemoteLink("policy", server.endpoint, RemoteConfig())
    try:
        link.wait_available(30.0)
        remote = RemotePolicy(link, deadline_s=10.0)
        local_ms: list[float] = []
        remote_ms: list[float] = []
        for i in range(requests):  # interleaved, so machine noise hits both alike
            ctx = _context("overhead", i)
            # The server's own seed for this request: both sides sample the same tokens.
            reseed(local, request_seed(0, ctx.user_id, ctx.turn_index))
            start = time.perf_counter()
            local.respond(ctx)
            local_ms.append((time.perf_counter() - start) * 1000)
            start = time.perf_counter()
            remote.respond(ctx)
            remote_ms.append((time.perf_counter() - start) * 1000)
    finally:
        link.close()
        server.stop()
    result = {
        "local_p50_ms": statistics.median(local_ms),
        "remote_p50_ms": statistics.median(remote_ms),
    }
    result["extra_p50_ms"] = result["remote_p50_ms"] - result["local_p50_ms"]
    print(
        f"overhead   in process p50 {result['local_p50_ms']:7.2f} ms   served p50 "
        f"{result['remote_p50_ms']:7.2f} ms   extra {result['extra_p50_ms']:+6.2f} ms"
    )
    return result


def transport_overhead(requests: int) -> dict[str, float]:
    """The rule policy in process vs served: the link's own cost, with no model to share CPU."""
    from pepper_app.policy.rules import RulePolicy
    from pepper_app.remote.client import RemoteLink, RemotePolicy
    from pepper_app.remote.config import RemoteConfig

    with tempfile.TemporaryDirectory() as tmp:
        toml = Path(tmp) / "rules.toml"
        toml.write_text('[policy]\nkind = "rules"\n', encoding="utf-8")
        server = Server(toml, batching=False)
    local = RulePolicy(seed=0)
    link = RemoteLink("policy", server.endpoint, RemoteConfig())
    try:
        link.wait_available(30.0)
        remote = RemotePolicy(link, deadline_s=10.0)
        local_ms: list[float] = []
        remote_ms: list[float] = []
        for i in range(requests * 5):
            ctx = _context("transport", i)
            start = time.perf_counter()
            local.respond(ctx)
            local_ms.append((time.perf_counter() - start) * 1000)
            start = time.perf_counter()
            remote.respond(ctx)
            remote_ms.append((time.perf_counter() - start) * 1000)
    finally:
        link.close()
        server.stop()
    result = {
        "local_p50_ms": statistics.median(local_ms),
        "remote_p50_ms": statistics.median(remote_ms),
        "remote_p95_ms": pct(remote_ms, 0.95),
    }
    result["extra_p50_ms"] = result["remote_p50_ms"] - result["local_p50_ms"]
    print(
        f"transport  rules in process p50 {result['local_p50_ms']:6.3f} ms   served p50 "
        f"{result['remote_p50_ms']:6.3f} ms (p95 {result['remote_p95_ms']:.2f})"
        f"   extra {result['extra_p50_ms']:+6.3f} ms"
    )
    return result


def throughput(endpoint: str, clients: int, requests: int) -> dict[str, float]:
    from pepper_app.remote.client import RemoteLink, RemotePolicy
    from pepper_app.remote.config import RemoteConfig

    links = [RemoteLink("policy", endpoint, RemoteConfig()) for _ in range(clients)]
    latencies: list[float] = []
    lock = threading.Lock()
    try:
        for link in links:
            link.wait_available(30.0)
        barrier = threading.Barrier(clients + 1)

        def robot(k: int) -> None:
            policy = RemotePolicy(links[k], deadline_s=30.0)
            barrier.wait()
            for i in range(requests):
                start = time.perf_counter()
                policy.respond(_context(f"robot{k}", i))
                with lock:
                    latencies.append((time.perf_counter() - start) * 1000)

        threads = [threading.Thread(target=robot, args=(k,)) for k in range(clients)]
        for t in threads:
            t.start()
        barrier.wait()
        start = time.perf_counter()
        for t in threads:
            t.join()
        wall = time.perf_counter() - start
    finally:
        for link in links:
            link.close()
    return {"rps": clients * requests / wall, "p95_ms": pct(latencies, 0.95)}


def batching(serve_toml: Path, requests: int) -> dict[str, Any]:
    results: dict[str, Any] = {}
    for batched in (False, True):
        server = Server(serve_toml, batching=batched)
        try:
            for clients in (1, 2, 4, 8):
                results[f"{'batched' if batched else 'unbatched'}_{clients}"] = throughput(
                    server.endpoint, clients, requests
                )
        finally:
            server.stop()
    for clients in (1, 2, 4, 8):
        u, b = results[f"unbatched_{clients}"], results[f"batched_{clients}"]
        print(
            f"batching   {clients} clients: unbatched {u['rps']:6.1f} req/s"
            f" p95 {u['p95_ms']:6.1f} ms   batched {b['rps']:6.1f} req/s"
            f" p95 {b['p95_ms']:6.1f} ms  x{b['rps'] / u['rps']:.2f}"
        )
    results["ratio_8"] = results["batched_8"]["rps"] / results["unbatched_8"]["rps"]
    return results


def fleet(serve_toml: Path, turns: int, sizes: tuple[int, ...]) -> dict[str, Any]:
    server = Server(serve_toml, batching=True)
    results: dict[str, Any] = {}
    try:
        for n in sizes:
            with tempfile.TemporaryDirectory() as tmp:
                procs = [
                    subprocess.Popen(
                        [
                            sys.executable,
                            "-m",
                            "pepper_app.cli.main",
                            "run",
                            "--backend",
                            "sim",
                            "--policy",
                            "remote",
                            "--remote",
                            server.endpoint,
                            "--turns",
                            str(turns),
                            "--seed",
                            str(k),
                            "--no-record",
                            "--quiet",
                            "--participant",
                            f"fleet{k}",
                            "--db",
                            f"{tmp}/r{k}.sqlite",
                            "--json",
                        ],
                        cwd=REPO,
                        stdout=subprocess.PIPE,
                        stderr=subprocess.DEVNULL,
                        text=True,
                    )
                    for k in range(n)
                ]
                summaries = []
                for proc in procs:
                    out, _ = proc.communicate(timeout=600)
                    summaries.append(json.loads(out.strip().splitlines()[-1]))
            total_turns = sum(s["turns"] for s in summaries)
            total_fallbacks = sum(s["fallbacks"] for s in summaries)
            wall = max(s["wall_s"] for s in summaries)
            results[f"robots_{n}"] = {
                "turns_per_s": total_turns / wall,
                "fallback_rate": total_fallbacks / max(1, total_turns),
                "turns": total_turns,
            }
            r = results[f"robots_{n}"]
            print(
                f"fleet      {n} robots: {r['turns_per_s']:6.2f} turns/s (all robots, session wall)"
                f"   fallback rate {r['fallback_rate']:.3f} ({total_turns} turns)"
            )
    finally:
        server.stop()
    return results


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--requests", type=int, default=40, help="requests per client")
    parser.add_argument("--turns", type=int, default=6, help="turns per simulated robot")
    parser.add_argument("--lm", default=str(TINY), help="language model of the served policy")
    parser.add_argument("--robots", default="1,2,4", help="fleet sizes")
    args = parser.parse_args()
    import torch

    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory() as tmp:
        serve_toml = Path(tmp) / "serve.toml"
        serve_toml.write_text(
            f"[serve]\nmax_batch = 8\nmax_wait_ms = 5.0\nworkers = 8\n"
            f'[policy]\nkind = "gpt"\nlm = "{args.lm}"\ncandidates = 1\npersonalise = false\n'
            'device = "cpu"\n',
            encoding="utf-8",
        )
        summary: dict[str, Any] = {"bench": "fleet", "machine": f"{os.cpu_count()} CPU cores"}
        summary["transport"] = transport_overhead(args.requests)
        summary["overhead"] = overhead(serve_toml, args.lm, args.requests)
        summary["batching"] = batching(serve_toml, args.requests)
        sizes = tuple(int(n) for n in args.robots.split(","))
        summary["fleet"] = fleet(serve_toml, args.turns, sizes)
    summary["targets"] = {
        "extra_p50_ms<=5": summary["overhead"]["extra_p50_ms"] <= 5.0,
        "transport_extra_p50_ms<=5": summary["transport"]["extra_p50_ms"] <= 5.0,
        "batched_8>=2x": summary["batching"]["ratio_8"] >= 2.0,
    }
    print(json.dumps(summary, sort_keys=True, default=lambda v: round(v, 4)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
