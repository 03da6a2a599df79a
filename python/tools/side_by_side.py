#!/usr/bin/env python3
"""Two planner builds side by side, seed by seed: for each seed the old build plans, then the
new one, each as its own `lgp plan` process with a fresh in-process graph, so both see the same
load on a shared machine. Prints one row per scenario: verified, median planning time of each
and their ratio (the median of the new over the median of the old), mean base path, median
verifier time, path optimisations and restarts per plan.

    python3 python/tools/side_by_side.py --old OLD/target/release/lgp --old-root OLD \\
        --new target/release/lgp --scenarios pick_place table_clearing --seeds 1-100 --out OUT

`--old-root` is the old build's checkout (its scenarios and robots are the ones it plans);
the new build plans from this checkout. Plans go to OUT/<old|new>/<scenario>/seed_<N>.
"""
import argparse
import json
import statistics
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


def seeds(text):
    out = []
    for part in text.split(','):
        lo, _, hi = part.partition('-')
        out.extend(range(int(lo), int(hi or lo) + 1))
    return out


def plan(binary, root, scenario, seed, out, timeout):
    out.mkdir(parents=True, exist_ok=True)
    cmd = [str(binary), 'plan', f'scenarios/{scenario}.toml', '--seed', str(seed), '--out', str(out)]
    try:
        subprocess.run(cmd, cwd=root, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                       timeout=timeout)
    except subprocess.TimeoutExpired:
        return None
    try:
        p = json.loads((out / 'plan.json').read_text())
    except (OSError, ValueError):
        return None
    m = p['metrics']
    return {
        'solved': p.get('success') is True,
        'time': m['planning_time_s'],
        'path': m['path_length_m'],
        'verify': m.get('verify_s', 0.0),
        'optimisations': m.get('path_optimisations', 0),
        'restarts': m.get('restarts', 0),
    }


def summary(runs):
    solved = [r for r in runs if r and r['solved']]
    timed = [r for r in runs if r]
    if not timed:
        return None
    return {
        'verified': len(solved),
        'n': len(runs),
        'time': statistics.median(r['time'] for r in timed),
        'path': statistics.mean(r['path'] for r in solved) if solved else float('nan'),
        'verify': statistics.median(r['verify'] for r in timed),
        'optimisations': statistics.mean(r['optimisations'] for r in timed),
        'restarts': statistics.mean(r['restarts'] for r in timed),
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--old', type=Path, required=True, help='the old lgp binary')
    ap.add_argument('--old-root', type=Path, required=True, help="the old build's checkout")
    ap.add_argument('--new', type=Path, default=REPO / 'target' / 'release' / 'lgp')
    ap.add_argument('--scenarios', nargs='+', required=True)
    ap.add_argument('--seeds', default='1-100')
    ap.add_argument('--out', type=Path, required=True)
    ap.add_argument('--timeout', type=float, default=600, help='seconds per plan')
    a = ap.parse_args()
    for b in (a.old, a.new):
        if not b.is_file():
            print(f'error: {b} is not a file (build it first)', file=sys.stderr)
            sys.exit(1)
    print('| scenario | verified old / new | time median old / new | ratio | path mean old / new '
          '| verify median old / new | path optimisations old / new | restarts old / new |')
    print('|---|---|---|---|---|---|---|---|')
    for scn in a.scenarios:
        runs = {'old': [], 'new': []}
        for s in seeds(a.seeds):
            for side, binary, root in (('old', a.old, a.old_root), ('new', a.new, REPO)):
                out = a.out / side / scn / f'seed_{s}'
                runs[side].append(plan(binary.resolve(), root, scn, s, out, a.timeout))
        o, n = summary(runs['old']), summary(runs['new'])
        if not o or not n:
            print(f'| {scn} | no plans | | | | | | |')
            continue
        print(f"| {scn} | {o['verified']} / {n['verified']} of {o['n']} "
              f"| {1000 * o['time']:.0f} / {1000 * n['time']:.0f} ms | {n['time'] / o['time']:.2f} "
              f"| {o['path']:.2f} / {n['path']:.2f} m | {1000 * o['verify']:.1f} / {1000 * n['verify']:.1f} ms "
              f"| {o['optimisations']:.2f} / {n['optimisations']:.2f} "
              f"| {o['restarts']:.2f} / {n['restarts']:.2f} |", flush=True)


if __name__ == '__main__':
    main()
