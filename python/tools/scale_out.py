#!/usr/bin/env python3
"""Planner processes against one reach-server: plans per second, server CPU, cached share.

    python3 python/tools/scale_out.py --server-binary target/release/reach-server \\
        --lgp target/release/lgp --scenario scenarios/pick_place.toml \\
        --processes 1,2,4,8 --runs 12 --rounds 2

For each round and each process count N (counts in turn, so that the machine's load falls on
all alike): a server on 127.0.0.1 with a fresh temporary db, then N ``lgp bench --modes rlgp
--server ADDR`` processes at once, worker i on seeds ``1 + i*runs .. (i+1)*runs`` (so N workers
plan N times as many problems): once on the empty library (``cold``), then the same sweep again
on the same server (``warm``: what a repeated sweep, or planners asking what others asked, get). Measured per level: wall time from the first worker's start to
the last one's exit; plans and verified plans (the workers' runs.csv); plans per second; the
server's CPU time over that wall time (/proc/PID/stat, user + system), as cores and per plan;
the planners' CPU (their rusage); the server's cached share (library hits over queries, from
GetStats before and after). Prints one row per round and level and, with several rounds, the
median per level, as a markdown table. Exit 0, or 1 on bad input or when a worker fails.
"""
import argparse
import csv
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

import rlgp  # noqa: E402
from load_mix import start, stop_server  # noqa: E402  (beside this file)

TICKS = os.sysconf("SC_CLK_TCK")


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of a running process, in seconds."""
    stat = Path(f"/proc/{pid}/stat").read_text()
    # Fields after the command name (which may hold spaces) in parentheses.
    fields = stat[stat.rindex(")") + 2:].split()
    return (int(fields[11]) + int(fields[12])) / TICKS


def plans_of(folder: Path) -> tuple[int, int]:
    """(runs, verified runs) of one worker's runs.csv."""
    with open(folder / "runs.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    return len(rows), sum(1 for r in rows if r["success"] == "true")


def sweep(args: argparse.Namespace, n: int, addr: str, client: rlgp.ReachClient, pid: int,
          folder: Path) -> dict:
    """N bench workers at once against the server at ``addr``; the figures of that pass."""
    before = client.stats()
    cpu0 = cpu_seconds(pid)
    t0 = time.perf_counter()
    workers = []
    for i in range(n):
        out = folder / f"bench-{i}"
        cmd = [args.lgp, "-q", "bench", "--scenario", args.scenario, "--modes", "rlgp",
               "--server", addr, "--runs", str(args.runs),
               "--first-seed", str(1 + i * args.runs), "--out", str(out)]
        log = open(folder / f"bench-{i}.log", "w")
        workers.append((subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT), out, log))
    planner_cpu = 0.0
    failed = None
    for w, out, log in workers:
        _, status, usage = os.wait4(w.pid, 0)
        w.returncode = os.waitstatus_to_exitcode(status)
        log.close()
        planner_cpu += usage.ru_utime + usage.ru_stime
        if w.returncode != 0 and failed is None:
            tail = (Path(log.name).read_text().strip().splitlines() or ["(no output)"])[-1]
            failed = f"error: a bench worker exited {w.returncode}: {tail}"
    if failed:
        raise SystemExit(failed)
    wall = time.perf_counter() - t0
    cpu = cpu_seconds(pid) - cpu0
    after = client.stats()
    plans = verified = 0
    for _, out, _ in workers:
        p, v = plans_of(out)
        plans, verified = plans + p, verified + v
    queries = after.queries - before.queries
    hits = after.library_hits - before.library_hits
    return {
        "processes": n, "plans": plans, "verified": verified, "wall_s": wall,
        "plans_per_s": plans / wall, "server_cpu_s": cpu, "server_cores": cpu / wall,
        "server_ms_per_plan": 1000 * cpu / plans, "planner_cores": planner_cpu / wall,
        "queries": queries, "cached_share": hits / queries if queries else float("nan"),
        "queries_per_server_core_s": queries / cpu if cpu > 0 else float("nan"),
    }


def one_level(args: argparse.Namespace, n: int, folder: Path) -> list[dict]:
    """A server on a fresh db; the sweep once on its empty library (cold), then again (warm)."""
    folder.mkdir(parents=True)
    proc, addr = start(args.server_binary, args.scenario, str(folder / "db"), [])
    try:
        with rlgp.ReachClient(addr, timeout=120) as client:
            # The graph is built once health says SERVING: its build is not the workers' load.
            deadline = time.monotonic() + 300
            while client.health() != "SERVING":
                if time.monotonic() > deadline:
                    raise SystemExit(f"error: the server at {addr} was not SERVING within 300 s")
                time.sleep(0.05)
            rows = []
            for library in ("cold", "warm"):
                (folder / library).mkdir()
                r = sweep(args, n, addr, client, proc.pid, folder / library)
                r["library"] = library
                rows.append(r)
            return rows
    finally:
        stop_server(proc)


COLUMNS = [
    ("library", "library", "{}"), ("processes", "processes", "{}"), ("plans", "plans", "{}"), ("verified", "verified", "{}"),
    ("wall_s", "wall s", "{:.1f}"), ("plans_per_s", "plans/s", "{:.2f}"),
    ("server_cores", "server cores", "{:.3f}"), ("server_ms_per_plan", "server ms/plan", "{:.1f}"),
    ("planner_cores", "planner cores", "{:.2f}"), ("queries", "queries", "{}"),
    ("cached_share", "cached share", "{:.0%}"),
    ("queries_per_server_core_s", "queries per server core-s", "{:.0f}"),
]


def table(rows: list[dict], label: str) -> str:
    head = "| " + " | ".join([label] + [c[1] for c in COLUMNS]) + " |"
    rule = "|" + "---|" * (len(COLUMNS) + 1)
    body = ["| " + " | ".join([str(r.get("_label", ""))] + [fmt.format(r[k]) for k, _, fmt in COLUMNS]) + " |"
            for r in rows]
    return "\n".join([head, rule, *body])


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--server-binary", required=True)
    p.add_argument("--lgp", required=True)
    p.add_argument("--scenario", required=True)
    p.add_argument("--processes", default="1,2,4,8", help="comma-separated process counts")
    p.add_argument("--runs", type=int, default=12, help="plans per process")
    p.add_argument("--rounds", type=int, default=2)
    args = p.parse_args()
    try:
        counts = [int(c) for c in args.processes.split(",")]
    except ValueError:
        print(f"error: --processes {args.processes!r}: give counts such as 1,2,4,8", file=sys.stderr)
        return 1
    if not all(1 <= c <= 16 for c in counts) or not (1 <= args.runs <= 1000) or not (1 <= args.rounds <= 10):
        print("error: --processes 1-16 each, --runs 1-1000, --rounds 1-10", file=sys.stderr)
        return 1
    for f in (args.server_binary, args.lgp, args.scenario):
        if not Path(f).is_file():
            print(f"error: {f}: no such file", file=sys.stderr)
            return 1
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for rnd in range(1, args.rounds + 1):
            for n in counts:
                for r in one_level(args, n, Path(tmp) / f"round-{rnd}-{n}"):
                    r["_label"] = rnd
                    rows.append(r)
                    print(table([r], "round").splitlines()[-1], flush=True)
    print()
    print(table(rows, "round"))
    if args.rounds > 1:
        medians = []
        for library in ("cold", "warm"):
            for n in counts:
                of = [r for r in rows if r["processes"] == n and r["library"] == library]
                m = {k: statistics.median(r[k] for r in of) for k, _, _ in COLUMNS[1:]}
                m["processes"], m["plans"], m["verified"], m["queries"] = (
                    n, int(m["plans"]), int(m["verified"]), int(m["queries"]))
                m["library"], m["_label"] = library, "median"
                medians.append(m)
        print()
        print(table(medians, "of rounds"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
