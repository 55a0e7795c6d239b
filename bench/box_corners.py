"""
Every corner of the tolerance box at the allowed speed: the paper's 12 directions and random ones.

For each declared box (``--boxes BRAKE/PAYLOAD ...``, relative tolerances of the brake torques
and the payload mass; ``--base`` and ``--com`` add the base mass and the payload CoM), each
direction gets the estimator's allowed speed on the bundled ``srms_32k.yaml`` (its keep-out
zones included); then every corner, built independently of the estimator
(``test/box_check.py``), and ``--interior`` points drawn inside the box, are integrated at that
speed with the estimator's vouched run. Prints, per box, the largest use of the limits over the
corners and the interior points, how many directions have a corner over 1, and the thread time
of one command's search.

The directions: the paper's configurations 1 and 2 with each unit axis, then ``--n`` random
reachable poses, each with a random unit translation (even) or rotation (odd), from ``--seed``.

Usage: ``.venv/bin/python bench/box_corners.py [--n 60] [--seed 3]`` (about 1 minute per box
here). Never run by the tests: it measures, it does not assert.
"""

import argparse
import json
import os
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(os.path.dirname(HERE), 'test'))

from box_check import corners, interior, uses  # noqa: E402, I100
from helpers import CONFIG_1, CONFIG_2, random_reachable, srms_governor  # noqa: E402, I100

from rms_rate_governor.core.braked_stop import BrakedStop, FloatingChain  # noqa: E402, I100
from rms_rate_governor.core.governor import urdf_text  # noqa: E402
from rms_rate_governor.core.kernels import damped_pinv  # noqa: E402


def directions(arm, n, seed):
    """Return ``[(name, q, twist)]``: the paper's 12, then ``n`` random ones."""
    found = [(f'config {c + 1} axis {a}', q, np.eye(6)[a])
             for c, q in enumerate((CONFIG_1, CONFIG_2)) for a in range(6)]
    rng = np.random.default_rng(seed)
    for k in range(n):
        q = random_reachable(arm, rng)
        twist = rng.normal(size=6)
        twist[:3] /= np.linalg.norm(twist[:3])
        twist[3:] /= np.linalg.norm(twist[3:])
        if k % 2 == 0:
            twist[3:] = 0.0
        else:
            twist[:3] = 0.0
        found.append((f'random {k}', q, twist))
    return found


def check_box(box, cases, n_interior, seed):
    """Return the figures of one box over the directions ``cases``."""
    governor = srms_governor(estimator='braked_stop', **box)
    cfg = governor.config
    stopper = BrakedStop(FloatingChain(urdf_text(cfg), governor.arm))
    sets = corners(stopper, cfg)
    rng = np.random.default_rng(seed)
    rows = []
    for name, q, twist in cases:
        qdot = damped_pinv(governor.arm.state(q).jacobian, 1e-6) @ twist
        start = time.thread_time()
        found = stopper.safe_scale(cfg, q, qdot)
        seconds = time.thread_time() - start
        row = {'direction': name, 'scale': found.scale, 'binding': found.binding,
               'search_ms': 1e3 * seconds, 'runs': found.runs}
        if found.scale > 0.0:
            at = found.scale * qdot
            corner = uses(stopper, cfg, q, at, sets, found.stop.time)
            inside = uses(stopper, cfg, q, at, interior(stopper, cfg, rng, n_interior),
                          found.stop.time) if n_interior else np.zeros(1)
            k = int(np.argmax(corner))
            row.update(worst=float(corner[k]), worst_corner=sets[k][0],
                       interior=float(np.max(inside)), over=int(np.sum(corner > 1.0)))
        else:
            row['reason'] = found.reason
        rows.append(row)
    return {'box': box, 'corners': len(sets), 'rows': rows}


def main(argv=None):
    """Run the check and print its table."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    parser.add_argument('--boxes', nargs='+', default=['0.1/0.05', '0.2/0.05'],
                        help='BRAKE/PAYLOAD relative tolerances, one box each')
    parser.add_argument('--base', type=float, default=0.0, help='base_mass_tolerance')
    parser.add_argument('--com', type=float, default=0.0, help='payload_com_tolerance [m]')
    parser.add_argument('--n', type=int, default=60, help='random directions')
    parser.add_argument('--seed', type=int, default=3)
    parser.add_argument('--interior', type=int, default=4,
                        help='interior points per direction')
    args = parser.parse_args(argv)
    governor = srms_governor(estimator='braked_stop')
    cases = directions(governor.arm, args.n, args.seed)
    report = []
    print(f'{"box":<24}{"corners":>8}{"directions":>11}{"zeroed":>7}{"over 1":>7}'
          f'{"worst corner":>13}{"worst inside":>13}{"search median / p99 ms":>24}')
    for text in args.boxes:
        brake, payload = (float(x) for x in text.split('/'))
        box = {'brake_torque_tolerance': [brake], 'payload_mass_tolerance': payload,
               'base_mass_tolerance': args.base, 'payload_com_tolerance': args.com}
        result = check_box(box, cases, args.interior, args.seed)
        rows = [r for r in result['rows'] if r['scale'] > 0.0]
        ms = np.array([r['search_ms'] for r in result['rows']])
        worst = max(rows, key=lambda r: r['worst'])
        print(f'{text + f" base {args.base:g} com {args.com:g}":<24}{result["corners"]:>8}'
              f'{len(result["rows"]):>11}{len(result["rows"]) - len(rows):>7}'
              f'{sum(r["over"] > 0 for r in rows):>7}{worst["worst"]:>13.4f}'
              f'{max(r["interior"] for r in rows):>13.4f}'
              f'{f"{np.median(ms):.1f} / {np.percentile(ms, 99):.1f}":>24}')
        print(f'    the worst: {worst["direction"]}, corner {worst["worst_corner"]}')
        report.append(result)
    print(json.dumps(report))
    return 0


if __name__ == '__main__':
    sys.exit(main())
