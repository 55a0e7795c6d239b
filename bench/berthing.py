"""
The berthing figures: closest approach per zone, time at the limit, against a constant limit.

The bundled ``test/bags/srms_32k_berthing`` is governed again by the core governor with
``config/srms_32k_berthing.yaml``, each command with the newest joint state before it (as the
generator made it, and as the node governs it). Prints a table and one JSON object. Usage:
``.venv/bin/python bench/berthing.py [--bag DIR] [--standoff 0.1 0.05]``. Never run by the
tests: it measures, it does not assert.

A constant limit that never crosses the margin, for a standoff ``s``: the fastest constant
speed, straight down, whose braked stop travels at most ``s`` at every pose of the descent
(``braked_stop`` with ``stop_distance = s``, no zones), so that an operator driving at it may
brake at any moment until the payload is ``s`` from the margin. Its time is the descent's
distance to that point over the speed; the governor's time is when its payload first came
within ``s`` of the margin.
"""

import argparse
import json
import os
import sys

import numpy as np

from rms_rate_governor.bags import generate as bag_gen
from rms_rate_governor.bags.rosbag import deserialize, read_bag
from rms_rate_governor.core.braked_stop import FloatingChain
from rms_rate_governor.core.governor import build_governor, urdf_text
from rms_rate_governor.core.params import build_config, load_yaml_parameters, without_zones
from rms_rate_governor.core.resources import data_path
from rms_rate_governor.core.scene import box_points, zone_distances

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DOWN = np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0])


def replay(bag):
    """Return the bag's joint states and commands, each as (t [s], values) in bag order."""
    joints, commands = [], []
    start = None
    for msg in read_bag(bag):
        start = msg.timestamp if start is None else start
        t = (msg.timestamp - start) * 1e-9
        obj = deserialize(msg)
        if msg.topic == bag_gen.JOINT_TOPIC:
            joints.append((t, np.asarray(obj.position, dtype=float)))
        elif msg.topic == bag_gen.COMMAND_TOPIC:
            tw = obj.twist
            commands.append((t, np.array([tw.linear.x, tw.linear.y, tw.linear.z,
                                          tw.angular.x, tw.angular.y, tw.angular.z])))
    return joints, commands


def main(argv=None):
    """Print the berthing figures."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    parser.add_argument('--bag', default=os.path.join(REPO, 'test', 'bags',
                                                      'srms_32k_berthing'))
    parser.add_argument('--standoff', type=float, nargs='+', default=[0.1, 0.05])
    args = parser.parse_args(argv)
    values = load_yaml_parameters(data_path('config', bag_gen.BERTHING_CONFIG))
    cfg = build_config(values)
    governor = build_governor(cfg)
    chain = FloatingChain(urdf_text(cfg), governor.arm)
    points = box_points(cfg)
    joints, commands = replay(args.bag)
    dist = np.array([zone_distances(cfg, p + points @ r.T)
                     for p, r in (chain.tool_pose(q) for _, q in joints)])
    t_joints = np.array([t for t, _ in joints])
    # every command governed with the newest joint state before it
    rows = []
    k = 0
    for t, cmd in commands:
        while k + 1 < len(joints) and joints[k + 1][0] <= t:
            k += 1
        out = governor.step(joints[k][1], cmd)
        rows.append((t, float(np.linalg.norm(out.twist[:3])),
                     float(np.linalg.norm(out.max_safe[:3])),
                     out.estimate.limit if out.estimate else '', out.reason))
    spans = np.diff([r[0] for r in rows] + [rows[-1][0] + bag_gen.PERIOD])
    at_limit = zone_bound = zeroed = 0.0
    for (t, speed, safe, limit, reason), span in zip(rows, spans):
        if speed > 0.0 and speed >= (1 - 1e-3) * safe:
            at_limit += span
            zone_bound += span if limit.startswith('zone') else 0.0
        if speed == 0.0 and 'keep-out zone' in reason:
            zeroed += span
    result = {'bag': args.bag, 'margin_m': cfg.clearance_margin,
              'closest_m': {n: float(np.min(dist[:, z])) for z, n in enumerate(cfg.zone_names)},
              'time_at_limit_s': at_limit, 'time_zone_bound_s': zone_bound,
              'time_zeroed_by_a_zone_s': zeroed, 'constant_limit': []}
    # the descent: from the first full-deflection command down to its release
    down = [t for t, cmd in commands if cmd[2] >= cfg.full_deflection_threshold]
    t0, t1 = down[0], [t for t, cmd in commands if t > down[0] and cmd[2] <= 0.0][0]
    leg = (t_joints >= t0) & (t_joints <= t1)
    floor = cfg.zone_names.index('floor')
    depth = dist[leg, floor]
    # the constant limit: braked_stop along DOWN with the standoff as the travel limit
    free = without_zones(values)
    free['mode'] = 'clip'
    for standoff in args.standoff:
        free['stop_distance'] = standoff
        slow = build_governor(build_config(free))
        poses = [q for (t, q), inside in zip(joints, leg) if inside][::25]
        v_c = min(float(np.linalg.norm(slow.step(q, 10.0 * DOWN).twist[:3])) for q in poses)
        reach = depth[0] - (cfg.clearance_margin + standoff)
        within = np.nonzero(depth <= cfg.clearance_margin + standoff)[0]
        t_gov = float(t_joints[leg][within[0]] - t0) if within.size else float('nan')
        result['constant_limit'].append({
            'standoff_m': standoff, 'constant_speed_m_s': v_c, 'distance_m': float(reach),
            'constant_time_s': float(reach / v_c), 'governed_time_s': t_gov,
            'times_faster': float(reach / v_c / t_gov)})
    print(f'margin {cfg.clearance_margin} m; closest approach per zone [m]: ' +
          ', '.join(f'{n} {d:.4f}' for n, d in result['closest_m'].items()))
    print(f'time at the safe limit {at_limit:.2f} s (a zone binding {zone_bound:.2f} s), '
          f'zeroed by a zone {zeroed:.2f} s')
    for row in result['constant_limit']:
        print(f'standoff {row["standoff_m"]} m: constant {row["constant_speed_m_s"]:.4f} m/s '
              f'takes {row["constant_time_s"]:.1f} s for {row["distance_m"]:.3f} m, the '
              f'governor {row["governed_time_s"]:.1f} s: {row["times_faster"]:.2f} times faster')
    print(json.dumps(result))
    return 0


if __name__ == '__main__':
    sys.exit(main())
