"""
Brake-test bags from a second, independent model of the arm: the check of ``rms_brake_fit``.

Independent of the project's two models of a braked stop: neither the MuJoCo simulator
(``rms_rate_governor/sim/``, which makes the bundled bags) nor ``core/brake_fit.simulate_rates``
and ``core/stop_kernel`` (the estimator's chain, which the fit itself uses) is called. What it
shares with them is the input a user shares: the URDF and the config's base and payload mass
properties, and the plans (poses and joint rates) of ``tools/brake_tests.STOPS``. How it differs:

- the dynamics: pinocchio's own free-flyer model of the URDF (``pin.crba`` and
  ``pin.nonLinearEffects``, zero gravity), all 12 coordinates (base twist and 6 joints)
  integrated, the base pushed by nothing; the estimator's chain instead eliminates the base at
  zero momentum. The start sets the base twist so that the momentum is zero;
- the integrator: classical fixed-step RK4 (2 ms), with the brakes' events (a slipping joint
  whose rate crosses zero sticks; a held joint whose holding torque exceeds its slip torque
  breaks loose) located by bisection within the step to 1e-7 s, then the step is finished in
  the new mode; the output is cubic Hermite interpolation of the steps (positions, rates,
  accelerations) at the sampling instants;
- the brakes: Coulomb, one slip torque per joint, but engaging over ``RISE`` (50 ms, a linear
  ramp of the capacity from 0 at the onset), not at once;
- the measurement: positions read by a 20-bit encoder (2 pi / 2^20 rad steps, 64 times finer
  than the bundled bags' 16-bit), rates by a tachometer with 5e-6 rad/s white noise; the
  sampling instants themselves jitter (uniform within 2 ms of the 25 Hz grid) and the header
  stamps are off them by a normal 1.5 ms (clipped at 3 standard deviations); log times 1 to
  4 ms after the stamp; 1 % of the messages dropped; the joint names in reversed order;
- the truth: the config's torques times ``FACTORS``, not the bundled bags' factors.

It writes real rosbag2 MCAP bags with the project's writer (``bags.rosbag.BagWriter``) and a
``truth.yaml``, as ``rms_make_brake_tests`` does. Used by ``test/test_brake_fit.py`` and
``bench/brake_fit_coverage.py``; ``python test/independent_brakes.py --out DIR [--seed N]``
writes a set.
"""

import argparse
import math
import os
import sys
from typing import List, Optional, Sequence, Tuple

import numpy as np
import pinocchio as pin
from rms_rate_governor.bags.generate import JOINT_STATE, JOINT_TOPIC, T0_NS
from rms_rate_governor.bags.rosbag import BagWriter, qos, TYPESTORE
from rms_rate_governor.core.governor import urdf_text
from rms_rate_governor.core.params import build_config, load_yaml_parameters
from rms_rate_governor.core.resources import data_path
from rms_rate_governor.tools.brake_tests import STOPS
import yaml

# the true brakes: the config's torques times these (joint_names order), other than the
# bundled bags' (0.91, 1.12, 0.87, 1.06, 0.94, 1.13)
FACTORS = (0.95, 1.08, 0.9, 1.1, 0.97, 1.07)
STEP = 2e-3
RISE = 0.05
CRUISE = 1.0
REST = 1.0
PERIOD = 0.04
ENCODER_STEP = 2.0 * math.pi / 2 ** 20
RATE_NOISE = 5e-6
SAMPLE_JITTER = 2e-3
STAMP_ERROR = 1.5e-3
DROP = 0.01
# a stop ends when every joint has been held this long; it must end before this
MAX_TIME = 40.0
_EVENT_TIME = 1e-7


class IndependentArm:
    """
    The free-floating arm of a config as pinocchio models it, braked by Coulomb brakes.

    :param config_path: the governor's parameter file (URDF, joints, base and payload)
    :param torques: the true slip torques [N m], joint_names order (default: config times
        ``FACTORS``)
    """

    def __init__(self, config_path: Optional[str] = None,
                 torques: Optional[Sequence[float]] = None):
        config_path = config_path or data_path('config', 'srms_32k.yaml')
        cfg = build_config(load_yaml_parameters(config_path))
        self.names = list(cfg.joint_names)
        self.torques = np.asarray(torques if torques is not None else
                                  [t * f for t, f in zip(cfg.brake_torques, FACTORS)],
                                  dtype=float)
        full = pin.buildModelFromXML(urdf_text(cfg), pin.JointModelFreeFlyer())
        locked = [full.getJointId(n) for n in list(full.names)[2:] if n not in self.names]
        model = pin.buildReducedModel(full, locked, pin.neutral(full)) if locked else full
        model.gravity = pin.Motion.Zero()
        # the base and the payload as rigid bodies added to the links that carry their frames
        for frame_name, body in ((cfg.base_frame, cfg.base), (cfg.tool_frame, cfg.payload)):
            frame = model.frames[model.getFrameId(frame_name)]
            placement = frame.placement
            added = pin.Inertia(float(body.mass), placement.act(np.asarray(body.com, float)),
                                placement.rotation @ np.asarray(body.inertia, float) @
                                placement.rotation.T)
            model.inertias[frame.parentJoint] = model.inertias[frame.parentJoint] + added
        self.model = model
        self.data = model.createData()
        ids = [model.getJointId(n) for n in self.names]
        self.iq = np.array([model.joints[j].idx_q for j in ids])
        self.iv = np.array([model.joints[j].idx_v for j in ids])
        self.base_v = np.arange(6)
        self._q = pin.neutral(model)
        self.moving = np.zeros(len(self.names), dtype=bool)

    def _full(self, q: np.ndarray, v: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
        """Return pinocchio's ``(M, nle)`` at joint positions ``q`` and all velocities ``v``."""
        # the base's pose does not enter (no gravity, twist in the base's own frame)
        self._q[self.iq] = q
        mass = pin.crba(self.model, self.data, self._q)
        mass = np.triu(mass) + np.triu(mass, 1).T
        return mass, pin.nonLinearEffects(self.model, self.data, self._q, v).copy()

    def capacity(self, t: float) -> np.ndarray:
        """
        Return the brakes' torque capacity at ``t`` after the onset [N m].

        A joint moving at the onset has its brake engage over ``RISE`` (linear); a joint at
        rest was held by its brake already.
        """
        return self.torques * np.where(self.moving, min(1.0, t / RISE) if RISE > 0 else 1.0,
                                       1.0)

    def accelerations(self, t: float, q: np.ndarray, v: np.ndarray, held: np.ndarray,
                      signs: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
        """
        Return all accelerations and the held joints' holding torques (0 elsewhere).

        Slipping joints get ``-capacity sign``, held joints an acceleration of zero.
        """
        mass, nle = self._full(q, v)
        capacity = self.capacity(t)
        tau = np.zeros(self.model.nv)
        tau[self.iv] = np.where(held, 0.0, -capacity * signs)
        free = np.ones(self.model.nv, dtype=bool)
        free[self.iv[held]] = False
        acc = np.zeros(self.model.nv)
        acc[free] = np.linalg.solve(mass[np.ix_(free, free)], (tau - nle)[free])
        hold = (mass @ acc + nle)[self.iv]
        return acc, np.where(held, hold, 0.0)

    def zero_momentum_twist(self, q: np.ndarray, qdot: np.ndarray) -> np.ndarray:
        """Return the base twist at which the arm moving at ``qdot`` has zero momentum."""
        v = np.zeros(self.model.nv)
        v[self.iv] = qdot
        mass, _ = self._full(q, v)
        b = self.base_v
        return -np.linalg.solve(mass[np.ix_(b, b)], mass[np.ix_(b, self.iv)] @ qdot)

    def _derivative(self, t: float, y: np.ndarray, held, signs):
        """Return ``dy/dt``, the joint accelerations and the holding torques."""
        n = len(self.names)
        acc, hold = self.accelerations(t, y[:n], y[n:], held, signs)
        return np.concatenate((y[n:][self.iv], acc)), acc[self.iv], hold

    def _rk4(self, t: float, y: np.ndarray, h: float, held, signs, k1: np.ndarray
             ) -> np.ndarray:
        """Return the classical RK4 step from ``y`` (``k1`` its derivative) over ``h``."""
        k2 = self._derivative(t + h / 2, y + h / 2 * k1, held, signs)[0]
        k3 = self._derivative(t + h / 2, y + h / 2 * k2, held, signs)[0]
        k4 = self._derivative(t + h, y + h * k3, held, signs)[0]
        return y + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)

    def _event(self, t: float, y: np.ndarray, hold: np.ndarray, held, signs) -> np.ndarray:
        """Return each joint's event value: > 0 while its mode lasts."""
        rate = y[len(self.names):][self.iv]
        return np.where(held, self.capacity(t) * (1 + 1e-12) - np.abs(hold), rate * signs)

    def stop(self, q0: Sequence[float], qdot0: Sequence[float]
             ) -> Tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """
        Return the braked stop from joint rates ``qdot0`` at ``q0``, brakes from t = 0.

        ``(time, position, rate, acceleration)`` at the integrator's steps and events, until
        every joint has been held for ``REST``.
        """
        n = len(self.names)
        q0, qdot0 = np.asarray(q0, float), np.asarray(qdot0, float)
        v0 = np.zeros(self.model.nv)
        v0[self.iv] = qdot0
        v0[self.base_v] = self.zero_momentum_twist(q0, qdot0)
        y = np.concatenate((q0, v0))
        held = qdot0 == 0.0
        self.moving = ~held
        signs = np.sign(qdot0)
        t, rest_since = 0.0, None
        times, states, accs = [], [], []
        deriv, acc, hold = self._derivative(t, y, held, signs)
        while True:
            # breakaway at the step's start: the held joint most over its capacity, one by one
            for _ in range(n):
                over = np.where(held, -self._event(t, y, hold, held, signs), -np.inf)
                worst = int(np.argmax(over))
                if over[worst] <= 0.0:
                    break
                held[worst] = False
                signs[worst] = -math.copysign(1.0, hold[worst])
                rest_since = None
                deriv, acc, hold = self._derivative(t, y, held, signs)
            times.append(t)
            states.append(y.copy())
            accs.append(acc)
            h = STEP
            new = self._rk4(t, y, h, held, signs, deriv)
            end = self._derivative(t + h, new, held, signs)
            if np.any(self._event(t + h, new, end[2], held, signs) < 0.0):
                # an event within the step: bisect for its time, end the step there
                lo, hi = 0.0, h
                while hi - lo > _EVENT_TIME:
                    mid = 0.5 * (lo + hi)
                    trial = self._rk4(t, y, mid, held, signs, deriv)
                    hold_mid = self._derivative(t + mid, trial, held, signs)[2]
                    if np.any(self._event(t + mid, trial, hold_mid, held, signs) < 0.0):
                        hi = mid
                    else:
                        lo = mid
                h = hi
                new = self._rk4(t, y, h, held, signs, deriv)
                end = self._derivative(t + h, new, held, signs)
                sticks = (self._event(t + h, new, end[2], held, signs) < 0.0) & ~held
                if np.any(sticks):
                    # they stick: their rates are zero from here
                    held |= sticks
                    new[n + self.iv[sticks]] = 0.0
                    end = self._derivative(t + h, new, held, signs)
                # a held joint over its capacity breaks loose at the next step's start
            t += h
            y = new
            deriv, acc, hold = end
            if np.all(held):
                rest_since = t if rest_since is None else rest_since
                if t - rest_since >= REST:
                    break
            else:
                rest_since = None
            if t > MAX_TIME:
                raise RuntimeError('the independent model did not come to rest')
        times.append(t)
        states.append(y.copy())
        accs.append(acc)
        state = np.asarray(states)
        return (np.asarray(times), state[:, :n], state[:, n:][:, self.iv], np.asarray(accs))


def sample(time: np.ndarray, position: np.ndarray, rate: np.ndarray, acc: np.ndarray,
           at: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """Return positions and rates at ``at`` by cubic Hermite interpolation of the steps."""
    k = np.clip(np.searchsorted(time, at, side='right') - 1, 0, time.size - 2)
    h = (time[k + 1] - time[k])[:, None]
    s = ((at - time[k]) / (time[k + 1] - time[k]))[:, None]
    h00, h10 = 2 * s ** 3 - 3 * s ** 2 + 1, s ** 3 - 2 * s ** 2 + s
    h01, h11 = -2 * s ** 3 + 3 * s ** 2, s ** 3 - s ** 2
    q = h00 * position[k] + h10 * h * rate[k] + h01 * position[k + 1] + h11 * h * rate[k + 1]
    v = h00 * rate[k] + h10 * h * acc[k] + h01 * rate[k + 1] + h11 * h * acc[k + 1]
    return q, v


def true_motion(arm: IndependentArm, joints_deg: Sequence[float], rates_deg_s: Sequence[float]):
    """
    Return one brake test: the integrated stop and the cruise before it.

    ``(time, position, rate, acceleration)`` from ``-CRUISE`` (constant rates) to rest.
    """
    q0, qdot0 = np.radians(joints_deg), np.radians(rates_deg_s)
    time, position, rate, acc = arm.stop(q0, qdot0)
    before = np.array([-CRUISE, -CRUISE / 2])
    return (np.concatenate((before, time)),
            np.vstack((q0 + before[:, None] * qdot0, position)),
            np.vstack((np.tile(qdot0, (2, 1)), rate)),
            np.vstack((np.zeros((2, qdot0.size)), acc)))


def measure(motion, rng: np.random.Generator, velocities: bool = True):
    """
    Return the sensors' view of a motion: ``(stamp, log, position, rate)`` of kept samples.

    See the module for the effects.
    """
    time, position, rate, acc = motion
    grid = np.arange(-CRUISE, time[-1], PERIOD)
    instants = grid + rng.uniform(-SAMPLE_JITTER, SAMPLE_JITTER, grid.size)
    instants = np.clip(instants, time[0], time[-1])
    q, v = sample(time, position, rate, acc, instants)
    q = np.round(q / ENCODER_STEP) * ENCODER_STEP
    v = v + rng.normal(size=v.shape) * RATE_NOISE
    stamps = instants + np.clip(rng.normal(size=grid.size), -3.0, 3.0) * STAMP_ERROR
    logs = stamps + rng.uniform(1e-3, 4e-3, grid.size)
    keep = rng.random(grid.size) >= DROP
    return stamps[keep], logs[keep], q[keep], v[keep] if velocities else None


def write_bag(path: str, names: Sequence[str], measured) -> int:
    """Write measured joint states as a rosbag2 MCAP bag, names reversed; return the count."""
    types = TYPESTORE.types
    stamps, logs, positions, rates = measured
    order = list(range(len(names)))[::-1]
    offset = T0_NS + int(round(CRUISE * 1e9))
    with BagWriter(path, {JOINT_TOPIC: qos(reliable=True, depth=10)}) as bag:
        for k in range(stamps.size):
            ns = offset + int(round(stamps[k] * 1e9))
            header = types['std_msgs/msg/Header'](
                stamp=types['builtin_interfaces/msg/Time'](sec=ns // 1_000_000_000,
                                                           nanosec=ns % 1_000_000_000),
                frame_id='')
            msg = types[JOINT_STATE](
                header=header, name=[names[i] for i in order],
                position=np.asarray(positions[k][order], dtype=np.float64),
                velocity=np.asarray(rates[k][order], dtype=np.float64) if rates is not None
                else np.zeros(0), effort=np.zeros(0))
            bag.write_message(JOINT_TOPIC, JOINT_STATE, offset + int(round(logs[k] * 1e9)), msg)
    return int(stamps.size)


def motions(arm: Optional[IndependentArm] = None):
    """Return the arm and the true motions of every plan of ``brake_tests.STOPS``."""
    arm = arm or IndependentArm()
    return arm, [true_motion(arm, p.joints_deg, p.rates_deg_s) for p in STOPS]


def make_bags(out_dir: str, seed: int = 7, velocities: bool = True, arm_motions=None
              ) -> List[str]:
    """Write one bag per plan under ``out_dir`` (must not hold them) and ``truth.yaml``."""
    arm, moves = arm_motions or motions()
    os.makedirs(out_dir, exist_ok=True)
    paths = []
    for number, (plan, motion) in enumerate(zip(STOPS, moves)):
        path = os.path.join(out_dir, plan.name)
        write_bag(path, arm.names, measure(motion, np.random.default_rng([seed, number]),
                                           velocities))
        paths.append(path)
    with open(os.path.join(out_dir, 'truth.yaml'), 'w', encoding='utf-8') as stream:
        stream.write('# The brakes of the independent model (test/independent_brakes.py); '
                     'N m.\n')
        yaml.safe_dump({'joint_names': arm.names,
                        'brake_torques': [float(t) for t in arm.torques],
                        'factors': list(FACTORS), 'seed': seed, 'velocities': velocities},
                       stream, sort_keys=False, default_flow_style=None)
    return paths


def main(argv: Optional[List[str]] = None) -> int:
    """Write a set of independent brake-test bags."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    parser.add_argument('--out', required=True)
    parser.add_argument('--seed', type=int, default=7)
    parser.add_argument('--no-velocities', action='store_true')
    args = parser.parse_args(argv)
    for path in make_bags(args.out, args.seed, not args.no_velocities):
        print(path)
    return 0


if __name__ == '__main__':
    sys.exit(main())
