"""
How often rms_brake_fit's written tolerance holds the true torques, and what its brakes do.

1. The six bundled stops are simulated once; each seed measures them again with the generator's
   noise model (``rms_rate_governor.tools.brake_tests.measure``) and fits them as
   ``rms_brake_fit`` does, for the bundled noise with rates, twice that noise with rates, and
   the bundled noise with positions only. The same for the six stops of the independent model
   (``test/independent_brakes.py``: its own dynamics, integrator, brakes and sensors), with
   rates and with positions only. Each row counts the truths inside the written tolerance
   (``brake_torques * (1 +- brake_torque_tolerance)``, as ``rms_brake_fit`` writes them), and
   inside the tolerance the noise-only intervals gave before the model error was counted
   (``noise``), and the ratio of the two tolerances.
2. The loop: the estimator's speed along each command axis at the paper's configuration 1 with
   the config's brakes and with the brakes fitted from the bundled bags (``rms_brake_fit``'s
   params file over the config), each braked in the simulator with the true brakes.

Prints two tables and one JSON object.
Usage: ``.venv/bin/python bench/brake_fit_coverage.py [--seeds 30]`` (about 10 minutes here).
Never run by the tests: it measures, it does not assert.
"""

import argparse
import importlib
import json
import os
import sys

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

# the independent model lives with the tests
sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), '..', 'test'))
independent_brakes = importlib.import_module('independent_brakes')

AXES = ('x', 'y', 'z', 'roll', 'pitch', 'yaw')
CONFIG_1 = (-90.0, 90.0, -71.0, 0.0, 0.0, 0.0)

VARIANTS = (('bundled noise, rates', 1.0, True), ('twice the noise, rates', 2.0, True),
            ('bundled noise, positions only', 1.0, False))
INDEPENDENT = (('independent model, rates', True), ('independent model, positions only', False))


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
    declared = np.asarray(cfg.brake_tolerance, dtype=float)

    def bundled_records(seed, scale, velocities):
        noise = brake_tests.Noise().scaled(scale)
        for number, (time, position, rate) in enumerate(motions):
            rng = np.random.default_rng([seed, number])
            stamp, _, q, qdot = brake_tests.measure(time, position, rate, noise, rng)
            yield stamp, q, qdot if velocities else None, number

    arm, independent = independent_brakes.motions()

    def independent_records(seed, velocities):
        for number, motion in enumerate(independent):
            rng = np.random.default_rng([seed, number])
            stamp, _, q, qdot = independent_brakes.measure(motion, rng, velocities)
            yield stamp, q, qdot, number

    runs = [(label, truth, lambda seed, s=scale, v=velocities: bundled_records(seed, s, v))
            for label, scale, velocities in VARIANTS]
    runs += [(label, arm.torques, lambda seed, v=velocities: independent_records(seed, v))
             for label, velocities in INDEPENDENT]
    rows = []
    for label, true_torques, records in runs:
        errors, widths, ratios = [], [], []
        inside = jointly = inside_noise = jointly_noise = 0
        for seed in range(args.first_seed, args.first_seed + args.seeds):
            stops = []
            for stamp, q, qdot, number in records(seed):
                order = np.argsort(stamp)
                record = JointRecord(stamp[order] - stamp[order][0], q[order],
                                     None if qdot is None else qdot[order], f'stop_{number}')
                stops.extend(find_stops(record, settings))
            held, held_noise = [], []
            for fit, true, own in zip(fitter.fit(stops, settings), true_torques, declared):
                # what rms_brake_fit writes (the config declares no mass-property tolerance)
                written, tol = brake_fit.written_values(fit, 0.0, own)
                old = max(brake_fit.tolerance(written, fit.noise_low, fit.noise_high), own)
                errors.append(fit.torque / true - 1.0)
                widths.append(tol)
                ratios.append(tol / old)
                held.append(abs(true / written - 1.0) <= tol)
                held_noise.append(abs(true / written - 1.0) <= old)
            inside += sum(held)
            inside_noise += sum(held_noise)
            # the governor needs the whole box: a seed counts when all six hold together
            jointly += all(held)
            jointly_noise += all(held_noise)
        errors, widths, ratios = np.abs(errors), np.asarray(widths), np.asarray(ratios)
        rows.append({'variant': label, 'seeds': args.seeds, 'intervals': errors.size,
                     'inside': int(inside), 'all_inside': int(jointly),
                     'inside_noise_only': int(inside_noise),
                     'all_inside_noise_only': int(jointly_noise),
                     'largest_error': float(errors.max()),
                     'median_error': float(np.median(errors)),
                     'median_tolerance': float(np.median(widths)),
                     'largest_tolerance': float(widths.max()),
                     'median_ratio': float(np.median(ratios)),
                     'largest_ratio': float(ratios.max())})
    print(f'{"variant (written tolerance)":<36}{"inside":>10}{"all six":>9}{"noise: all":>11}'
          f'{"max err %":>10}{"med err %":>10}{"med tol %":>10}{"max tol %":>10}'
          f'{"med x":>7}{"max x":>7}')
    for r in rows:
        print(f'{r["variant"]:<36}{r["inside"]:>5}/{r["intervals"]:<4}'
              f'{r["all_inside"]:>5}/{r["seeds"]:<3}{r["all_inside_noise_only"]:>7}/'
              f'{r["seeds"]:<3}'
              f'{100 * r["largest_error"]:>10.3f}{100 * r["median_error"]:>10.3f}'
              f'{100 * r["median_tolerance"]:>10.3f}{100 * r["largest_tolerance"]:>10.3f}'
              f'{r["median_ratio"]:>7.2f}{r["largest_ratio"]:>7.2f}')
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
