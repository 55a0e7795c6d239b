"""
``rms_rate_limit``: the safe-speed table of one configuration, and the paper reproduction.

For a unit command along each command-frame axis it prints the estimator's maximum safe speed
(the paper's V_max and omega_max) and the governed limit after the joint-rate and absolute caps.
With ``--plot FILE.png`` it also draws the estimator's safe speed over every direction of pure
translation and of pure rotation at the pose (:func:`safe_speed_map`, :func:`plot_safe_speed`).

Layer: tools (command-line programs over the other layers).
"""

import argparse
import json
import math
import os
import sys
from typing import Dict, List, Optional, Sequence

import numpy as np

from ..core.governor import build_governor, Governor
from ..core.model import ModelError
from ..core.paper_tables import PAPER_CONFIGS, PAPER_NEW, PAYLOADS
from ..core.params import build_config, ESTIMATORS, FT, load_yaml_files, ParameterError, \
    without_zones
from ..core.resources import data_path
from ..core.safety import files_checksum

AXES = ('x', 'y', 'z')
ROT_LABELS = ('roll', 'pitch', 'yaw')
# the panels of --plot: (key, twist slice, unit, factor from m/s or rad/s to the unit)
PANELS = (('translation', slice(0, 3), 'm/s', 1.0),
          ('rotation', slice(3, 6), 'deg/s', 180.0 / math.pi))


def axis_table(governor: Governor, q: Sequence[float]) -> Dict[str, object]:
    """
    Return the safe speeds for unit commands along the six command-frame axes at ``q``.

    :param governor: a governor with its configuration
    :param q: joint positions [rad], ``joint_names`` order
    """
    q = np.asarray(q, dtype=float)
    state = governor.arm.state(q)
    jinv = governor.rate_inverse(state)
    out: Dict[str, object] = {'estimator': governor.config.estimator,
                              'joints_rad': q.tolist(), 'translation_m_s': {},
                              'rotation_rad_s': {}, 'governed_translation_m_s': {},
                              'governed_rotation_rad_s': {}, 'binding': {}}
    for k in range(6):
        direction = np.zeros(6)
        direction[k] = 1.0
        allowed = governor.allowed(state, jinv, direction)
        est = allowed.estimate
        key = AXES[k % 3]
        if k < 3:
            out['translation_m_s'][key] = float(est.v_max) if allowed.reason == '' else 0.0
            out['governed_translation_m_s'][key] = allowed.scale
        else:
            out['rotation_rad_s'][key] = float(est.w_max) if allowed.reason == '' else 0.0
            out['governed_rotation_rad_s'][key] = allowed.scale
        out['binding'][('' if k < 3 else 'r') + key] = allowed.binding
    return out


def sphere_grid(resolution: float):
    """
    Return the azimuths and elevations [deg] of an equirectangular grid of directions.

    Azimuth from -180 to 180 (both ends, the same meridian), 0 along +x, 90 along +y;
    elevation from -90 (-z) to 90 (+z). The steps are the nearest to ``resolution`` that divide
    360 and 180.

    :param resolution: the grid's step [deg], in (0, 90]
    """
    n_az = max(4, int(round(360.0 / resolution)))
    n_el = max(2, int(round(180.0 / resolution)))
    return np.linspace(-180.0, 180.0, n_az + 1), np.linspace(-90.0, 90.0, n_el + 1)


def unit_direction(azimuth: float, elevation: float) -> np.ndarray:
    """Return the unit vector at an azimuth and elevation [deg] (the axes' exactly)."""
    az, el = math.radians(azimuth), math.radians(elevation)
    u = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
    u[np.abs(u) < 1e-15] = 0.0
    return u / np.linalg.norm(u)


def safe_speed_map(governor: Governor, q: Sequence[float],
                   resolution: float = 5.0) -> Dict[str, object]:
    """
    Return the estimator's safe speed over a grid of directions at ``q``.

    For each direction ``u`` of :func:`sphere_grid` in the command frame, the pure translation
    ``[u; 0]`` and the pure rotation ``[0; u]``: ``Governor.allowed``'s
    ``estimate.scale_limit`` (brake delay and speed margin included, before the absolute caps
    and joint-rate limits), 0 where the governor vouches for no speed. Each distinct direction
    is evaluated once (a pole once, the meridian at 180 deg as at -180 deg).

    :param governor: a governor with its configuration
    :param q: joint positions [rad], ``joint_names`` order
    :param resolution: the grid's step [deg]
    :returns: ``azimuth_deg``, ``elevation_deg``, ``weights`` (the solid angle of each
        distinct direction's cell, 0 at the repeated ones, summing to 4 pi [sr]) and, per
        panel, ``translation`` [m/s] and ``rotation`` [deg/s]: arrays elevation x azimuth
    """
    state = governor.arm.state(np.asarray(q, dtype=float))
    jinv = governor.rate_inverse(state)
    azimuth, elevation = sphere_grid(resolution)
    d_az = math.radians(azimuth[1] - azimuth[0])
    d_el = math.radians(elevation[1] - elevation[0])
    shape = (len(elevation), len(azimuth))
    out: Dict[str, object] = {'azimuth_deg': azimuth, 'elevation_deg': elevation,
                              'weights': np.zeros(shape)}
    for key, part, _, factor in PANELS:
        values = np.zeros(shape)
        for i, el in enumerate(elevation):
            pole = abs(el) == 90.0
            for j, az in enumerate(azimuth[:1] if pole else azimuth[:-1]):
                direction = np.zeros(6)
                direction[part] = unit_direction(az, el)
                allowed = governor.allowed(state, jinv, direction)
                values[i, j] = factor * allowed.estimate.scale_limit if allowed.reason == '' \
                    else 0.0
            # the same direction: the pole's row, the meridian at +180 deg
            values[i, 1 if pole else -1:] = values[i, 0]
        out[key] = values
    weights = out['weights']
    for i, el in enumerate(np.radians(elevation)):
        top, bottom = min(el + d_el / 2, math.pi / 2), max(el - d_el / 2, -math.pi / 2)
        if abs(elevation[i]) == 90.0:
            weights[i, 0] = 2.0 * math.pi * (math.sin(top) - math.sin(bottom))
        else:
            weights[i, :-1] = d_az * (math.sin(top) - math.sin(bottom))
    return out


def weighted_median(values: np.ndarray, weights: np.ndarray) -> float:
    """Return the smallest value whose cumulative weight reaches half the total."""
    order = np.argsort(values, kind='stable')
    cumulative = np.cumsum(weights[order])
    return float(values[order][np.searchsorted(cumulative, 0.5 * cumulative[-1])])


def map_summary(speed_map: Dict[str, object], governor: Governor) -> Dict[str, object]:
    """
    Return the figures of a :func:`safe_speed_map`, per panel in its unit.

    ``min`` and ``max`` over the directions sampled; ``median`` and the shares by solid angle
    (each direction weighted by its grid cell's, so that the poles' many samples count as the
    little sphere they cover): ``above_old_limit`` is the share of the sphere of directions
    where the estimator allows more than the old constant limit (``nominal_*_speed``),
    ``above_cap`` more than the absolute cap (``max_*_speed``), ``no_speed`` none at all.
    """
    cfg = governor.config
    weights = speed_map['weights']
    mask = weights > 0.0
    total = float(np.sum(weights[mask]))
    limits = {'translation': (cfg.nominal_linear_speed, cfg.max_linear_speed),
              'rotation': (cfg.nominal_angular_speed, cfg.max_angular_speed)}
    out: Dict[str, object] = {'resolution_deg': [float(speed_map['azimuth_deg'][1] -
                                                       speed_map['azimuth_deg'][0]),
                                                 float(speed_map['elevation_deg'][1] -
                                                       speed_map['elevation_deg'][0])],
                              'directions': int(np.sum(mask)),
                              'frame': cfg.command_frame}
    for key, _, unit, factor in PANELS:
        values = speed_map[key][mask]
        w = weights[mask]
        old, cap = (factor * x for x in limits[key])
        out[key] = {'unit': unit, 'min': float(np.min(values)),
                    'median': weighted_median(values, w), 'max': float(np.max(values)),
                    'old_limit': old, 'cap': cap,
                    'above_old_limit': float(np.sum(w[values > old]) / total),
                    'above_cap': float(np.sum(w[values > cap]) / total),
                    'no_speed': float(np.sum(w[values <= 0.0]) / total)}
    return out


def format_summary(summary: Dict[str, object], path: str) -> str:
    """Return the human-readable figures of :func:`map_summary`."""
    step_az, step_el = summary['resolution_deg']
    lines = [f'safe speed over every direction ({summary["frame"]}; {step_az:g} x {step_el:g} '
             f'deg grid, {summary["directions"]} directions; median and shares by solid '
             f'angle): {path}']
    for key, _, unit, _ in PANELS:
        p = summary[key]
        lines.append(f'{key:<12} [{unit}] min {p["min"]:.5g}  median {p["median"]:.5g}  '
                     f'max {p["max"]:.5g};  above the old limit {p["old_limit"]:.4g}: '
                     f'{100 * p["above_old_limit"]:.1f} %;  above the cap {p["cap"]:.4g}: '
                     f'{100 * p["above_cap"]:.1f} %;  no speed: {100 * p["no_speed"]:.1f} %')
    return '\n'.join(lines)


def plot_safe_speed(speed_map: Dict[str, object], summary: Dict[str, object], path: str,
                    title: str) -> None:
    """
    Write a PNG of a :func:`safe_speed_map`: one sphere map per panel, with the old limits.

    Azimuth against elevation in the command frame; the colour is the estimator's safe speed
    from 0, the old constant limit drawn as a white line on the map and the colour bar, the
    absolute cap as a dashed red one where the estimator goes above it.
    """
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    azimuth, elevation = speed_map['azimuth_deg'], speed_map['elevation_deg']
    frame = summary['frame']
    fig, axes = plt.subplots(2, 1, figsize=(10, 10.5))
    for ax, (key, _, unit, _) in zip(axes, PANELS):
        values, p = speed_map[key], summary[key]
        top = max(p['max'], p['old_limit']) * 1.02
        mesh = ax.pcolormesh(azimuth, elevation, values, shading='nearest', cmap='viridis',
                             vmin=0.0, vmax=top)
        bar = fig.colorbar(mesh, ax=ax, pad=0.02)
        marks = [(p['old_limit'], 'white', '-')]
        if p['cap'] < top:
            marks.append((p['cap'], 'tab:red', '--'))
        bar.set_label(f'{key} speed [{unit}]; white: old limit' +
                      (', dashed red: cap' if len(marks) > 1 else ''))
        for level, colour, style in marks:
            bar.ax.axhline(level, color=colour, ls=style, lw=2)
            if p['min'] < level < p['max']:
                ax.contour(azimuth, elevation, values, levels=[level], colors=colour,
                           linestyles=style, linewidths=1.5)
        ax.set_xlim(-180.0, 180.0)
        ax.set_ylim(-90.0, 90.0)
        ax.set_xticks([-180, -135, -90, -45, 0, 45, 90, 135, 180],
                      ['-x\n-180', '-135', '-y\n-90', '-45', '+x\n0', '45', '+y\n90', '135',
                       '-x\n180'])
        ax.set_yticks([-90, -60, -30, 0, 30, 60, 90],
                      ['-z -90', '-60', '-30', '0', '30', '60', '+z 90'])
        ax.set_aspect('equal')
        what = 'direction of the translation [v; 0]' if key == 'translation' else \
            'axis of the rotation [0; w]'
        ax.set_xlabel(f'azimuth of the {what} in {frame} [deg]')
        ax.set_ylabel(f'elevation in {frame} [deg]')
        cap = f'cap {p["cap"]:.4g} {unit}' + (f' (dashed red: {100 * p["above_cap"]:.1f} % '
                                              'above)' if p['cap'] < top else ', never reached')
        ax.set_title(f'{key}: min {p["min"]:.4g}, median {p["median"]:.4g}, max '
                     f'{p["max"]:.4g} {unit}\nold limit {p["old_limit"]:.4g} {unit} (white): '
                     f'{100 * p["above_old_limit"]:.1f} % of directions above; {cap}',
                     fontsize=9)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def plot_title(config_path, governor: Governor, q: Sequence[float]) -> str:
    """Return the title of the picture: the arm's file, the pose, the payload, the estimator."""
    arm = ' + '.join(os.path.basename(p) for p in config_paths(config_path)) + (
        '' if config_path else ' (default)')
    cfg = governor.config
    pose = ', '.join(f'{math.degrees(x):g}' for x in q)
    return (f'{arm}: the safe speed over every direction ({cfg.estimator} estimator, before '
            f'the caps)\njoints [deg] ({pose}); payload {cfg.payload_mass:,.0f} kg')


def plot_path_problem(path: str) -> str:
    """Say why a picture cannot be written to ``path`` ('' when it looks like it can)."""
    from matplotlib.backend_bases import FigureCanvasBase

    folder = os.path.dirname(os.path.abspath(path))
    ext = os.path.splitext(path)[1][1:].lower()
    if ext and ext not in FigureCanvasBase.get_supported_filetypes():
        return f'cannot write --plot {path}: unknown picture format {ext!r}'
    if not os.path.isdir(folder):
        return f'cannot write --plot {path}: no directory {folder}'
    if os.path.isdir(path):
        return f'cannot write --plot {path}: it is a directory'
    if not os.access(folder if not os.path.exists(path) else path, os.W_OK):
        return f'cannot write --plot {path}: permission denied'
    return ''


def config_paths(config_path) -> List[str]:
    """
    Return the parameter files to read, in order.

    :param config_path: a file, a list of files (as ROS takes several ``--params-file``), or
        None: the bundled 32K SRMS file
    """
    paths = [config_path] if isinstance(config_path, str) else list(config_path or [])
    return paths or [data_path('config', 'srms_32k.yaml')]


def load_governor(config_path, estimator: Optional[str] = None) -> Governor:
    """
    Return a governor for parameter files (default: the bundled 32K SRMS file).

    :param config_path: a file, or a list of files whose later ones override the earlier ones
        (as ROS takes several ``--params-file``), or None
    :param estimator: the estimator to use instead of the file's
    """
    values = load_yaml_files(config_paths(config_path))
    if estimator:
        values['estimator'] = estimator
    if values.get('estimator') == 'paper':
        # the paper's estimator predicts no path: the file's keep-out zones cannot apply
        values = without_zones(values)
    return build_governor(build_config(values))


def format_table(table: Dict[str, object]) -> str:
    """Return the human-readable table."""
    lines = [f'estimator: {table["estimator"]}']
    if 'safety_checksum' in table:
        lines.append(f'safety checksum: {table["safety_checksum"]} (the params files)')
    lines += ['joints [deg]: ' + ', '.join(f'{math.degrees(x):.3f}' for x in table['joints_rad']),
              f'{"axis":<10}{"V_max m/s":>12}{"ft/s":>9}{"governed m/s":>15}{"ft/s":>9}  bound']
    for key in AXES:
        v = table['translation_m_s'][key]
        g = table['governed_translation_m_s'][key]
        lines.append(f'{key:<10}{v:>12.5f}{v / FT:>9.4f}{g:>15.5f}{g / FT:>9.4f}  '
                     f'{table["binding"][key]}')
    lines.append(f'{"axis":<10}{"w_max rad/s":>12}{"deg/s":>9}{"governed rad/s":>15}'
                 f'{"deg/s":>9}  bound')
    for key, label in zip(AXES, ROT_LABELS):
        w = table['rotation_rad_s'][key]
        g = table['governed_rotation_rad_s'][key]
        lines.append(f'{label:<10}{w:>12.6f}{math.degrees(w):>9.4f}{g:>15.6f}'
                     f'{math.degrees(g):>9.4f}  {table["binding"]["r" + key]}')
    return '\n'.join(lines)


def paper_rows(estimator: Optional[str] = None) -> List[Dict[str, object]]:
    """Return the reproduction of the paper's 36 new rate limits with the bundled model."""
    rows = []
    for payload in PAYLOADS:
        governor = load_governor(data_path('config', f'srms_{payload}.yaml'), estimator)
        for config, degrees in PAPER_CONFIGS.items():
            table = axis_table(governor, np.radians(degrees))
            ours = [table['translation_m_s'][a] / FT for a in AXES] + \
                   [math.degrees(table['rotation_rad_s'][a]) for a in AXES]
            governed = [table['governed_translation_m_s'][a] / FT for a in AXES] + \
                       [math.degrees(table['governed_rotation_rad_s'][a]) for a in AXES]
            rows.append({'payload': payload, 'config': config,
                         'paper': list(PAPER_NEW[(config, payload)]), 'ours': ours,
                         'governed': governed, 'estimator': governor.config.estimator})
    return rows


def format_paper(rows: List[Dict[str, object]]) -> str:
    """Return the paper comparison as a Markdown table."""
    head = ('| payload | config | X ft/s | Y ft/s | Z ft/s | roll deg/s | pitch deg/s | '
            'yaw deg/s |')
    lines = [head, '|---|---|---|---|---|---|---|---|']
    for row in rows:
        cells = []
        for k, (ours, paper) in enumerate(zip(row['ours'], row['paper'])):
            cells.append(f'{ours:.3f} / {paper:.3f} ({100.0 * (ours / paper - 1.0):+.1f} %)')
        lines.append(f'| {row["payload"].upper()} | {row["config"]} | ' + ' | '.join(cells) +
                     ' |')
    return '\n'.join(lines)


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Run ``rms_rate_limit``."""
    parser = argparse.ArgumentParser(
        prog='rms_rate_limit',
        description='Maximum safe speeds along each command-frame axis at one configuration.')
    parser.add_argument('--config', action='append',
                        help='parameter YAML (rate_governor: ros__parameters:); default: the '
                        'bundled SRMS 32K file. Repeat it to override one file by the next '
                        '(e.g. the brakes of rms_brake_fit)')
    parser.add_argument('--joints', nargs='+', type=float, metavar='Q',
                        help='joint positions in joint_names order [rad, or deg with --degrees]')
    parser.add_argument('--degrees', action='store_true', help='--joints are in degrees')
    parser.add_argument('--json', action='store_true', help='print one JSON object')
    parser.add_argument('--paper', action='store_true',
                        help="compare with the paper's 36 new rate limits (bundled configs)")
    parser.add_argument('--estimator', choices=ESTIMATORS,
                        help="the estimator (default: the parameter file's)")
    parser.add_argument('--plot', metavar='FILE.png',
                        help="also draw the estimator's safe speed over every direction of "
                        'translation and rotation at the pose, with the old constant limits, '
                        'and print its figures')
    parser.add_argument('--plot-resolution', type=float, default=5.0, metavar='DEG',
                        help='the step of the --plot grid of directions [deg] (default 5: '
                        '2 x 2522 directions, ~1.5 ms each with braked_stop)')
    args = parser.parse_args(argv)
    if args.plot is not None:
        if args.paper:
            parser.error('--plot draws one pose: give --joints, not --paper')
        if not 0.0 < args.plot_resolution <= 90.0:
            parser.error('--plot-resolution must be in (0, 90] deg')
        problem = plot_path_problem(args.plot)
        if problem:
            print(f'rms_rate_limit: {problem}', file=sys.stderr)
            return 2
    try:
        if args.paper:
            rows = paper_rows(args.estimator)
            print(json.dumps(rows, indent=1) if args.json else
                  'ours / paper (difference); rotation columns: see docs/simulator.md\n' +
                  format_paper(rows))
            return 0
        if not args.joints:
            parser.error('--joints is required (or --paper)')
        governor = load_governor(args.config, args.estimator)
        q = np.radians(args.joints) if args.degrees else np.asarray(args.joints)
        if len(q) != governor.arm.n:
            parser.error(f'--joints has {len(q)} values but the arm has {governor.arm.n} '
                         f'joints {list(governor.arm.joint_names)}')
        table = axis_table(governor, q)
        # of the files as given (before --estimator)
        table['safety_checksum'] = files_checksum(config_paths(args.config))
        if args.plot is not None:
            speed_map = safe_speed_map(governor, q, args.plot_resolution)
            summary = map_summary(speed_map, governor)
    except (ParameterError, ModelError) as err:
        print(f'rms_rate_limit: {err}', file=sys.stderr)
        return 2
    if args.plot is not None:
        try:
            plot_safe_speed(speed_map, summary, args.plot, plot_title(args.config, governor, q))
        except (OSError, ValueError) as err:
            print(f'rms_rate_limit: cannot write --plot {args.plot}: {err}', file=sys.stderr)
            return 2
        table['plot'] = dict(summary, file=args.plot)
    if args.json:
        print(json.dumps(table))
    else:
        print(format_table(table))
        if args.plot is not None:
            print(format_summary(summary, args.plot))
    return 0


if __name__ == '__main__':
    sys.exit(main())
