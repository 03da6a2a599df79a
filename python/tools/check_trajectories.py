#!/usr/bin/env python3
"""Outside checks of timed trajectories in plan.json files (no planner code): the largest step
between consecutive points (base xy, the prismatic lifts, every angle), and the largest mean
speed over a segment against the plan's own `trajectory.velocity_limits` (a lower bound on the
peak speed, so a figure over 1 is a violation).

    python3 python/tools/check_trajectories.py OUT      # OUT/plans/<scenario>/seed_<N>/plan.json,
                                                        # as audit_plans.py writes them
"""
import collections
import glob
import json
import math
import sys

if len(sys.argv) != 2 or not glob.glob(f'{sys.argv[-1]}/plans/*/seed_*/plan.json'):
    print('usage: check_trajectories.py OUT  (OUT/plans/<scenario>/seed_<N>/plan.json)', file=sys.stderr)
    sys.exit(2)
root = sys.argv[1]
worst = collections.defaultdict(lambda: [0.0, ''])
n = 0
for f in sorted(glob.glob(f'{root}/plans/*/seed_*/plan.json')):
    p = json.load(open(f))
    if p.get('status') != 'solved':
        continue
    n += 1
    t = p['trajectory']; names = t['joint_names']; pts = t['points']; ts = t['time_from_start']
    vl = t['velocity_limits']
    lim = {k: v for k, v in vl.items()} if isinstance(vl, dict) else dict(zip(names, vl))
    rev = {nm for nm in names if nm not in ('base_x', 'base_y')}
    for i in range(1, len(pts)):
        dt = ts[i] - ts[i - 1]
        if not dt > 0:
            worst['non_increasing_time'] = [1, f]; continue
        bxy = math.hypot(pts[i][0] - pts[i-1][0], pts[i][1] - pts[i-1][1])
        if bxy > worst['base_step_m'][0]: worst['base_step_m'] = [bxy, f]
        for j, nm in enumerate(names[2:], start=2):
            d = abs(pts[i][j] - pts[i-1][j])
            key = 'prismatic_step_m' if nm in ('torso_lift_joint', 'arm_lift_joint') else 'revolute_step_rad'
            if d > worst[key][0]: worst[key] = [d, f]
        # average speed over the segment against the limits (a lower bound on the peak)
        for j, nm in enumerate(names):
            if nm in ('base_x', 'base_y'):
                continue
            l = lim.get(nm)
            if l is None or l <= 0: continue
            r = abs(pts[i][j] - pts[i-1][j]) / dt / l
            if r > worst['speed_over_limit'][0]: worst['speed_over_limit'] = [r, f + ' ' + nm]
        bl = lim.get('base_x')
        if bl:
            r = bxy / dt / bl
            if r > worst['base_speed_over_limit'][0]: worst['base_speed_over_limit'] = [r, f]
print(n, 'solved plans')
for k, (v, f) in sorted(worst.items()):
    print(f'{k}: {v:.4f}  ({f})')
