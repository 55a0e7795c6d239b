"""
``rms_bag_report``: what a recorded governor run did, from its bag.

It reads a bag recorded by ``rms_bag_replay`` or ``ros2 bag record``, with the topics
``/joint_states``, ``.../cmd_in``, ``.../cmd_out``, ``.../max_safe_twist`` and
``/diagnostics``, and computes per-axis statistics, the outputs above the safe speed of their
moment, the time at the limit and the time from each joint-state dropout to the first zero
output. With ``--config`` naming the governor's parameter file, and keep-out zones in it, it
also computes from the recorded joint states the clearance of the tool origin and the payload
box's corners from each zone over time, and its closest approach. It can also write a PNG plot
(with the clearance over time when there is one). When the bag has the governor's latched
``.../safety_config``, the report lists the safety checksums in force and from when, and with
``--config`` the params file's own checksum beside them.

Layer: bags (rosbag2 tools; uses the core).
"""

import argparse
import json
import math
import sys
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from .rosbag import deserialize, read_bag
from .session import AXIS_NAMES
from ..core.braked_stop import FloatingChain
from ..core.governor import build_governor, urdf_text
from ..core.params import build_config, load_yaml_parameters, ParameterError
from ..core.safety import files_checksum
from ..core.scene import box_points, zone_distances

# An output more than this much faster than its safe speed counts as above it.
ABOVE_TOLERANCE = 1e-3
# Spans between outputs longer than this are not counted as time at the limit [s].
MAX_SPAN = 0.2


def _twist(msg) -> List[float]:
    t = msg.twist if hasattr(msg, 'twist') else msg
    return [t.linear.x, t.linear.y, t.linear.z, t.angular.x, t.angular.y, t.angular.z]


def _find(topics: Sequence[str], suffix: str) -> Optional[str]:
    matches = [t for t in topics if t == suffix or t.endswith('/' + suffix.lstrip('/'))]
    return matches[0] if matches else None


def load(bag: str) -> Dict[str, object]:
    """
    Read a recorded run into arrays; times in seconds from the bag's first message.

    Returns ``start_ns``, ``joints`` (t, names, positions, stamp), and for ``cmd_in``,
    ``cmd_out`` and ``max_safe`` a time array and an N x 6 array, ``max_safe_stamp`` (the
    governor's clock at each output), ``diagnostics`` (t, level, message) and
    ``safety_config`` (t, checksum, YAML).
    """
    messages = list(read_bag(bag))
    if not messages:
        raise ValueError(f'{bag} has no messages')
    start = messages[0].timestamp
    topics = sorted({m.topic for m in messages})
    names = {'cmd_in': _find(topics, 'cmd_in'), 'cmd_out': _find(topics, 'cmd_out'),
             'max_safe': _find(topics, 'max_safe_twist'),
             'joints': _find(topics, 'joint_states'), 'diagnostics': _find(topics, 'diagnostics'),
             'safety_config': _find(topics, 'safety_config')}
    if not names['cmd_out'] or not names['max_safe']:
        raise ValueError(f'{bag} lacks cmd_out or max_safe_twist (topics: {topics})')
    series: Dict[str, list] = {k: [] for k in names}
    for msg in messages:
        kind = next((k for k, v in names.items() if v == msg.topic), None)
        if kind is None:
            continue
        t = (msg.timestamp - start) * 1e-9
        obj = deserialize(msg)
        if kind == 'joints':
            series[kind].append((t, list(obj.name), np.asarray(obj.position, dtype=float),
                                 _stamp(obj.header.stamp, start)))
        elif kind == 'diagnostics':
            for status in obj.status:
                if status.name.startswith('rate_governor'):
                    series[kind].append((t, int(status.level), status.message))
        elif kind == 'safety_config':
            series[kind].append((t, _checksum_of(obj.data), obj.data))
        else:
            stamp = _stamp_ns(obj.header.stamp) if hasattr(obj, 'header') else -1
            series[kind].append((t, _twist(obj), stamp))
    out: Dict[str, object] = {'start_ns': start, 'topics': names,
                              'joints': series['joints'], 'diagnostics': series['diagnostics'],
                              'safety_config': series['safety_config']}
    for kind in ('cmd_in', 'cmd_out', 'max_safe'):
        rows = series[kind]
        out[kind + '_t'] = np.array([r[0] for r in rows])
        out[kind] = np.array([r[1] for r in rows]).reshape(-1, 6)
        out[kind + '_stamp_ns'] = np.array([r[2] for r in rows], dtype=np.int64)
    out['max_safe_stamp'] = (out['max_safe_stamp_ns'] - start) * 1e-9
    return out


def _checksum_of(text: str) -> str:
    """Return the checksum a ~/safety_config message states (its expected_safety_checksum)."""
    import yaml

    try:
        doc = yaml.safe_load(text) or {}
        section = next(iter(doc.values()))['ros__parameters']
        return str(section['expected_safety_checksum'])
    except (yaml.YAMLError, AttributeError, StopIteration, KeyError, TypeError):
        return '?'


def _stamp_ns(stamp) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def _stamp(stamp, start_ns: int) -> float:
    return (_stamp_ns(stamp) - start_ns) * 1e-9


def command_pairs(data: Dict[str, object]) -> List[Tuple[int, int]]:
    """
    Return (command index, output index) pairs.

    With TwistStamped commands the governor stamps each output with its command's stamp, so
    pairs are exact, whatever was lost. Unstamped, the k-th output answers the k-th command
    (valid only when nothing was lost and no timeout intervened).
    """
    cmd_stamps, out_stamps = data['cmd_in_stamp_ns'], data['cmd_out_stamp_ns']
    if len(cmd_stamps) and np.all(cmd_stamps > 0):
        where = {int(s): k for k, s in enumerate(out_stamps)}
        return [(i, where[int(s)]) for i, s in enumerate(cmd_stamps) if int(s) in where]
    n = min(len(cmd_stamps), len(out_stamps))
    return [(k, k) for k in range(n)]


def _norm3(a: np.ndarray) -> np.ndarray:
    return np.sqrt(np.sum(a * a, axis=1))


def analyse(data: Dict[str, object], joint_state_timeout: float = 0.5) -> Dict[str, object]:
    """
    Return the report of a loaded run.

    The governor publishes each ``cmd_out`` with its ``max_safe_twist``, in order, so the k-th
    of each belong together.

    :param data: from :func:`load`
    :param joint_state_timeout: a gap in joint states longer than this is a dropout [s]
    """
    out, safe = data['cmd_out'], data['max_safe']
    t_out = data['cmd_out_t']
    n = min(len(out), len(safe))
    out, safe, t_out = out[:n], safe[:n], t_out[:n]
    slack = 1.0 + ABOVE_TOLERANCE
    above = (_norm3(out[:, :3]) > slack * _norm3(safe[:, :3]) + 1e-12) | \
        (_norm3(out[:, 3:]) > slack * _norm3(safe[:, 3:]) + 1e-12)
    moving = np.any(out != 0.0, axis=1)
    at_limit = moving & (np.linalg.norm(out, axis=1) >=
                         (1.0 - ABOVE_TOLERANCE) * np.linalg.norm(safe, axis=1))
    spans = np.minimum(np.diff(np.append(t_out, t_out[-1] if n else 0.0)), MAX_SPAN)
    joints_t = np.array([j[0] for j in data['joints']])
    dropouts = []
    if joints_t.size > 1:
        gaps = np.diff(joints_t)
        for k in np.nonzero(gaps > joint_state_timeout)[0]:
            begin, end = joints_t[k], joints_t[k + 1]
            zero = next((t for t, o in zip(t_out, out) if t > begin and not np.any(o)), None)
            dropouts.append({'start_s': float(begin), 'gap_s': float(end - begin),
                             'to_zero_s': None if zero is None or zero > end
                             else float(zero - begin)})
    cmd = data['cmd_in']
    axes = {}
    for k, name in enumerate(AXIS_NAMES):
        finite = cmd[:, k][np.isfinite(cmd[:, k])] if len(cmd) else np.zeros(0)
        safe_k = np.abs(safe[:, k])
        axes[name] = {
            'unit': 'm/s' if k < 3 else 'rad/s',
            'commanded_max_abs': float(np.max(np.abs(finite))) if finite.size else 0.0,
            'commanded_mean_abs': float(np.mean(np.abs(finite))) if finite.size else 0.0,
            'governed_max_abs': float(np.max(np.abs(out[:, k]))) if n else 0.0,
            'governed_mean_abs': float(np.mean(np.abs(out[:, k]))) if n else 0.0,
            'safe_max_abs': float(np.max(safe_k)) if n else 0.0,
            'safe_min_abs_nonzero': float(np.min(safe_k[safe_k > 0])) if np.any(safe_k > 0)
            else 0.0,
            'time_moving_s': float(np.sum(spans[np.abs(out[:, k]) > 0])) if n else 0.0,
        }
    levels = {'OK': 0, 'WARN': 0, 'ERROR': 0, 'STALE': 0}
    for _, level, _ in data['diagnostics']:
        levels[{0: 'OK', 1: 'WARN', 2: 'ERROR'}.get(level, 'STALE')] += 1
    times = [t for key in ('cmd_in_t', 'cmd_out_t', 'max_safe_t') for t in data[key]]
    times += list(joints_t)
    stamped = bool(len(cmd) and np.all(data['cmd_in_stamp_ns'] > 0))
    answered = len(command_pairs(data)) if stamped else None
    return {
        'duration_s': float(max(times) - min(times)) if times else 0.0,
        'start_ns': int(data['start_ns']),
        'commands': int(len(cmd)),
        'non_finite_commands': int(np.sum(~np.all(np.isfinite(cmd), axis=1))) if len(cmd)
        else 0,
        'outputs': int(len(data['cmd_out'])),
        'commands_answered': answered,
        'commands_unanswered': None if answered is None else int(len(cmd) - answered),
        'limits': int(len(data['max_safe'])),
        'zero_outputs': int(np.sum(~moving)),
        'above_safe': int(np.sum(above)),
        'above_safe_tolerance': ABOVE_TOLERANCE,
        'time_limited_s': float(np.sum(spans[at_limit])),
        'joint_states': int(joints_t.size),
        'dropouts': dropouts,
        'dropout_to_zero_s': [d['to_zero_s'] for d in dropouts],
        'diagnostics_levels': levels,
        # the safety configurations in force, from when (the bag's ~/safety_config)
        'safety_config': [{'at_s': float(t), 'safety_checksum': checksum}
                          for t, checksum, _ in data.get('safety_config', [])],
        'axes': axes,
    }


def clearance(data: Dict[str, object], config_path: str) -> Optional[Dict[str, object]]:
    """
    Return the clearance from each keep-out zone over the recorded joint states.

    The tool origin's and the payload box's corners' smallest signed distance from each zone
    at each joint state that has every governed joint with finite positions. None when the
    parameter file declares no zone.

    :param data: from :func:`load`
    :param config_path: the governor's parameter file
    :returns: ``t`` [s], ``distances`` (states x zones) [m], ``names``, ``margin`` [m], and
        ``closest``: per zone name its smallest distance [m] and when [s]
    """
    cfg = build_config(load_yaml_parameters(config_path))
    if not cfg.zone_names:
        return None
    chain = FloatingChain(urdf_text(cfg), build_governor(cfg).arm)
    points = box_points(cfg)
    times, rows = [], []
    for t, names, positions, _ in data['joints']:
        where = {n: k for k, n in enumerate(names)}
        if any(n not in where for n in cfg.joint_names) or len(positions) != len(names):
            continue
        q = np.array([positions[where[n]] for n in cfg.joint_names])
        if not np.all(np.isfinite(q)):
            continue
        p, r = chain.tool_pose(q)
        times.append(t)
        rows.append(zone_distances(cfg, p + points @ r.T))
    distances = np.array(rows).reshape(-1, len(cfg.zone_names))
    times = np.array(times)
    closest = {}
    for k, name in enumerate(cfg.zone_names):
        if len(times):
            i = int(np.argmin(distances[:, k]))
            closest[name] = {'closest_m': float(distances[i, k]), 'at_s': float(times[i])}
    return {'t': times, 'distances': distances, 'names': list(cfg.zone_names),
            'margin': float(cfg.clearance_margin), 'closest': closest}


def plot(data: Dict[str, object], path: str, title: str = '',
         clear: Optional[Dict[str, object]] = None) -> None:
    """
    Write a PNG: per axis, the command, the governed output and the safe speed.

    :param clear: from :func:`clearance`: adds a panel of the clearance over time
    """
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    rows = 4 if clear else 3
    fig = plt.figure(figsize=(13, 3 * rows))
    grid = [[fig.add_subplot(rows, 2, 2 * r + c + 1) for c in range(2)] for r in range(3)]
    for row in grid:
        for ax in row:
            ax.sharex(grid[0][0])
    for k, name in enumerate(AXIS_NAMES):
        ax = grid[k % 3][k // 3]
        scale, unit = (1.0, 'm/s') if k < 3 else (180.0 / math.pi, 'deg/s')
        ax.fill_between(data['max_safe_t'], -scale * np.abs(data['max_safe'][:, k]),
                        scale * np.abs(data['max_safe'][:, k]), color='tab:green', alpha=0.2,
                        step='post', label='safe speed (|max_safe_twist|)')
        ax.step(data['cmd_out_t'], scale * data['cmd_out'][:, k], where='post', color='tab:blue',
                lw=1.2, label='governed')
        ax.set_ylabel(f'{name} [{unit}]')
        ax.grid(alpha=0.3)
        twin = ax.twinx()
        cmd = np.where(np.isfinite(data['cmd_in'][:, k]), data['cmd_in'][:, k], np.nan)
        twin.plot(data['cmd_in_t'], cmd, color='tab:orange', lw=0.8, alpha=0.8,
                  label='commanded (input)')
        twin.set_ylabel('input', color='tab:orange')
        # symmetric ranges, so that both zeros are on the same line
        top = scale * max(float(np.max(np.abs(data['max_safe'][:, k]), initial=0.0)),
                          float(np.max(np.abs(data['cmd_out'][:, k]), initial=0.0)))
        ax.set_ylim(-1.1 * top if top > 0 else -1.0, 1.1 * top if top > 0 else 1.0)
        reach = max(1.0, float(np.nanmax(np.abs(cmd), initial=0.0)))
        twin.set_ylim(-1.1 * reach, 1.1 * reach)
        if k == 0:
            lines = ax.get_legend_handles_labels()
            extra = twin.get_legend_handles_labels()
            ax.legend(lines[0] + extra[0], lines[1] + extra[1], loc='upper right', fontsize=8)
    for ax in grid[-1]:
        ax.set_xlabel('time [s]')
    if clear:
        ax = fig.add_subplot(rows, 1, rows)
        ax.sharex(grid[0][0])
        for k, name in enumerate(clear['names']):
            ax.plot(clear['t'], clear['distances'][:, k], lw=1.2, label=name)
        ax.axhline(clear['margin'], color='tab:red', ls='--', lw=1.0, label='clearance_margin')
        top = float(np.max(clear['distances'], initial=1.0))
        ax.set_ylim(min(0.0, float(np.min(clear['distances'], initial=0.0))),
                    min(top, 5.0 * max(clear['margin'], 0.2)))
        ax.set_ylabel('clearance [m]')
        ax.set_xlabel('time [s]')
        ax.grid(alpha=0.3)
        ax.legend(loc='upper right', fontsize=8)
    fig.suptitle(title or 'rate governor: command, governed output, safe speed')
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def format_report(report: Dict[str, object]) -> str:
    """Return the report as text."""
    lines = [f'duration {report["duration_s"]:.2f} s, {report["commands"]} commands, '
             f'{report["outputs"]} outputs ({report["zero_outputs"]} zero), '
             f'{report["joint_states"]} joint states',
             'commands without an output (by stamp): ' + (
                 'unknown (unstamped)' if report['commands_unanswered'] is None
                 else str(report['commands_unanswered'])),
             f'outputs above the safe speed (+{100 * ABOVE_TOLERANCE:g} %): '
             f'{report["above_safe"]}',
             f'time at the safe limit: {report["time_limited_s"]:.2f} s',
             'joint-state dropouts: ' + (', '.join(
                 f'at {d["start_s"]:.2f} s for {d["gap_s"]:.2f} s -> zero after '
                 + ('never' if d['to_zero_s'] is None else f'{d["to_zero_s"]:.3f} s')
                 for d in report['dropouts']) or 'none'),
             'diagnostics: ' + ', '.join(f'{k} {v}' for k, v in
                                         report['diagnostics_levels'].items()),
             'safety configuration: ' + (', '.join(
                 f'{c["safety_checksum"]} from {c["at_s"]:.2f} s'
                 for c in report['safety_config']) or 'not recorded') + (
                 f' (the params file\'s: {report["config_safety_checksum"]})'
                 if 'config_safety_checksum' in report else ''),
             *[f'closest approach to {name}: {c["closest_m"]:.4f} m at {c["at_s"]:.2f} s '
               f'(margin {report["clearance_margin_m"]:g} m)'
               for name, c in report.get('clearance', {}).items()],
             f'{"axis":<6}{"cmd max":>10}{"gov max":>10}{"gov mean":>10}{"safe min":>10}'
             f'{"safe max":>10}  unit']
    for name, row in report['axes'].items():
        lines.append(f'{name:<6}{row["commanded_max_abs"]:>10.4f}{row["governed_max_abs"]:>10.4f}'
                     f'{row["governed_mean_abs"]:>10.4f}{row["safe_min_abs_nonzero"]:>10.4f}'
                     f'{row["safe_max_abs"]:>10.4f}  {row["unit"]}')
    return '\n'.join(lines)


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Run ``rms_bag_report``."""
    parser = argparse.ArgumentParser(prog='rms_bag_report', description=__doc__.split('\n')[1])
    parser.add_argument('bag', help='recorded rosbag2 directory')
    parser.add_argument('--json', action='store_true', help='print the report as JSON')
    parser.add_argument('--plot', metavar='FILE.png', help='write a plot')
    parser.add_argument('--joint-state-timeout', type=float, default=0.5,
                        help='gaps longer than this are dropouts [s]')
    parser.add_argument('--config', metavar='FILE.yaml',
                        help="the governor's parameter file: with keep-out zones in it, the "
                             'clearance over time is reported and plotted')
    args = parser.parse_args(argv)
    try:
        data = load(args.bag)
        clear = clearance(data, args.config) if args.config else None
        checksum = files_checksum([args.config]) if args.config else None
    except (ValueError, FileNotFoundError, ParameterError) as err:
        print(f'rms_bag_report: {err}', file=sys.stderr)
        return 2
    report = analyse(data, args.joint_state_timeout)
    if checksum:
        report['config_safety_checksum'] = checksum
    if clear:
        report['clearance_margin_m'] = clear['margin']
        report['clearance'] = clear['closest']
    if args.plot:
        plot(data, args.plot, title=f'rate governor replay: {args.bag}', clear=clear)
    print(json.dumps(report, indent=1) if args.json else format_report(report))
    return 0


if __name__ == '__main__':
    sys.exit(main())
