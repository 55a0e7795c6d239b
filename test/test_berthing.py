"""
The berthing scenario: the bundled bag replayed through ``rate_governor``, braked in MuJoCo.

``rate_governor`` with ``config/srms_32k_berthing.yaml`` and ``rms_bag_replay`` of
``test/bags/srms_32k_berthing`` run as separate processes (as in ``test_replay.py``). The
operator holds full deflection toward the bay floor, lifts, then holds full deflection toward
the starboard sill: the governed speed falls to zero short of each, and the approach, braked in
the MuJoCo simulator from instants of the recording, keeps every corner of the payload box
outside the clearance margin.
"""

import json
import os

from helpers import REPO
import numpy as np
import pytest
from rms_rate_governor.bags import generate as bag_gen
from rms_rate_governor.bags.report import analyse, clearance
from rms_rate_governor.bags.report import main as report_main
from rms_rate_governor.core.governor import urdf_text
from rms_rate_governor.core.params import build_config, load_yaml_parameters
from rms_rate_governor.sim.brake_sim import BrakeSim, SimOptions
from test_replay import BAGS, run

BERTHING = os.path.join(BAGS, 'srms_32k_berthing')
CONFIG = os.path.join(REPO, 'config', bag_gen.BERTHING_CONFIG)
# MuJoCo's brakes are soft constraints: from a crawl, its stop travels about 9 ms of the
# initial speed more than an instant grip would (measured on this bag: 0.0093 s at 1e-5 m/s,
# 0.0055 s at 6e-4 m/s, relatively nothing at the approach speeds). The simulator's clearance
# may fall short of the margin by that much.
GRIP_TIME = 0.01


@pytest.fixture(scope='module')
def berthing(tmp_path_factory):
    out = str(tmp_path_factory.mktemp('rec') / 'berthing')
    data, _ = run(BERTHING, out, 2.0, config=CONFIG)
    return data, build_config(load_yaml_parameters(CONFIG))


def _legs(data, cfg):
    """Return the outputs' time, speed and stick per output, and the two full-stick legs."""
    t_in, cmd = data['cmd_in_t'], data['cmd_in']
    t_out, out = data['cmd_out_t'], data['cmd_out']
    down = t_in[cmd[:, 2] >= cfg.full_deflection_threshold]
    across = t_in[cmd[:, 1] >= cfg.full_deflection_threshold]
    return t_out, np.linalg.norm(out[:, :3], axis=1), (down, across)


def test_the_speed_falls_to_zero_short_of_the_zones(berthing):
    data, cfg = berthing
    report = analyse(data)
    assert report['above_safe'] == 0
    t_out, speed, legs = _legs(data, cfg)
    for held in legs:
        during = (t_out >= held[0]) & (t_out <= held[-1])
        moving = speed[during] > 0.0
        # it moves first, and ends at zero while the stick is still held fully
        assert np.any(moving)
        last_moving = t_out[during][moving][-1]
        assert last_moving < held[-1] - 1.0
        assert np.all(speed[during & (t_out > last_moving)] == 0.0)
    # the recorded joint states never bring a corner within the margin (the bag's arm moved
    # under the same law), and the floor and the starboard sill are reached, to 1 mm
    clear = clearance(data, CONFIG)
    closest = {name: c['closest_m'] for name, c in clear['closest'].items()}
    assert min(closest.values()) >= cfg.clearance_margin - 1e-9
    for name in ('floor', 'starboard_sill'):
        assert closest[name] <= cfg.clearance_margin + 1e-3
    # /diagnostics said why
    assert any('keep-out zone floor' in m for _, _, m in data['diagnostics'])


def test_the_braked_approach_keeps_the_margin_in_mujoco(berthing):
    data, cfg = berthing
    sim = BrakeSim(cfg, urdf_text(cfg), SimOptions(brake_delay=cfg.brake_delay))
    t_out, speed, _ = _legs(data, cfg)
    # each output with the joint state the node governed it with: the newest by stamp at its
    # command's stamp (the governor stamps each output with its command's)
    stamps = np.array([j[3] for j in data['joints']])
    command_at = (data['cmd_out_stamp_ns'] - data['start_ns']) * 1e-9
    moving = np.nonzero(speed > 0.0)[0]
    # the approaches' ends: the last moving output before the output is zeroed with the stick
    # still held fully
    full = np.max(np.abs(data['cmd_in'][:, :3]), axis=1) >= cfg.full_deflection_threshold
    command = {int(stamp): i for i, stamp in enumerate(data['cmd_in_stamp_ns'])}
    held = [bool(full[command[int(stamp)]]) if int(stamp) in command else False
            for stamp in data['cmd_out_stamp_ns']]
    ends = [k for k in moving if k + 1 < len(speed) and speed[k + 1] == 0.0 and held[k + 1]]
    assert len(ends) == 2
    # 16 moving outputs spread over the recording, and the last five of each approach (the
    # slowest, nearest). Spread by count, not every 90th: a process that waits for a CPU
    # supersedes commands, and under load 7 only 262 outputs moved (every 90th picked 13).
    step = max(1, len(moving) // 16)
    picked = sorted(set(moving[::step]) | {k - d for k in ends for d in range(5)})
    assert len(picked) >= 20, (len(moving), len(picked))
    names = list(cfg.zone_names)
    worst = np.inf
    for k in picked:
        state = data['joints'][int(np.searchsorted(stamps, command_at[k], side='right')) - 1]
        order = [state[1].index(n) for n in cfg.joint_names]
        result = sim.run(state[2][order], data['cmd_out'][k], track_zones=True)
        assert result.stopped
        allowance = GRIP_TIME * speed[k] + 1e-9
        for name, value in zip(names, result.clearance):
            assert value >= cfg.clearance_margin - allowance, (t_out[k], name, value)
        worst = min(worst, min(result.clearance) - cfg.clearance_margin)
    print(f'braked from {len(picked)} instants: closest {worst:+.3g} m from the margin')


def test_the_report_gives_the_clearance_and_plots_it(berthing, tmp_path, capsys):
    data, cfg = berthing
    png = tmp_path / 'berthing.png'
    assert report_main([data['path'], '--json', '--config', CONFIG, '--plot', str(png)]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report['clearance_margin_m'] == cfg.clearance_margin
    assert set(report['clearance']) == set(cfg.zone_names)
    assert report['clearance']['floor']['closest_m'] == pytest.approx(cfg.clearance_margin,
                                                                      abs=1e-3)
    # a PNG with the clearance panel: taller than the plot without it
    plain = tmp_path / 'plain.png'
    assert report_main([data['path'], '--plot', str(plain)]) == 0
    from matplotlib.image import imread
    assert imread(str(png)).shape[0] > imread(str(plain)).shape[0]
    # a parameter file that cannot be read is an error with the reason
    assert report_main([data['path'], '--config', str(tmp_path / 'none.yaml')]) == 2
    assert 'cannot read' in capsys.readouterr().err
