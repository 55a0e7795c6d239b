"""
How often rms_brake_fit's intervals hold the true torques, and what its brakes do to the limits.

1. The six bundled stops are simulated once; each seed measures them again with the generator's
   noise model (``rms_rate_governor.tools.brake_tests.measure``) and fits them as
   ``rms_brake_fit`` does, for the bundled noise with rates, twice that noise with rates, and
   the bundled noise with positions only.
2. The loop: the estimator's speed along each command axis at the paper's configuration 1 with
   the config's brakes and with the brakes fitted from the bundled bags (``rms_brake_fit``'s
   params file over the config), each braked in the simulator with the true brakes.

Prints two tables and one JSON object.
Usage: ``.venv/bin/python bench/brake_fit_coverage.py [--seeds 30]`` (about 2 minutes here).
Never run by the tests: it measures, it does not assert.
"""

import argparse
import json

import numpy as np

from rms_rate_governor.core.brake_fit import BrakeFit, find_stops, FitSettings, JointRecord
from rms_rate_governor.core.braked_stop import FloatingChain
from rms_rate_governor.core.governor import urdf_text
from rms_rate_governor.core.model import ArmModel
from rms_rate_governor.core.params import build_config, load_yaml_parameters
from rms_rate_governor.core.resources import data_path
from rms_rate_governor.sim.brake_sim import BrakeSim, SimOptions
from rms_rate_governor.sim.campaign import run_case
from rms_rate_governor.tools import brake_fit, brake_tests

AXES = ('x', 'y', 'z', 'roll', 'pitch', 'yaw')
CONFIG_1 = (-90.0, 90.0, -71.0, 0.0, 0.0, 0.0)

VARIANTS = (('bundled noise, rates', 1.0, True), ('twice the noise, rates', 2.0, True),
            ('bundled noise, positions only', 1.0, False))


def main() -> None:
    """Run the campaign."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    parser.add_argument('--seeds', type=int, default=30)
    parser.add_argument('--first-seed', type=int, default=100)
    args = parser.parse_args()
    config_path = data_path('config', 'srms_32k.yaml')
    true_cfg = build_config(brake_tests.truth_values(config_path))
    urdf = urdf_text(true_cfg)
    sim = BrakeSim(true_cfg, urdf, SimOptions(record_period=brake_tests.PERIOD,
                                              stop_hold=brake_tests.REST))
    motions = [brake_tests.true_motion(sim, plan) for plan in brake_tests.STOPS]
    cfg = build_config(load_yaml_parameters(config_path))
    chain = FloatingChain(urdf, ArmModel(urdf, cfg.joint_names, cfg.base_frame,
                                         cfg.tool_frame, cfg.command_frame))
    fitter = BrakeFit(chain, chain.bodies(cfg.base, cfg.payload))
    truth = np.asarray(true_cfg.brake_torques)
    settings = FitSettings()
    rows = []
    for label, scale, velocities in VARIANTS:
        noise = brake_tests.Noise().scaled(scale)
        errors, widths, inside, jointly = [], [], 0, 0
        for seed in range(args.first_seed, args.first_seed + args.seeds):
            stops = []
            for number, (time, position, rate) in enumerate(motions):
                rng = np.random.default_rng([seed, number])
                stamp, _, q, qdot = brake_tests.measure(time, position, rate, noise, rng)
                order = np.argsort(stamp)
                record = JointRecord(stamp[order] - stamp[order][0], q[order],
                                     qdot[order] if velocities else None, f'stop_{number}')
                stops.extend(find_stops(record, settings))
            held = []
            for fit, true in zip(fitter.fit(stops, settings), truth):
                errors.append(fit.torque / true - 1.0)
                widths.append((fit.high - fit.low) / 2.0 / fit.torque)
                held.append(fit.low <= true <= fit.high)
            inside += sum(held)
            # the governor needs the whole box: a seed counts when all six hold together
            jointly += all(held)
        errors, widths = np.abs(errors), np.asarray(widths)
        rows.append({'variant': label, 'seeds': args.seeds, 'intervals': errors.size,
                     'inside': int(inside), 'all_inside': int(jointly),
                     'largest_error': float(errors.max()),
                     'median_error': float(np.median(errors)),
                     'median_half_width': float(np.median(widths)),
                     'largest_half_width': float(widths.max())})
    print(f'{"variant":<32}{"inside":>10}{"all six":>9}{"max err %":>11}{"med err %":>11}'
          f'{"med +-%":>9}{"max +-%":>9}')
    for r in rows:
        print(f'{r["variant"]:<32}{r["inside"]:>5}/{r["intervals"]:<4}'
              f'{r["all_inside"]:>5}/{r["seeds"]:<3}'
              f'{100 * r["largest_error"]:>11.2f}{100 * r["median_error"]:>11.2f}'
              f'{100 * r["median_half_width"]:>9.2f}{100 * r["largest_half_width"]:>9.2f}')
    loop = limits_loop(config_path, settings)
    print(f'{"axis":<7}{"config brakes":>15}{"travel/limit":>14}{"fitted brakes":>15}'
          f'{"travel/limit":>14}   (speeds [m/s or rad/s]; true brakes in the simulator)')
    for r in loop:
        print(f'{r["axis"]:<7}{r["config"]["allowed"]:>15.5f}{r["config"]["ratio"]:>14.4f}'
              f'{r["fitted"]["allowed"]:>15.5f}{r["fitted"]["ratio"]:>14.4f}')
    print(json.dumps({'confidence': settings.confidence, 'rows': rows, 'loop': loop}))


def limits_loop(config_path: str, settings: FitSettings):
    """Return, per axis, the speed and true-brake travel ratio with the config's and the fit's."""
    bags = data_path('bags', 'srms_brake_tests')
    report = brake_fit.run_fit([bags], config_path, settings)
    nominal = load_yaml_parameters(config_path)
    fitted = dict(nominal, brake_torques=report['brake_torques'],
                  brake_torque_tolerance=report['brake_torque_tolerance'])
    true = brake_tests.truth_values(config_path)
    out = []
    for k, axis in enumerate(AXES):
        direction = np.zeros(6)
        direction[k] = 1.0
        row = {'axis': axis}
        for label, values in (('config', nominal), ('fitted', fitted)):
            run = run_case({'values': values, 'sim_values': true,
                            'q': np.radians(CONFIG_1).tolist(), 'direction': direction.tolist(),
                            'axis': axis, 'config': 1, 'options': {}, 'true_max': False})
            row[label] = {'allowed': run['allowed'], 'ratio': run['ratio'],
                          'within': run['within']}
        out.append(row)
    return out


if __name__ == '__main__':
    main()
