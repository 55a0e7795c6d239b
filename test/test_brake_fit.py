"""rms_brake_fit: brake torques from the bundled brake-test bags, and its bad-input errors."""

import json
import os
import shutil
import subprocess
import sys

from helpers import CONFIG_32K, venv_executable
import numpy as np
import pytest
from rms_rate_governor.bags.generate import twist_stamped
from rms_rate_governor.bags.rosbag import BagWriter, deserialize, read_bag
from rms_rate_governor.core.brake_fit import BrakeFit, find_stops, JointRecord, \
    rates_from_positions, simulate_rates, t_quantile
from rms_rate_governor.core.params import build_config, load_yaml_parameters
from rms_rate_governor.tools import brake_fit as cli
from rms_rate_governor.tools import brake_tests
import yaml

BAGS = os.path.join(os.path.dirname(os.path.abspath(__file__)), 'bags', 'srms_brake_tests')
with open(os.path.join(BAGS, 'truth.yaml'), encoding='utf-8') as _stream:
    TRUTH = yaml.safe_load(_stream)
TRUE = np.array(TRUTH['brake_torques'])
NOMINAL = np.array(build_config(load_yaml_parameters(CONFIG_32K)).brake_torques)
SETTINGS = cli.FitSettings()


def _torques(report):
    return np.array([j['torque'] for j in report['joints']]), \
        np.array([[j['low'], j['high']] for j in report['joints']])


@pytest.fixture(scope='module')
def bundled():
    return cli.run_fit([BAGS], None, SETTINGS)


@pytest.fixture(scope='module')
def regenerated(tmp_path_factory):
    out = tmp_path_factory.mktemp('brake_tests')
    brake_tests.make_brake_tests(str(out), seed=1)
    return out


def test_the_truth_is_not_the_config():
    # the simulated brakes are worn or new by 9 to 13 %: returning the config cannot pass
    assert np.all(np.abs(TRUE / NOMINAL - 1.0) >= 0.05)


def test_bundled_bags_are_what_the_generator_makes(regenerated):
    for plan in brake_tests.STOPS:
        shipped = list(read_bag(os.path.join(BAGS, plan.name)))
        fresh = list(read_bag(str(regenerated / plan.name)))
        assert len(shipped) == len(fresh) > 100
        for a, b in zip(shipped, fresh):
            assert (a.topic, a.msgtype, a.timestamp) == (b.topic, b.msgtype, b.timestamp)
            ja, jb = deserialize(a), deserialize(b)
            assert list(ja.name) == list(jb.name)
            # MuJoCo's last bits may differ between CPUs: one encoder count at most
            np.testing.assert_allclose(ja.position, jb.position, rtol=0,
                                       atol=1.01 * brake_tests.ENCODER_STEP)
            np.testing.assert_allclose(ja.velocity, jb.velocity, rtol=0, atol=1e-9)
    with open(regenerated / 'truth.yaml', encoding='utf-8') as stream:
        assert yaml.safe_load(stream) == TRUTH


def test_bundled_bags_hold_the_promised_stops():
    assert len(TRUTH['stops']) >= 6
    for stop in TRUTH['stops']:
        messages = list(read_bag(os.path.join(BAGS, stop['bag'])))
        stamps = np.array([deserialize(m).header.stamp.sec + 1e-9 *
                           deserialize(m).header.stamp.nanosec for m in messages])
        period = np.diff(stamps)
        # 25 Hz with stamp jitter, and some messages dropped
        assert abs(np.median(period) - 0.04) < 2e-3
        assert np.std(period[period < 0.06]) > 1e-3
        assert np.any(period > 0.07)
        assert all(len(deserialize(m).velocity) == 6 for m in messages)
    total = sum(os.path.getsize(os.path.join(root, f))
                for root, _, files in os.walk(BAGS) for f in files)
    assert total < 1_000_000


def test_fit_recovers_every_torque_within_3_percent(bundled):
    torque, interval = _torques(bundled)
    assert [j['status'] for j in bundled['joints']] == ['fitted'] * 6
    np.testing.assert_array_less(np.abs(torque / TRUE - 1.0), 0.03)
    assert np.all((interval[:, 0] <= TRUE) & (TRUE <= interval[:, 1])), (interval, TRUE)
    # every joint slipped in a stop, as the bags were chosen
    assert all(j['slipped_in'] for j in bundled['joints'])
    # simultaneous: each of the six intervals at 1 - 0.01 / 6 (Bonferroni), so all hold at 99 %
    assert all(abs(j['level'] - (1.0 - 0.01 / 6)) < 1e-12 for j in bundled['joints'])
    # the tolerance written covers the interval about the torque written
    written = np.array(bundled['brake_torques'])
    tol = np.array(bundled['brake_torque_tolerance'])
    assert np.all(written * (1 - tol) <= interval[:, 0] + 1e-9)
    assert np.all(written * (1 + tol) >= interval[:, 1] - 1e-9)
    # the model braked with the fitted torques follows the measured rates to their noise
    for stop in bundled['stops']:
        assert stop['rate_rms_residual_rad_s'] < 3 * brake_tests.RATE_NOISE


def test_the_tolerance_written_is_never_below_the_configs(tmp_path, bundled):
    # a config that declares 5 % on shoulder_yaw (wider than its fit) and 0.05 % on
    # elbow_pitch (narrower): the first is kept, the second replaced by the fit's
    with open(CONFIG_32K, encoding='utf-8') as stream:
        doc = yaml.safe_load(stream)
    declared = [0.05, 0.0, 0.0005, 0.0, 0.0, 0.0]
    doc['rate_governor']['ros__parameters']['brake_torque_tolerance'] = declared
    config = tmp_path / 'declared.yaml'
    config.write_text(yaml.safe_dump(doc))
    report = cli.run_fit([BAGS], str(config), SETTINGS)
    fitted = np.array(bundled['brake_torque_tolerance'])
    written = np.array(report['brake_torque_tolerance'])
    assert fitted[0] < 0.05 and fitted[2] > 0.0005
    np.testing.assert_array_equal(written, np.maximum(fitted, declared))
    assert written[0] == 0.05 and written[2] == fitted[2]


def test_cli_writes_a_params_file_the_governor_takes(tmp_path):
    out = tmp_path / 'brakes.yaml'
    plot = tmp_path / 'fit.png'
    done = subprocess.run([venv_executable('rms_brake_fit'), BAGS, '--config', CONFIG_32K,
                           '--out', str(out), '--json', '--plot', str(plot)],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    report = json.loads(done.stdout)
    assert len(report['stops']) == 6 and report['confidence'] == 0.99
    assert plot.stat().st_size > 10_000
    values = load_yaml_parameters(CONFIG_32K)
    fitted = load_yaml_parameters(str(out))
    assert sorted(fitted) == ['brake_torque_tolerance', 'brake_torques']
    values.update(fitted)
    cfg = build_config(values)
    np.testing.assert_allclose(cfg.brake_torques, report['brake_torques'])
    np.testing.assert_array_less(np.abs(cfg.brake_torques / TRUE - 1.0), 0.03)
    assert np.all(cfg.brake_tolerance > 0.0) and np.all(cfg.brake_tolerance < 0.02)


def test_twice_the_noise_doubles_the_intervals(tmp_path, bundled):
    # docs/brake_fit.md: twice the quantum, rate noise and stamp error double the half-widths and
    # the errors (over 30 noise seeds the largest error went from 0.8 to 1.7 %)
    brake_tests.make_brake_tests(str(tmp_path), seed=1, noise_scale=2.0)
    noisy = cli.run_fit([str(tmp_path)], None, SETTINGS)
    torque, interval = _torques(noisy)
    np.testing.assert_array_less(np.abs(torque / TRUE - 1.0), 0.03)
    base = np.median([j['relative_half_width'] for j in bundled['joints']])
    twice = np.median([j['relative_half_width'] for j in noisy['joints']])
    assert 1.5 < twice / base < 2.6, (base, twice)


def test_positions_only_are_differentiated(tmp_path):
    brake_tests.make_brake_tests(str(tmp_path), seed=1, velocities=False)
    first = next(iter(read_bag(str(tmp_path / 'stop_1'))))
    assert len(deserialize(first).velocity) == 0
    report = cli.run_fit([str(tmp_path)], None, SETTINGS)
    torque, interval = _torques(report)
    assert all(s['rates'] == 'differentiated positions' for s in report['stops'])
    np.testing.assert_array_less(np.abs(torque / TRUE - 1.0), 0.03)
    assert np.all((interval[:, 0] <= TRUE) & (TRUE <= interval[:, 1]))


def test_a_joint_that_never_slips_gets_a_lower_bound_only(tmp_path, capsys):
    # stop_1 moves shoulder_yaw (and drags wrist_yaw): the other four are held throughout
    out = tmp_path / 'brakes.yaml'
    assert cli.main([os.path.join(BAGS, 'stop_1'), '--out', str(out), '--json']) == 0
    captured = capsys.readouterr()
    report = json.loads(captured.out)
    held = [j for j in report['joints'] if j['status'] == 'lower_bound']
    assert [j['joint'] for j in held] == ['shoulder_pitch', 'elbow_pitch', 'wrist_pitch',
                                          'wrist_roll']
    fitted = load_yaml_parameters(str(out))
    names = TRUTH['joint_names']
    for j in held:
        k = names.index(j['joint'])
        assert f'{j["joint"]} never slipped' in captured.err
        assert 'no estimate' in captured.err
        # a true bound, and no invented number: the config's torque and tolerance are kept
        assert 0.0 < j['lower_bound'] < TRUE[k]
        assert fitted['brake_torques'][k] == NOMINAL[k]
        assert fitted['brake_torque_tolerance'][k] == 0.0
        assert 'torque' not in j
    for name in ('shoulder_yaw', 'wrist_yaw'):
        k = names.index(name)
        assert abs(fitted['brake_torques'][k] / TRUE[k] - 1.0) < 0.03
    assert out.read_text().count('never slipped') == 4


@pytest.mark.parametrize('case', ['negative', 'reaches_zero', 'zero', 'too_wide'])
def test_a_fit_too_uncertain_writes_nothing_and_exits_2(tmp_path, capsys, monkeypatch, case):
    # the real fit of stop_1, with wrist_yaw's numbers replaced by ones noise could give
    real = cli.BrakeFit.fit
    numbers = {'negative': (-5.0, -20.0, 10.0), 'reaches_zero': (30.0, -1.0, 61.0),
               'zero': (0.0, -3.0, 3.0), 'too_wide': (100.0, 4.0, 196.0)}[case]

    def fit(self, stops, settings):
        fits = real(self, stops, settings)
        fits[4].torque, fits[4].low, fits[4].high = numbers
        return fits

    monkeypatch.setattr(cli.BrakeFit, 'fit', fit)
    out = tmp_path / 'brakes.yaml'
    assert cli.main([os.path.join(BAGS, 'stop_1'), '--out', str(out)]) == 2
    err = capsys.readouterr().err
    expected = 'above the largest brake_torque_tolerance (0.9)' if case == 'too_wide' else \
        'is not clear of zero: too uncertain to write'
    assert 'rms_brake_fit: wrist_yaw: the ' in err and expected in err, err
    assert 'brakes.yaml not written' in err and not out.exists()
    # the bound is the contract's
    assert cli.TOLERANCE_SPEC.upper == 0.9


def _write_joint_bag(path, names, positions, velocities=None, period=0.04):
    from rms_rate_governor.bags.generate import joint_state, JOINT_STATE, T0_NS
    with BagWriter(str(path)) as bag:
        for k, q in enumerate(positions):
            t = T0_NS + int(k * period * 1e9)
            msg = joint_state(t, names, q)
            if velocities is not None:
                msg.velocity = np.asarray(velocities[k], dtype=float)
            bag.write_message('/joint_states', JOINT_STATE, t, msg)


@pytest.mark.parametrize('case', ['no_joint_states', 'joint_missing', 'at_rest', 'no_rest'])
def test_malformed_input_exits_2_with_a_reason(tmp_path, capsys, case):
    names = list(TRUTH['joint_names'])
    bag = tmp_path / case
    q0 = np.radians([-90.0, 90.0, -71.0, 0.0, 0.0, 0.0])
    expected = {'no_joint_states': 'no sensor_msgs/JointState topic',
                'joint_missing': "lack ['wrist_roll']",
                'at_rest': 'no braked stop in it', 'no_rest': 'no braked stop in it'}[case]
    if case == 'no_joint_states':
        with BagWriter(str(bag)) as writer:
            for k in range(10):
                writer.write_message('/cmd', 'geometry_msgs/msg/TwistStamped', k,
                                     twist_stamped(k, np.zeros(6)))
    elif case == 'joint_missing':
        _write_joint_bag(bag, names[:5], [q0[:5]] * 50)
    elif case == 'at_rest':
        _write_joint_bag(bag, names, [q0] * 100, [np.zeros(6)] * 100)
    else:
        # the arm at constant rates all along: it never comes to rest
        rates = np.radians([0.2, 0, 0, 0, 0, 0])
        _write_joint_bag(bag, names, [q0 + 0.04 * k * rates for k in range(100)],
                         [rates] * 100)
    assert cli.main([str(bag), '--out', str(tmp_path / 'out.yaml')]) == 2
    err = capsys.readouterr().err
    assert err.startswith('rms_brake_fit: ') and expected in err, err
    assert not (tmp_path / 'out.yaml').exists()


def test_a_bag_given_twice_is_counted_once(tmp_path):
    stop_1 = os.path.join(BAGS, 'stop_1')
    (tmp_path / 'link').symlink_to(BAGS)
    twice = [BAGS, stop_1, stop_1 + os.sep, str(tmp_path / 'link' / 'stop_2')]
    assert cli.bag_paths(twice) == cli.bag_paths([BAGS])
    report = cli.run_fit(twice, None, SETTINGS)
    assert len(report['stops']) == 6
    # two bags of one name in different directories are two bags, labelled apart
    for side in ('a', 'b'):
        shutil.copytree(stop_1, tmp_path / side / 'stop_1')
    named = cli.bag_paths([str(tmp_path / 'a'), str(tmp_path / 'b')])
    assert named == [str(tmp_path / 'a' / 'stop_1'), str(tmp_path / 'b' / 'stop_1')]
    assert report['stops'][0]['record'] == os.path.normpath(stop_1)


@pytest.mark.parametrize('option', ['--out', '--plot'])
def test_an_output_into_a_missing_directory_exits_2(tmp_path, capsys, option):
    paths = {'--out': str(tmp_path / 'brakes.yaml'), '--plot': str(tmp_path / 'fit.png')}
    paths[option] = str(tmp_path / 'missing' / 'x')
    assert cli.main([os.path.join(BAGS, 'stop_1'), '--out', paths['--out'],
                     '--plot', paths['--plot']]) == 2
    err = capsys.readouterr().err
    assert err == (f'rms_brake_fit: {option} {paths[option]}: the directory '
                   f'{tmp_path / "missing"} does not exist\n')
    assert sorted(os.listdir(tmp_path)) == []


def test_cli_exit_code_as_a_process(tmp_path):
    done = subprocess.run([sys.executable, '-m', 'rms_rate_governor.tools.brake_fit',
                           str(tmp_path / 'nothing'), '--out', str(tmp_path / 'o.yaml')],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 2 and 'does not exist' in done.stderr


def test_momentum_line_and_helpers_by_hand():
    # Student's t against tabulated values (two-sided 95 % and 99 %)
    assert abs(t_quantile(0.975, 10) - 2.228) < 2e-3
    assert abs(t_quantile(0.995, 30) - 2.750) < 2e-3
    # a quadratic's slope is differentiated exactly, on uneven stamps
    t = np.cumsum(np.full(40, 0.04) + 0.003 * np.sin(np.arange(40)))
    q = np.stack((0.3 + 0.02 * t - 0.004 * t ** 2, -0.1 * t), axis=1)
    np.testing.assert_allclose(rates_from_positions(t, q, 0.2)[:, 0], 0.02 - 0.008 * t,
                               atol=1e-12)
    # one joint of the estimator's chain braked alone, exactly (frozen inertia): its
    # momentum falls at its torque; the others held
    from rms_rate_governor.core.braked_stop import FloatingChain
    from rms_rate_governor.core.governor import urdf_text
    from rms_rate_governor.core.model import ArmModel
    cfg = build_config(load_yaml_parameters(CONFIG_32K))
    urdf = urdf_text(cfg)
    chain = FloatingChain(urdf, ArmModel(urdf, cfg.joint_names, cfg.base_frame,
                                         cfg.tool_frame, cfg.command_frame))
    bodies = chain.bodies(cfg.base, cfg.payload)
    # the identity the momentum lines rest on: c = Hdot qdot - dK/dq, K = qdot' H qdot / 2
    rng = np.random.default_rng(3)
    for _ in range(3):
        q, qdot = rng.uniform(-2.0, 2.0, 6), rng.normal(0.0, 0.02, 6)
        step = 1e-6
        dh = [(chain.dynamics(bodies, q + step * e, qdot)[0] -
               chain.dynamics(bodies, q - step * e, qdot)[0]) / (2 * step) for e in np.eye(6)]
        hdot = sum(d * v for d, v in zip(dh, qdot))
        dk = np.array([0.5 * qdot @ d @ qdot for d in dh])
        c = chain.dynamics(bodies, q, qdot)[1]
        np.testing.assert_allclose(hdot @ qdot - dk, c, rtol=1e-6, atol=1e-6 * np.max(abs(c)))
    q0 = np.radians([-90.0, 90.0, -71.0, 0.0, 0.0, 0.0])
    h, _ = chain.dynamics(bodies, q0, np.zeros(6))
    time = np.arange(0, 3.0, 0.04)
    rate = np.zeros((time.size, 6))
    # wrist_roll alone at a small rate: c is negligible, so qdd = -T / H_55 to 1e-6
    torque = 300.0
    rate[:, 5] = np.maximum(0.002 - torque / h[5, 5] * np.maximum(time - 0.5, 0.0), 0.0)
    position = q0 + np.cumsum(rate, axis=0) * 0.04
    stops = find_stops(JointRecord(time, position, rate, 'hand'))
    assert len(stops) == 1 and abs(stops[0].onset - 0.52) < 0.05
    fit = BrakeFit(chain, bodies).fit(stops)
    assert fit[5].status == 'fitted' and abs(fit[5].torque / torque - 1.0) < 5e-3
    assert all(f.status == 'lower_bound' for f in fit[:5])


def test_a_joint_that_slips_briefly_is_neither_fitted_nor_held(tmp_path, capsys):
    # wrist_roll slips 1.3 s; wrist_yaw stops 0.3 s after the onset, inside the 0.4 s margin
    # before the first fitted sample: it slipped, so it was not held and bounds nothing
    names = list(TRUTH['joint_names'])
    q0 = np.radians([-90.0, 90.0, -71.0, 0.0, 0.0, 0.0])
    time = np.arange(0, 3.0, 0.04)
    rate = np.zeros((time.size, 6))
    rate[:, 5] = np.maximum(0.002 - 0.0015 * np.maximum(time - 0.5, 0.0), 0.0)
    rate[:, 4] = np.maximum(0.0005 - 0.0005 / 0.3 * np.maximum(time - 0.5, 0.0), 0.0)
    position = q0 + np.cumsum(rate, axis=0) * 0.04
    _write_joint_bag(tmp_path / 'brief', names, position, rate)
    out = tmp_path / 'brakes.yaml'
    assert cli.main([str(tmp_path / 'brief'), '--out', str(out), '--json']) == 0
    captured = capsys.readouterr()
    joints = json.loads(captured.out)['joints']
    assert [j['status'] for j in joints] == ['lower_bound'] * 4 + ['slipped_briefly', 'fitted']
    label = os.path.join(str(tmp_path), 'brief') + ':0'
    assert joints[4]['slipped_briefly_in'] == [label] and joints[4]['held_in'] == []
    assert joints[4]['lower_bound'] is None and 'torque' not in joints[4]
    assert 'wrist_yaw slipped too briefly to fit' in captured.err
    assert 'no lower bound' in captured.err
    assert load_yaml_parameters(str(out))['brake_torques'][4] == NOMINAL[4]


def _chain():
    from rms_rate_governor.core.braked_stop import FloatingChain
    from rms_rate_governor.core.governor import urdf_text
    from rms_rate_governor.core.model import ArmModel
    cfg = build_config(load_yaml_parameters(CONFIG_32K))
    urdf = urdf_text(cfg)
    chain = FloatingChain(urdf, ArmModel(urdf, cfg.joint_names, cfg.base_frame,
                                         cfg.tool_frame, cfg.command_frame))
    return chain, chain.bodies(cfg.base, cfg.payload)


def test_the_held_bound_is_below_the_exact_holding_torque_with_positions_only():
    # stop_1 on the estimator's own chain with the true brakes (2 ms steps): shoulder_yaw
    # slips and drags wrist_yaw loose, the other four are held; their exact holding torques
    # come from the simulation (H qdd + c, steps without a stick or a breakaway)
    chain, bodies = _chain()
    q0 = np.radians([-90.0, 90.0, -71.0, 0.0, 0.0, 0.0])
    qdot0 = np.radians([0.2, 0.0, 0.0, 0.0, 0.0, 0.0])
    step = 2e-3
    grid = np.arange(0.0, 14.0, step)
    rate = simulate_rates(chain, bodies, TRUE, q0, qdot0, grid, step)
    position = q0 + np.vstack((np.zeros(6), step * np.cumsum(rate[1:], axis=0)))
    moving = rate != 0.0
    assert not moving[-100:].any()
    exact = np.zeros(6)
    for k in range(grid.size - 1):
        if np.any(moving[k] != moving[k + 1]) or not np.any(moving[k]):
            continue
        h, c = chain.dynamics(bodies, position[k], rate[k])
        torque = h @ ((rate[k + 1] - rate[k]) / step) + c
        exact = np.maximum(exact, np.where(moving[k], 0.0, np.abs(torque)))
    # measured at 25 Hz by 16-bit encoders, positions only
    pick = slice(0, None, 20)
    measured = np.round(position[pick] / brake_tests.ENCODER_STEP) * brake_tests.ENCODER_STEP
    stops = find_stops(JointRecord(grid[pick], measured, None, 'model'))
    fits = BrakeFit(chain, bodies).fit(stops)
    held = [1, 2, 3, 5]
    assert [fits[k].status for k in held] == ['lower_bound'] * 4
    assert not moving[:, held].any()
    for k in held:
        assert 0.0 <= fits[k].lower_bound <= exact[k], (k, fits[k].lower_bound, exact[k])
    # and it bounds something: elbow_pitch and wrist_roll are loaded clear of the noise
    assert fits[2].lower_bound > 5.0 and fits[5].lower_bound > 10.0


def test_the_node_takes_the_params_file_after_its_config(tmp_path, bundled):
    # the loop of docs/brake_fit.md: --params-file config --params-file brakes.yaml
    import rclpy
    from rms_rate_governor.ros.node import RateGovernorNode
    out = tmp_path / 'brakes.yaml'
    out.write_text(cli.params_yaml(bundled['brake_torques'], bundled['brake_torque_tolerance'],
                                   ['test']))
    ctx = rclpy.context.Context()
    rclpy.init(args=['--ros-args', '--params-file', CONFIG_32K, '--params-file', str(out)],
               context=ctx)
    try:
        node = RateGovernorNode(context=ctx)
        fitted = load_yaml_parameters(str(out))
        assert list(node.get_parameter('brake_torques').value) == fitted['brake_torques']
        assert list(node.get_parameter('brake_torque_tolerance').value) == \
            fitted['brake_torque_tolerance']
        # the rest from the config
        assert node.get_parameter('payload_mass').value == \
            load_yaml_parameters(CONFIG_32K)['payload_mass']
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)


@pytest.mark.parametrize('axis', [0, 2])
def test_the_fitted_brakes_keep_the_true_arm_within_its_limits(bundled, axis):
    # the loop's point: on the simulated arm with the true (worn) brakes, the estimator's
    # speed with the config's brakes overshoots along x and z (1.09 and 1.14 of the limit,
    # bench/brake_fit_coverage.py); with the fitted brakes and tolerance it stops within
    from rms_rate_governor.sim.campaign import run_case
    nominal = load_yaml_parameters(CONFIG_32K)
    fitted = dict(nominal, brake_torques=bundled['brake_torques'],
                  brake_torque_tolerance=bundled['brake_torque_tolerance'])
    true = brake_tests.truth_values(CONFIG_32K)
    direction = np.zeros(6)
    direction[axis] = 1.0
    runs = {}
    for label, values in (('config', nominal), ('fitted', fitted)):
        runs[label] = run_case({'values': values, 'sim_values': true,
                                'q': np.radians([-90.0, 90.0, -71.0, 0.0, 0.0, 0.0]).tolist(),
                                'direction': direction.tolist(), 'axis': 'xyz'[axis],
                                'config': 1, 'options': {}, 'true_max': False})
    assert runs['config']['ratio'] > 1.05 and not runs['config']['within']
    assert runs['fitted']['within'] and 0.97 < runs['fitted']['ratio'] <= 1.0


# the tolerances rms_brake_fit wrote on the bundled bags before the model error was counted
# (noise only; docs/brake_fit.md)
NOISE_ONLY_BUNDLED = np.array([0.0130, 0.0034, 0.0011, 0.0112, 0.0042, 0.0062])


def _written_holds(report, true):
    written = np.array(report['brake_torques'])
    tol = np.array(report['brake_torque_tolerance'])
    return np.abs(true / written - 1.0) <= tol + 1e-12, tol


def test_the_written_tolerance_holds_the_truth_on_the_bundled_bags(bundled):
    inside, tol = _written_holds(bundled, TRUE)
    assert inside.all(), (bundled['brake_torques'], tol, TRUE)
    # it holds the model error: the per-stop torques of the joints that slip in several stops
    # spread beyond their noise, and every joint's interval is wider than its noise's
    assert all(j['model_error'] > 0.0 and j['model_error_dof'] == 4 for j in bundled['joints'])
    assert np.all(tol >= NOISE_ONLY_BUNDLED)
    # and no wider than it must be: below 1.5 % (the config's torques are 9 to 13 % off, and
    # the loop test below needs the fitted speeds within 3 % of the limit), and at most 6
    # times the noise-only tolerance (elbow_pitch's, whose per-stop torques spread 0.2 %, six
    # times its noise's standard error)
    assert np.all(tol < 0.015), tol
    assert np.all(tol / NOISE_ONLY_BUNDLED < 6.0), tol / NOISE_ONLY_BUNDLED


@pytest.fixture(scope='module')
def independent(tmp_path_factory):
    import independent_brakes
    out = tmp_path_factory.mktemp('independent')
    independent_brakes.make_bags(str(out), seed=7)
    with open(out / 'truth.yaml', encoding='utf-8') as stream:
        truth = np.array(yaml.safe_load(stream)['brake_torques'])
    return truth, cli.run_fit([str(out)], None, SETTINGS)


def test_the_independent_model_agrees_with_the_estimators_chain():
    # the same physics written twice: pinocchio's 12 coordinates, base eliminated at zero
    # momentum, against the estimator's reduced chain (mass matrix and accelerations)
    import independent_brakes
    arm = independent_brakes.IndependentArm()
    chain, bodies = _chain()
    rng = np.random.default_rng(5)
    for _ in range(3):
        q, qdot = rng.uniform(-2.0, 2.0, 6), rng.normal(0.0, 0.02, 6)
        v = np.zeros(12)
        v[arm.iv], v[arm.base_v] = qdot, arm.zero_momentum_twist(q, qdot)
        mass, nle = arm._full(q, v)
        j, b = arm.iv, arm.base_v
        reduced = mass[np.ix_(j, j)] - mass[np.ix_(j, b)] @ np.linalg.solve(
            mass[np.ix_(b, b)], mass[np.ix_(b, j)])
        h, c = chain.dynamics(bodies, q, qdot)
        np.testing.assert_allclose(reduced, h, rtol=0, atol=1e-9 * np.abs(h).max())
        tau = np.zeros(12)
        tau[j] = rng.normal(0.0, 300.0, 6)
        np.testing.assert_allclose(np.linalg.solve(mass, tau - nle)[j],
                                   np.linalg.solve(h, tau[j] - c), rtol=1e-8, atol=1e-12)


def test_the_written_tolerance_holds_the_truth_on_independent_bags(independent):
    truth, report = independent
    assert [j['status'] for j in report['joints']] == ['fitted'] * 6
    inside, tol = _written_holds(report, truth)
    assert inside.all(), (report['brake_torques'], tol, truth)
    noise = np.array([j['noise_relative_half_width'] for j in report['joints']])
    # no wider than it must be: the independent model's stops agree with each other (their
    # spread is a few 1e-5), so the tolerance is the noise's, widened by Satterthwaite's
    # degrees of freedom (t at 16 or more instead of about 100: at most 1.3 times) and by
    # the rounding up to 1e-4
    assert np.all(tol <= 1.5 * noise + 2e-4), (tol, noise)
    assert all(j['model_error'] < 2e-4 for j in report['joints'])
