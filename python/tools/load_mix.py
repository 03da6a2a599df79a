#!/usr/bin/env python3
"""A bounded load test of one reach-server on loopback: several server settings side by side.

    python3 python/tools/load_mix.py --binary target/release/reach-server \\
        --scenario scenarios/sorting.toml --clients 16 --seconds 30 \\
        --setting acknowledged="--durability acknowledged" \\
        --setting periodic="--durability periodic" [--rounds 2] [--seed 1]

For each round and each ``--setting NAME="FLAGS"`` (in turn, so that the machine's load falls
on all of them alike) it starts ``BINARY --scenario SCENARIO --db <fresh temp dir>
--listen 127.0.0.1:0 FLAGS``, waits for its graph, and runs CLIENTS threads for SECONDS, each
drawing the mix of operations below from its own seeded generator, then stops the server with
SIGTERM. The mix: 50 % QueryPath of a pair asked before (a library answer), 30 % QueryPath of a
new pair near graph nodes (a graph query that stores its answer), 20 % QueryHeuristic of 16 new
pairs. An unreachable pair (NOT_FOUND, or an infinite cost) is an answer; any other error counts
as an error.

Prints one line per run (operations/s, errors, graph nodes before and after, the server's RSS
at the end) and, per setting, the median operations/s over its rounds and its ratio to the
first setting's; with ``--sample-every SECS``, every SECS seconds of a run its operations/s in
that interval, the graph's nodes and the server's RSS. Exit 0 when no run had an error, 3
otherwise, 1 on bad input.
"""
import argparse
import random
import re
import shlex
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

from rlgp import NotFound, ReachClient, ReachError  # noqa: E402


def start(binary: str, scenario: str, db: str, flags: list[str]) -> tuple[subprocess.Popen, str]:
    cmd = [binary, "--scenario", scenario, "--db", db, "--listen", "127.0.0.1:0", *flags]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    assert proc.stdout is not None
    line = proc.stdout.readline()
    m = re.match(r"listening on (\S+)", line)
    if not m:
        proc.kill()
        raise SystemExit(f"error: {shlex.join(cmd)} printed {line!r}, not 'listening on ADDR'")
    return proc, m.group(1)


def stop_server(proc: subprocess.Popen) -> None:
    """SIGTERM, then a kill if the server has not exited within 30 s."""
    proc.send_signal(signal.SIGTERM)
    try:
        proc.wait(timeout=30)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def rss_mib(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def one_run(args: argparse.Namespace, flags: list[str], seed: int) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        proc, addr = start(args.binary, args.scenario, str(Path(tmp) / "db"), flags)
        try:
            with ReachClient(addr, timeout=60.0) as c:
                c.build(timeout=600.0)
                nodes = c.graph().nodes.positions
                before = c.stats().node_count
                lo = nodes.min(axis=0)
                hi = nodes.max(axis=0)
            stop = time.monotonic() + args.seconds
            counts = [0] * args.clients
            errors: list[str] = []

            def worker(k: int) -> None:
                rng = random.Random(seed * 1000 + k)
                asked: list[tuple[list[float], list[float]]] = []

                def near() -> list[float]:
                    n = nodes[rng.randrange(len(nodes))]
                    return [
                        min(max(float(n[i]) + rng.uniform(-0.03, 0.03), lo[i]), hi[i])
                        for i in range(3)
                    ]

                with ReachClient(addr, timeout=60.0) as c:
                    while time.monotonic() < stop:
                        r = rng.random()
                        try:
                            if r < 0.5 and asked:
                                c.path(*asked[rng.randrange(len(asked))])
                            elif r < 0.8:
                                pair = (near(), near())
                                c.path(*pair)
                                asked.append(pair)
                            else:
                                c.heuristic([(near(), near()) for _ in range(16)])
                        except NotFound:
                            pass
                        except ReachError as e:
                            errors.append(f"{type(e).__name__}: {e}")
                        counts[k] += 1

            threads = [threading.Thread(target=worker, args=(k,)) for k in range(args.clients)]
            t0 = time.monotonic()
            for t in threads:
                t.start()
            # Every --sample-every seconds while the load runs: operations in the interval, the
            # graph's nodes and the server's RSS.
            samples: list[tuple[float, float, int, float]] = []
            if args.sample_every > 0:
                with ReachClient(addr, timeout=60.0) as probe:
                    last_t, last_ops = t0, 0
                    while any(t.is_alive() for t in threads):
                        time.sleep(min(args.sample_every, max(stop - time.monotonic(), 0.05)))
                        now, ops = time.monotonic(), sum(counts)
                        if now - last_t < 0.5 * args.sample_every:
                            break
                        samples.append(
                            ((now - t0), (ops - last_ops) / (now - last_t),
                             probe.stats().node_count, rss_mib(proc.pid))
                        )
                        last_t, last_ops = now, ops
            for t in threads:
                t.join()
            wall = time.monotonic() - t0
            with ReachClient(addr, timeout=60.0) as c:
                after = c.stats().node_count
            rss = rss_mib(proc.pid)
        finally:
            stop_server(proc)
    return {
        "ops_per_s": sum(counts) / wall,
        "ops": sum(counts),
        "errors": errors,
        "nodes": (before, after),
        "rss_mib": rss,
        "samples": samples,
    }


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--binary", required=True)
    p.add_argument("--scenario", required=True)
    p.add_argument("--clients", type=int, default=16)
    p.add_argument("--seconds", type=float, default=30.0)
    p.add_argument("--rounds", type=int, default=1)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--setting", action="append", default=[], metavar='NAME="FLAGS"')
    p.add_argument("--sample-every", type=float, default=0.0, metavar="SECS",
                   help="print operations/s, nodes and RSS every SECS seconds of the load")
    args = p.parse_args()
    if not (1 <= args.clients <= 256 and 0 < args.seconds <= 600 and 1 <= args.rounds <= 20):
        print("error: --clients 1-256, --seconds up to 600, --rounds 1-20", file=sys.stderr)
        return 1
    if not 0 <= args.sample_every <= args.seconds:
        print("error: --sample-every 0 (off) up to --seconds", file=sys.stderr)
        return 1
    settings = []
    for s in args.setting or ["default="]:
        name, sep, flags = s.partition("=")
        if not sep or not name:
            print(f"error: --setting {s!r}: expected NAME=\"FLAGS\"", file=sys.stderr)
            return 1
        settings.append((name, shlex.split(flags)))
    results: dict[str, list[dict]] = {name: [] for name, _ in settings}
    for rnd in range(args.rounds):
        for name, flags in settings:
            r = one_run(args, flags, args.seed + rnd)
            results[name].append(r)
            print(
                f"round {rnd + 1} {name}: {r['ops_per_s']:.1f} operations/s ({r['ops']} in "
                f"{args.seconds:g} s, {args.clients} clients), {len(r['errors'])} errors, "
                f"nodes {r['nodes'][0]} -> {r['nodes'][1]}, RSS {r['rss_mib']:.1f} MiB",
                flush=True,
            )
            for at, rate, nodes_now, rss_now in r["samples"]:
                print(f"  at {at:5.1f} s: {rate:6.1f} operations/s, {nodes_now} nodes, "
                      f"RSS {rss_now:.1f} MiB")
            for e in r["errors"][:3]:
                print(f"  {e}")
    first = statistics.median(r["ops_per_s"] for r in results[settings[0][0]])
    for name, _ in settings:
        med = statistics.median(r["ops_per_s"] for r in results[name])
        print(f"{name}: median {med:.1f} operations/s, {med / first:.2f} x {settings[0][0]}")
    return 3 if any(r["errors"] for rs in results.values() for r in rs) else 0


if __name__ == "__main__":
    sys.exit(main())
