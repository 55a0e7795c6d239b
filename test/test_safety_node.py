"""
Who may change the safety limits, over real DDS (issue #26).

The governor runs as its own process; this one holds a probe, parameter clients and listeners of
its latched ``~/safety_config``, and a second command source runs in a process of its own.
"""

import os
import re
import sys
import time
import xml.etree.ElementTree as ElementTree

from helpers import changed_value, checksum_by_hand, CONFIG_1, CONFIG_32K, REPO, \
    start_process, stop_process, venv_executable
from probe import Probe
import pytest
import rclpy
from rclpy.impl.implementation_singleton import rclpy_implementation
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rms_rate_governor.core.governor import urdf_text
from rms_rate_governor.core.params import build_config, load_yaml_parameters
from rms_rate_governor.core.safety import COVERED, files_checksum, safety_checksum
from rms_rate_governor.ros.node import MANY_SOURCES
from rms_rate_governor.tools.rate_limit import main as rate_limit_main
from std_msgs.msg import String
import yaml

POLICY = os.path.join(REPO, 'security', 'rms_rate_governor.policy.xml')
NodeNameNonExistentError = rclpy_implementation.NodeNameNonExistentError
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
# the read-only safety parameters: rclpy refuses them before the node's own check
READ_ONLY = {'joint_names', 'base_frame', 'tool_frame', 'command_frame'}


def governor_argv(*params):
    argv = [venv_executable('rate_governor'), '--ros-args', '--params-file', CONFIG_32K]
    for item in params:
        argv += ['-p', item]
    return argv


class Governor:
    """A governor process, a probe and a parameter client of it, in one rclpy context."""

    def __init__(self, *params, domain=None):
        self.ctx = rclpy.context.Context()
        env = None
        if domain is None:
            rclpy.init(context=self.ctx)
        else:
            rclpy.init(context=self.ctx, domain_id=domain)
            env = dict(os.environ, ROS_DOMAIN_ID=str(domain))
        self.proc, self.log = start_process(governor_argv(*params), env=env)
        self.probe = Probe(self.ctx, name=f'probe_{domain}')
        self.client = AsyncParameterClient(self.probe.node, 'rate_governor')
        self.configs = []
        # subscribed from the start: every ~/safety_config message, the latched one included
        self.probe.node.create_subscription(String, '/rate_governor/safety_config',
                                            lambda m: self.configs.append(m.data), LATCHED)
        assert self.probe.wait_connected(60.0), self.text()
        assert self.client.wait_for_services(30.0), self.text()

    def text(self):
        return read(self.log)

    def call(self, future, timeout=20.0):
        """Spin until ``future`` is done and return its result."""
        assert self.probe.wait_for(future.done, timeout), self.text()
        return future.result()

    def get(self, names):
        """
        Return the node's values of ``names`` over its get_parameters service.

        One name a call: rclpy answers nothing at all for a request that names a parameter
        declared by its type alone and unset (an empty list here), which reads as [].
        """
        values = {}
        for name in names:
            result = self.call(self.client.get_parameters([name]))
            values[name] = parameter_value_to_python(result.values[0]) if result.values else []
        return values

    def diagnostics(self, timeout=5.0):
        """Return the values of the next /diagnostics message of the governor."""
        before = len(self.probe.diagnostics)
        assert self.probe.wait_for(lambda: len(self.probe.diagnostics) > before, timeout)
        return self.probe.diagnostics[-1][3]

    def close(self):
        self.probe.destroy()
        code = stop_process(self.proc)
        rclpy.try_shutdown(context=self.ctx)
        assert code == 0, self.text()


def read(path):
    """Return a log's text."""
    with open(path, encoding='utf-8') as stream:
        return stream.read()


def ended(proc, log, timeout=120.0):
    """Wait for a process that should end by itself; return its exit code and its log."""
    try:
        code = proc.wait(timeout=timeout)
    finally:
        if proc.poll() is None:
            proc.kill()
    return code, read(log)


@pytest.fixture(scope='module')
def expected():
    # from the params file and the URDF alone, serialised by the test
    return checksum_by_hand(CONFIG_32K)


@pytest.fixture(scope='module')
def locked(expected):
    # the default tuning (locked), told to expect the audited checksum; quoted, since a
    # checksum of digits alone would otherwise be read as an integer
    gov = Governor(f"expected_safety_checksum:='{expected}'")
    try:
        yield gov
    finally:
        gov.close()


@pytest.fixture(scope='module')
def tunable():
    # a domain of its own (1 to 100, as conftest's): the locked governor of the other tests
    # runs meanwhile
    domain = int(os.environ['ROS_DOMAIN_ID'])
    gov = Governor('tuning:=open', domain=domain + 50 if domain <= 50 else domain - 50)
    try:
        yield gov
    finally:
        gov.close()


def test_the_checksum_is_logged_published_and_latched(locked, expected, tmp_path, capsys):
    values = locked.diagnostics()
    assert values['safety_checksum'] == expected
    assert values['expected_safety_checksum'] == expected and values['tuning'] == 'locked'
    assert f'safety checksum {expected} (the expected one); tuning locked' in locked.text()
    # a listener that comes late still gets the configuration in force
    late = rclpy.create_node('late_listener', context=locked.ctx)
    got = []
    late.create_subscription(String, '/rate_governor/safety_config',
                             lambda m: got.append(m.data), LATCHED)
    locked.probe.executor.add_node(late)
    try:
        assert locked.probe.wait_for(lambda: got, 10.0)
    finally:
        locked.probe.executor.remove_node(late)
        late.destroy_node()
    assert len(got) == 1 and got == locked.configs
    # the YAML is a params file with the same digest, which names it as the one to expect
    record = tmp_path / 'safety_config.yaml'
    record.write_text(got[0])
    section = yaml.safe_load(got[0])['/rate_governor']['ros__parameters']
    assert section['expected_safety_checksum'] == expected and section['tuning'] == 'locked'
    assert files_checksum([str(record)]) == expected
    assert rate_limit_main(['--config', str(record), '--joints', '-90', '90', '-71', '0', '0',
                            '0', '--degrees', '--json']) == 0
    assert yaml.safe_load(capsys.readouterr().out)['safety_checksum'] == expected


def test_locked_tuning_refuses_every_safety_parameter(locked, expected):
    before = locked.get(COVERED)
    changed = []
    for name in COVERED:
        value = changed_value(name, before[name])
        result = locked.call(locked.client.set_parameters([Parameter(name, value=value)]))
        outcome = result.results[0]
        if outcome.successful:
            changed.append(name)
            continue
        why = 'read-only' if name in READ_ONLY else 'tuning is locked'
        assert why in outcome.reason, (name, outcome.reason)
    atomically = locked.call(locked.client.set_parameters_atomically(
        [Parameter('stop_distance', value=1.0), Parameter('diagnostic_period', value=0.4)]))
    assert not atomically.result.successful
    # 0 of the safety parameters changed, on the node and in its checksum
    assert changed == [], changed
    assert locked.get(COVERED) == before
    assert locked.diagnostics()['safety_checksum'] == expected
    assert 'changed from' not in locked.text()
    assert len(locked.configs) == 1
    # a parameter that is not a safety parameter still changes
    result = locked.call(locked.client.set_parameters([Parameter('diagnostic_period',
                                                                 value=0.4)]))
    assert result.results[0].successful
    assert locked.get(['diagnostic_period']) == {'diagnostic_period': 0.4}


def test_a_configuration_other_than_the_expected_one_does_not_start(expected):
    wrong = '00000000' if expected != '00000000' else '11111111'
    runs = {
        f'the safety checksum is {expected}, not the expected_safety_checksum {wrong}':
            start_process(governor_argv(f"expected_safety_checksum:='{wrong}'")),
        'expected_safety_checksum must be 8 lower-case hex digits':
            start_process(governor_argv('expected_safety_checksum:=ABC')),
    }
    for message, run in runs.items():
        code, text = ended(*run)
        assert code == 1 and message in text, text


def test_every_change_is_audited_at_warn_and_on_safety_config(tunable):
    start = tunable.diagnostics()['safety_checksum']
    values = load_yaml_parameters(CONFIG_32K)
    assert start == checksum_by_hand(CONFIG_32K) and tunable.diagnostics()['tuning'] == 'open'
    stronger = [2.0 * b for b in values['brake_torques']]
    result = tunable.call(tunable.client.set_parameters([Parameter('brake_torques',
                                                                   value=stronger)]))
    assert result.results[0].successful
    values['brake_torques'] = stronger
    cfg = build_config(values)
    new = safety_checksum(cfg, urdf_text(cfg))
    assert new != start
    line = (f'[WARN] [{{}}] [rate_governor]: safety parameter brake_torques changed from '
            f'[805.0, 805.0, 565.0, 281.0, 281.0, 281.0] to '
            f'[1610.0, 1610.0, 1130.0, 562.0, 562.0, 562.0]: safety checksum {start} -> {new}')
    assert tunable.probe.wait_for(lambda: re.search(
        re.escape(line).replace(re.escape('{}'), r'[0-9.]+'), tunable.text()), 5.0), \
        tunable.text()
    assert tunable.probe.wait_for(lambda: tunable.diagnostics()['safety_checksum'] == new, 5.0)
    assert tunable.probe.wait_for(lambda: len(tunable.configs) == 2, 5.0)
    section = yaml.safe_load(tunable.configs[-1])['/rate_governor']['ros__parameters']
    assert section['brake_torques'] == stronger and section['expected_safety_checksum'] == new
    # a change of no safety parameter: INFO, the checksum and ~/safety_config as they were
    result = tunable.call(tunable.client.set_parameters([Parameter('diagnostic_period',
                                                                   value=0.3)]))
    assert result.results[0].successful
    assert tunable.probe.wait_for(
        lambda: 'parameters changed: diagnostic_period' in tunable.text(), 5.0)
    tunable.probe.spin_for(0.5)
    assert len(tunable.configs) == 2 and tunable.diagnostics()['safety_checksum'] == new


def test_a_second_command_source_gets_zero_until_one_remains(locked):
    probe = locked.probe
    probe.q = list(CONFIG_1)
    assert probe.wait_governing(values=(0.5, 0, 0, 0, 0, 0)), locked.text()
    second, second_log = start_process([sys.executable,
                                        os.path.join(REPO, 'test', 'second_source.py')])
    try:
        assert probe.wait_for(lambda: 'matched' in read(second_log).split(), 30.0), \
            read(second_log)

        def refused():
            probe.command((0.5, 0, 0, 0, 0, 0))
            probe.spin_for(0.1)
            return any(d[3]['reason'].startswith(MANY_SOURCES) and
                       d[3]['command_sources'] == '2' for d in probe.diagnostics[-5:])

        assert probe.wait_for(refused, 30.0), locked.text()
        # from now on the answers to both sources' commands (20 Hz there, 10 Hz here) are zero
        time.sleep(0.2)
        probe.spin_for(0.2)
        since = len(probe.outputs)
        for _ in range(20):
            probe.command((0.5, 0, 0, 0, 0, 0))
            probe.spin_for(0.1)
        answers = [o[1] for o in probe.outputs[since:]]
        # some answers at least (commands that come while one is governed are superseded)
        assert len(answers) >= 10, len(answers)
        assert all(a == (0.0,) * 6 for a in answers), [a for a in answers if any(a)][:3]
        assert 'output zeroed: more than one command source: use twist_mux upstream (2 ' \
               'publishers on /rate_governor/cmd_in)' in locked.text()
    finally:
        assert stop_process(second, timeout=30.0) == 0, read(second_log)
    # one source again: governed again
    assert probe.wait_governing(timeout=20.0, values=(0.5, 0, 0, 0, 0, 0)), locked.text()
    assert probe.wait_for(lambda: probe.diagnostics[-1][3]['command_sources'] == '1', 5.0)
    probe.q = None


def _profile(policy, enclave):
    node = policy.find(f"./enclaves/enclave[@path='{enclave}']/profiles/profile")
    grants = {}
    for group in node:
        item = 'topic' if group.tag == 'topics' else 'service'
        for kind, verdict in group.attrib.items():
            assert verdict == 'ALLOW'
            grants.setdefault(kind, set()).update(e.text for e in group.iter(item))
    return grants


def test_the_policy_grants_the_governor_what_it_uses_and_tuning_to_the_tuner(locked):
    policy = ElementTree.parse(POLICY).getroot()
    node = locked.probe.node

    def graph():
        # what the governor's participant announced of its node so far (nothing until then)
        try:
            return ({t for t, _ in node.get_publisher_names_and_types_by_node('rate_governor',
                                                                              '/')},
                    {t for t, _ in node.get_subscriber_names_and_types_by_node('rate_governor',
                                                                               '/')},
                    {t for t, _ in node.get_service_names_and_types_by_node('rate_governor',
                                                                            '/')})
        except NodeNameNonExistentError:
            return set(), set(), set()

    grants = _profile(policy, '/rms_rate_governor/rate_governor')
    # robot_description with publish_robot_description, /clock with use_sim_time
    wanted = (grants['publish'] - {'/robot_description'}, grants['subscribe'] - {'/clock'},
              grants['reply'])
    # the node's announcement grows as it creates its endpoints: wait for all of it
    locked.probe.wait_for(lambda: graph() == wanted, 10.0)
    publishes, subscribes, services = graph()
    assert publishes <= grants['publish'] and grants['publish'] - publishes == \
        {'/robot_description'}
    assert subscribes <= grants['subscribe'] and grants['subscribe'] - subscribes == {'/clock'}
    assert grants['reply'] == services
    roles = {e.get('path'): _profile(policy, e.get('path'))
             for e in policy.iter('enclave')}
    setters = {'/rate_governor/set_parameters', '/rate_governor/set_parameters_atomically'}
    assert [r for r, g in roles.items() if g.get('request', set()) & setters] == \
        ['/rms_rate_governor/tuner']
    assert [r for r, g in roles.items() if '/rate_governor/cmd_in' in g.get('publish', set())] \
        == ['/rms_rate_governor/operator']


# the files of an SROS2 enclave that rmw_fastrtps looks for
ENCLAVE_FILES = ('identity_ca.cert.pem', 'cert.pem', 'key.pem', 'permissions_ca.cert.pem',
                 'governance.p7s', 'permissions.p7s')


def test_asked_for_dds_security_it_runs_with_it_or_not_at_all(tmp_path):
    # PyPI's Fast DDS is built without the security plugins (docs/security.md): asked for
    # security, with an enclave's files there (never read: the build stops before) or not,
    # the governor exits 1 and says why instead of running unprotected; and it refuses the
    # Permissive strategy, which would run it unprotected without an enclave
    keystore = tmp_path / 'keystore'
    enclave = keystore / 'enclaves' / 'rms_rate_governor' / 'rate_governor'
    enclave.mkdir(parents=True)
    for name in ENCLAVE_FILES:
        (enclave / name).write_text('not read by a Fast DDS without security plugins\n')
    runs = []
    cases = (('/rms_rate_governor/rate_governor', 'Enforce', "doesn't have the security"),
             ('/rms_rate_governor/missing', 'Enforce', 'does not exist'),
             ('/rms_rate_governor/missing', 'Permissive', 'set it to Enforce'))
    for path, strategy, _ in cases:
        env = dict(os.environ, ROS_SECURITY_ENABLE='true', ROS_SECURITY_STRATEGY=strategy,
                   ROS_SECURITY_KEYSTORE=str(keystore))
        runs.append(start_process(governor_argv() + ['--enclave', path], env=env))
    texts = []
    for run, (_, _, why) in zip(runs, cases):
        code, text = ended(*run)
        texts.append(text)
        assert code == 1, text
        assert 'rate_governor: cannot start: DDS security was asked for' in text, text
    if "doesn't have the security libraries" not in texts[0]:
        pytest.skip('this Fast DDS has the security plugins: the end-to-end SROS2 test (a '
                    'keystore, enclaves, a publisher without permission) is not written yet')
    for text, (_, _, why) in zip(texts, cases):
        assert why in text, text
