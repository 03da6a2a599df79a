#!/usr/bin/env python3
"""Show that two planner builds give the same plans: plan a sweep with each, then compare them.

    python3 python/tools/same_plans.py run --binary OLD/lgp --root . --seeds 1-20 \\
        --modes rlgp,baseline --out /tmp/plans-old [--scenarios pick_place,sorting] \\
        [--timeout 300] [--jobs 1]
    python3 python/tools/same_plans.py run --binary target/release/lgp --root . --seeds 1-20 \\
        --modes rlgp,baseline --out /tmp/plans-new
    python3 python/tools/same_plans.py compare /tmp/plans-old /tmp/plans-new [--tol-m 0.001]

run
    For every scenario, mode and seed it runs, with cwd ROOT,

        BINARY plan scenarios/NAME.toml --seed N --mode MODE --out OUT/MODE/NAME/seed_N

    writing the planner's stdout and stderr to OUT/MODE/NAME/seed_N/plan.log and the exit code,
    wall time and whether it was killed to OUT/MODE/NAME/seed_N/run.json. ``--scenarios``
    defaults to every ROOT/scenarios/*.toml (by stem); ``--seeds`` takes ranges and lists
    (``1-20``, ``1,4,7-9``). A run whose plan.json already exists is skipped, so an interrupted
    sweep resumes where it stopped. ``--timeout`` is this tool's wall-clock bound per run (the
    planner is killed past it and writes no plan.json, so a later ``run`` retries it); it is not
    passed to the planner. One progress line is printed per run. Exit 0 when every run has a
    plan.json, 3 when some have none (killed or crashed), 1 on bad input.

compare
    For every OLD_OUT/MODE/NAME/seed_N/plan.json and its NEW_OUT counterpart it compares
    ``success`` and ``status`` (equal), ``actions`` (equal as JSON) and
    ``metrics.path_length_m`` (within ``--tol-m`` metres; absent on both sides counts as equal).
    It prints a table per scenario and mode (runs compared, identical, differing, only in one
    sweep), then every differing or missing run with what differs. Exit 0 when everything
    matches, 3 when something differs or is missing, 1 on bad input.
"""
import argparse
import json
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor, as_completed
from pathlib import Path

MODES = ('rlgp', 'baseline')
PLAN = 'plan.json'
LOG = 'plan.log'
RECORD = 'run.json'
PATH_KEY = ('metrics', 'path_length_m')
EXIT_DIFFERENT = 3


class InputError(Exception):
    """Bad input: reported as one `error: ...` line and exit code 1."""


class Parser(argparse.ArgumentParser):
    """argparse with one-line errors and exit code 1."""

    def error(self, message):
        raise InputError(f'{self.prog}: {message}')


# ---------------------------------------------------------------------------------------------
# run


def parse_seeds(text):
    seeds = []
    for part in text.split(','):
        lo, dash, hi = part.strip().partition('-')
        try:
            first, last = int(lo), int(hi if dash else lo)
        except ValueError:
            raise InputError(f'--seeds: {part!r} is not a seed or a range like 1-20') from None
        if first < 0 or last < first:
            raise InputError(f'--seeds: {part!r} is not an increasing range of seeds >= 0')
        seeds.extend(range(first, last + 1))
    return sorted(set(seeds))


def parse_list(text, flag):
    items = [item.strip() for item in text.split(',') if item.strip()]
    if not items:
        raise InputError(f'{flag}: empty list')
    return list(dict.fromkeys(items))


def parse_modes(text):
    modes = parse_list(text, '--modes')
    unknown = [m for m in modes if m not in MODES]
    if unknown:
        raise InputError(f"--modes: unknown mode {unknown[0]!r} (known: {', '.join(MODES)})")
    return modes


def scenario_names(root, text):
    folder = root / 'scenarios'
    if text is None:
        names = sorted(p.stem for p in folder.glob('*.toml'))
        if not names:
            raise InputError(f'{folder}: no *.toml scenarios')
        return names
    names = parse_list(text, '--scenarios')
    missing = [n for n in names if not (folder / f'{n}.toml').is_file()]
    if missing:
        raise InputError(f'--scenarios: {folder / (missing[0] + ".toml")} does not exist')
    return names


def check_run_args(args):
    if not args.binary.is_file():
        raise InputError(f'--binary: {args.binary} is not a file')
    if not args.root.is_dir():
        raise InputError(f'--root: {args.root} is not a directory')
    if not args.timeout > 0:
        raise InputError('--timeout: must be more than 0 seconds')
    if args.jobs < 1:
        raise InputError('--jobs: must be at least 1')


def run_dir(out, mode, scenario, seed):
    return out / mode / scenario / f'seed_{seed}'


def plan_command(binary, scenario, seed, mode, folder):
    return [str(binary), 'plan', f'scenarios/{scenario}.toml', '--seed', str(seed),
            '--mode', mode, '--out', str(folder)]


def plan_once(binary, root, scenario, mode, seed, folder, timeout):
    """Run the planner once; return (exit code or None when killed, wall seconds)."""
    folder.mkdir(parents=True, exist_ok=True)
    cmd = plan_command(binary, scenario, seed, mode, folder)
    start = time.monotonic()
    with open(folder / LOG, 'w') as log:
        try:
            code = subprocess.run(cmd, cwd=root, stdout=log, stderr=subprocess.STDOUT,
                                  stdin=subprocess.DEVNULL, timeout=timeout).returncode
        except subprocess.TimeoutExpired:
            code = None
    elapsed = time.monotonic() - start
    record = {'command': cmd, 'cwd': str(root), 'exit_code': code, 'timed_out': code is None,
              'timeout_s': timeout, 'wall_s': round(elapsed, 3)}
    (folder / RECORD).write_text(json.dumps(record, indent=2) + '\n')
    return code, elapsed


def plan_status(folder):
    try:
        return read_plan(folder / PLAN).get('status', '?')
    except InputError:
        return 'unreadable plan.json'


def sweep_jobs(out, scenarios, seeds, modes):
    for scenario in scenarios:
        for mode in modes:
            for seed in seeds:
                yield scenario, mode, seed, run_dir(out, mode, scenario, seed)


def describe_run(label, code, elapsed, folder):
    if code is None:
        return f'{label}: TIMEOUT after {elapsed:.1f} s (killed, no plan.json)'
    if not (folder / PLAN).is_file():
        return f'{label}: exit {code}, NO plan.json, {elapsed:.1f} s'
    return f'{label}: exit {code}, {plan_status(folder)}, {elapsed:.1f} s'


def cmd_run(args):
    check_run_args(args)
    binary, root, out = args.binary.resolve(), args.root.resolve(), args.out.resolve()
    scenarios = scenario_names(root, args.scenarios)
    seeds, modes = parse_seeds(args.seeds), parse_modes(args.modes)
    jobs = list(sweep_jobs(out, scenarios, seeds, modes))
    width = len(str(len(jobs)))
    todo, done = [], 0
    for scenario, mode, seed, folder in jobs:
        if (folder / PLAN).is_file():
            done += 1
            print(f'[{done:{width}}/{len(jobs)}] {mode}/{scenario}/seed_{seed}: skipped '
                  f'(plan.json exists: {plan_status(folder)})', flush=True)
        else:
            todo.append((scenario, mode, seed, folder))
    print(f'{len(todo)} runs to plan, {done} skipped, {args.jobs} at a time', flush=True)
    failed = []
    start = time.monotonic()
    with ThreadPoolExecutor(max_workers=args.jobs) as pool:
        futures = {pool.submit(plan_once, binary, root, scenario, mode, seed, folder,
                               args.timeout): (scenario, mode, seed, folder)
                   for scenario, mode, seed, folder in todo}
        for future in as_completed(futures):
            scenario, mode, seed, folder = futures[future]
            code, elapsed = future.result()
            done += 1
            label = f'[{done:{width}}/{len(jobs)}] {mode}/{scenario}/seed_{seed}'
            print(describe_run(label, code, elapsed, folder), flush=True)
            if not (folder / PLAN).is_file():
                failed.append(f'{mode}/{scenario}/seed_{seed}')
    print(f'planned {len(todo)} runs in {time.monotonic() - start:.0f} s; '
          f'{len(failed)} without plan.json' + (f": {', '.join(failed)}" if failed else ''))
    return EXIT_DIFFERENT if failed else 0


# ---------------------------------------------------------------------------------------------
# compare


def read_plan(path):
    try:
        plan = json.loads(path.read_text())
    except OSError as e:
        raise InputError(f'{path}: {e.strerror}') from None
    except ValueError as e:
        raise InputError(f'{path}: not valid JSON: {e}') from None
    if not isinstance(plan, dict):
        raise InputError(f'{path}: not a JSON object')
    return plan


def find_plans(out):
    """Map run key (mode, scenario, seed folder) to plan.json path under a sweep folder."""
    if not out.is_dir():
        raise InputError(f'{out} is not a directory')
    plans = {}
    for path in out.rglob(PLAN):
        parts = path.relative_to(out).parent.parts
        if len(parts) != 3:
            raise InputError(f'{path}: not laid out as MODE/SCENARIO/seed_N/{PLAN}')
        plans[parts] = path
    return plans


def lookup(plan, keys):
    for key in keys:
        if not isinstance(plan, dict) or key not in plan:
            return None
        plan = plan[key]
    return plan


def canonical(value):
    return json.dumps(value, sort_keys=True)


def short(value, limit=120):
    text = canonical(value)
    return text if len(text) <= limit else text[:limit - 3] + '...'


def diff_actions(old, new):
    if canonical(old) == canonical(new):
        return None
    if not (isinstance(old, list) and isinstance(new, list)):
        return f'actions: {short(old)} vs {short(new)}'
    for i, (a, b) in enumerate(zip(old, new)):
        if canonical(a) != canonical(b):
            return f'actions[{i}] of {len(old)} vs {len(new)}: {short(a)} vs {short(b)}'
    return f'actions: {len(old)} vs {len(new)} actions, the same up to the shorter'


def diff_length(old, new, tol):
    name = '.'.join(PATH_KEY)
    numbers = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in (old, new))
    if numbers:
        if old == new or abs(new - old) <= tol:
            return None
        return f'{name}: {old:.6f} vs {new:.6f} (diff {new - old:+.6f} m, tolerance {tol} m)'
    if canonical(old) == canonical(new):
        return None
    return f'{name}: {short(old)} vs {short(new)}'


def diff_field(key, old, new):
    if canonical(old) == canonical(new):
        return None
    return f'{key}: {short(old)} vs {short(new)}'


def diff_plans(old, new, tol):
    """What differs between two plans, as a list of one-line descriptions (empty: the same)."""
    diffs = [diff_field(key, old.get(key), new.get(key)) for key in ('success', 'status')]
    diffs.append(diff_actions(old.get('actions'), new.get('actions')))
    diffs.append(diff_length(lookup(old, PATH_KEY), lookup(new, PATH_KEY), tol))
    return [d for d in diffs if d]


def seed_order(key):
    mode, scenario, seed = key
    number = seed.removeprefix('seed_')
    return scenario, mode, (0, int(number), '') if number.isdigit() else (1, 0, seed)


def compare_runs(old_plans, new_plans, tol):
    """Per run key: 'same', 'only old', 'only new' or a list of differences."""
    results = {}
    for key in sorted(old_plans.keys() | new_plans.keys(), key=seed_order):
        if key not in new_plans:
            results[key] = 'only old'
        elif key not in old_plans:
            results[key] = 'only new'
        else:
            diffs = diff_plans(read_plan(old_plans[key]), read_plan(new_plans[key]), tol)
            results[key] = diffs or 'same'
    return results


def tally(results):
    """Per (scenario, mode): counts of compared, identical, differing, only old, only new."""
    rows = {}
    for (mode, scenario, _), result in results.items():
        row = rows.setdefault((scenario, mode), dict.fromkeys(
            ('compared', 'identical', 'differing', 'only old', 'only new'), 0))
        if isinstance(result, list):
            row['compared'] += 1
            row['differing'] += 1
        elif result == 'same':
            row['compared'] += 1
            row['identical'] += 1
        else:
            row[result] += 1
    return rows


def print_table(rows, old_out, new_out):
    print(f'old: {old_out}\nnew: {new_out}\n')
    header = ('scenario', 'mode', 'compared', 'identical', 'differing', 'only old', 'only new')
    print('| ' + ' | '.join(header) + ' |')
    print('|---|---|' + '---:|' * (len(header) - 2))
    totals = dict.fromkeys(header[2:], 0)
    for (scenario, mode), row in rows.items():
        print(f'| {scenario} | {mode} | ' + ' | '.join(str(row[h]) for h in header[2:]) + ' |')
        for h in header[2:]:
            totals[h] += row[h]
    print('| all | | ' + ' | '.join(str(totals[h]) for h in header[2:]) + ' |')
    return totals


def print_problems(results):
    problems = [(key, result) for key, result in results.items() if result != 'same']
    if not problems:
        print('\nevery plan is the same in both sweeps')
        return
    print(f'\n{len(problems)} runs differ or are missing:')
    for key, result in problems:
        label = '/'.join(key)
        if isinstance(result, list):
            print(f'  {label}: ' + '; '.join(result))
        else:
            side = 'new' if result == 'only old' else 'old'
            print(f'  {label}: plan.json missing in the {side} sweep')


def cmd_compare(args):
    if not (args.tol_m >= 0):
        raise InputError('--tol-m: must be 0 or more metres')
    old_plans, new_plans = find_plans(args.old_out), find_plans(args.new_out)
    if not old_plans and not new_plans:
        raise InputError(f'no {PLAN} under {args.old_out} or {args.new_out}')
    results = compare_runs(old_plans, new_plans, args.tol_m)
    totals = print_table(tally(results), args.old_out, args.new_out)
    print_problems(results)
    return 0 if totals['compared'] == totals['identical'] == len(results) else EXIT_DIFFERENT


# ---------------------------------------------------------------------------------------------


def build_parser():
    parser = Parser(prog='same_plans.py', description=__doc__.split('\n\n')[0],
                    formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest='command', required=True, parser_class=Parser)
    run = sub.add_parser('run', help='plan a sweep with one binary')
    run.add_argument('--binary', type=Path, required=True, help='the lgp binary')
    run.add_argument('--root', type=Path, required=True,
                     help='checkout whose scenarios/ and robots/ are planned (the cwd of each run)')
    run.add_argument('--scenarios', help='comma-separated scenario stems (default: every '
                     'ROOT/scenarios/*.toml)')
    run.add_argument('--seeds', default='1-20', help='seeds, e.g. 1-20 or 1,3,5-7 (default 1-20)')
    run.add_argument('--modes', default='rlgp,baseline',
                     help='comma-separated modes: rlgp, baseline (default both)')
    run.add_argument('--out', type=Path, required=True, help='sweep folder')
    run.add_argument('--timeout', type=float, default=300,
                     help='seconds per run before the planner is killed (default 300)')
    run.add_argument('--jobs', type=int, default=1, help='runs at a time (default 1)')
    run.set_defaults(func=cmd_run)
    compare = sub.add_parser('compare', help='compare two sweeps')
    compare.add_argument('old_out', type=Path, metavar='OLD_OUT')
    compare.add_argument('new_out', type=Path, metavar='NEW_OUT')
    compare.add_argument('--tol-m', type=float, default=0.001,
                         help='path length tolerance in metres (default 0.001)')
    compare.set_defaults(func=cmd_compare)
    return parser


def main(argv=None):
    try:
        args = build_parser().parse_args(argv)
        return args.func(args)
    except InputError as e:
        print(f'error: {e}', file=sys.stderr)
        return 1


if __name__ == '__main__':
    sys.exit(main())
