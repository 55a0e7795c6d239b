"""
The mutation run of the law (``make mutation``): cosmic-ray over kernels.py and governor.py.

Each mutant is one change of one operator, comparison, number, ``not``, ``and``/``or``,
``break``/``continue`` or loop, in the functions of :data:`LAW` only, made in place in the source
tree; ``test_kernels.py``, ``test_governor.py``, ``test_paper.py`` and the governor's test of a
slower output with joint springs (``test_braked_stop.py``) then run against it and kill it when
any test fails (``pytest -x``: the first failure ends the run). The tests run with
``RMS_PYTHON_KERNELS=1`` (test/conftest.py): kernels.py runs as Python, so no mutant is compiled,
and stop_kernel.py stays compiled, so the ``braked_stop`` cases cost what they cost in the suite.
Left out of each run (:data:`DESELECT`): ``test_after_warm_*`` (it counts numba's loaded kernels,
which a Python kernel has none of), ``test_cli_*`` (they run the installed executable, not the
mutated source tree), ``test_damped_pinv_*`` (the pseudo-inverse is not mutated) and the
``braked_stop`` half of the 150 random commands per mode (5 s a mutant; the ``braked_stop``
fail-safes and worked examples run).

This script runs in the interpreter that has cosmic-ray (``make mutation`` makes
``.venv-mutation`` with ``bench/mutation-requirements.txt``); the tests run in the project's
``.venv`` (``--python``). It writes ``bench/mutation.json``: the counts, and each survivor with its
diff and, when it is one of :data:`EQUIVALENT`, why no test can kill it.

Layer: a tool of the repository, outside the package.
"""

import argparse
import ast
import json
import math
import os
import re
import shlex
import sqlite3
import subprocess
import sys
import tempfile
import time

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

# The law: the functions mutated, per module (methods as Class.name; a top-level name is the
# assignment of that constant).
LAW = {
    'rms_rate_governor/core/kernels.py': (
        'stick_intent', 'mode_candidate', '_norm', 'paper_estimate', 'brake_vector',
        'ramp_speed', '_inertia_about', 'paper_scale', 'delayed_speed', 'cap_scale', 'finish',
        'parallel_ratio'),
    'rms_rate_governor/core/governor.py': (
        '_UNLIMITED', 'zero', 'law_of', 'paper_inputs', '_no_resistance', '_governed',
        'Governor._settings', 'Governor.allowed', 'Governor._unusable',
        'Governor._no_finite_speed', 'Governor._paper_scale', 'Governor._braked_stop',
        'Governor.step', 'Governor._step', 'JointStateMonitor.__init__',
        'JointStateMonitor._map', 'JointStateMonitor.update', 'JointStateMonitor.latest'),
}

# Operators left out, and why: on the law's floats a bitwise or shift operator raises TypeError
# at the first command, and ``//`` or ``%`` in place of an arithmetic operator changes every
# number it touches (each was killed by the first test in a trial); an identity comparison of
# floats is not a comparison of values; removing ``@numba.njit`` is what this run does anyway.
EXCLUDED_OPERATORS = (
    r'core/ReplaceBinaryOperator_\w+_(BitAnd|BitOr|BitXor|LShift|RShift|FloorDiv|Mod)$',
    r'core/ReplaceComparisonOperator_\w+_(Is|IsNot)$',
    r'core/RemoveDecorator$',
)

# test_governor.py first: its worked examples kill most mutants in a second
TESTS = ('test/test_governor.py', 'test/test_kernels.py', 'test/test_paper.py',
         # the governor's vouching of a slower output with joint springs
         'test/test_braked_stop.py::test_with_springs_a_slower_output_is_vouched_for_itself')
DESELECT = ('not after_warm and not cli_ and not damped_pinv_equals and '
            'not (never_exceeds and braked_stop)')

# Survivors that no test can kill, keyed by (function, the original line, the mutated line),
# both stripped: why. bench/mutation.json marks each survivor found here.
_NOT_NEGATIVE = ('{} is never negative, so the changed comparison with 0 (or -1) decides as '
                 'the original does')
_NORM = _NOT_NEGATIVE.format('a norm or a sum of squares')
_SCALE = _NOT_NEGATIVE.format('an allowed scale (0 or a minimum of non-negative bounds)')
_DELAY = _NOT_NEGATIVE.format('brake_delay (validated >= 0) times a speed')
_SPEED = _NOT_NEGATIVE.format("the paper's V_max (ramp_speed gives 0 or a positive speed)")
_INERTIA = ('an inertia about an axis of a body with positive mass and a positive-definite '
            'inertia (both validated) is positive: the other branch is never taken')
_MODES = ('CLIP returns earlier, so here the mode is PROPORTIONAL (0) or FULL_DEFLECTION (1), '
          'where <= 0 is == 0 and >= 1 is == 1')
_CLIP_LAST = 'CLIP is the largest mode code: >= CLIP is == CLIP'
_CLIP_NAME = "'clip' sorts before 'full_deflection' and 'proportional': <= 'clip' is == 'clip'"
_ONE = "the index -1 of a one-element record array, or of a vector's shape, is the index 0"
_LONGER = 'the array made one element longer is read on its first elements only'
_NAN_EITHER = 't_end is nan exactly where the speed is 0, so either branch stores nan'
_RATE_SUM = ('rate_sum is only tested for being finite, which a sum plus -1 or 1 is exactly '
             'when the sum is')
_PARALLEL = ('> differs from >= only for vectors exactly at the tolerance, a . b equal to '
             '(1 - 1e-12) |a| |b| to the last bit, which the governor never passes (its '
             'output is a multiple of the stick, where a . b is |a| |b|, or leaves it by far '
             'more); there 0 would send it to ask again along the output, which gives the same '
             'allowed multiple to rounding')
_SETTINGS = ('!= compares the configurations by value (a dataclass): an equal configuration '
             'has the same law')
_EMPTY_RESIDUAL = ('a direction whose norm is 0 never reaches paper_estimate: the governor '
                   "answers 'no motion commanded' first (its squares are the same sum)")
_DIVIDE_BY_ZERO = ("in this run's Python kernels a joint rate of exactly 0 gives limit / 0.0 "
                   '= inf (numpy floats), which min ignores, as the original skips it; '
                   'compiled, numba raises ZeroDivisionError there and the governor answers '
                   'zero, which a command with a joint exactly at rest would show')
_ERROR_LAST = 'ERROR is the highest level: >= ERROR is == ERROR'
_AT_EQUALITY = ('at equality the cut gives stick * top / size = stick * nominal, what the '
                'uncut branch gives')
_CLIP_BITS = 'in clip the governor does not read the full-deflection bits'
_STILL = 'a rate of 0 is never above sign_zero times the largest, so its sign is never taken'
_CONDITION = 'if na > 0.0 and nb > 0.0 and np.sum(a * b) >= (1.0 - 1e-12) * na * nb:'
_UNIQUE = ('lookup maps each distinct name once, so it never has more entries than names: '
           '!= is <')
_RATIO_SIGN = ('parallel_ratio returns |b| / |a| or 0, never a negative number: != 0 is > 0')
_PART_BIT = 'part is 0 or 1, where 1 << part and 1 + part are both 1 and 2'
_NB_ZERO = 'with nb = 0 the mutant returns nb / na = 0, what the original returns'
_OMEGA = _NOT_NEGATIVE.format("the paper's omega_max (ramp_speed gives 0 or a positive speed)")
_TOP = ('every |qdot[i]| is >= 0, so the largest of them is the same whether the running '
        'maximum starts at 0 or at -1')
_PART_ZERO = 'part is 0 or 1: <= 0 is == 0'
_EXACTLY_VOUCHED = ('differs only where the allowed multiple is exactly 1 with the estimator '
                    'binding: the output is then the very speed the search vouched for, which '
                    'the original takes as vouched and the mutant vouches for again at its own '
                    'step (with joint springs only); the multiple is a quotient of the '
                    "search's speed and the command's length, and no command here lands on 1 "
                    'to the last bit')
_ESTIMATORS = ("the estimators are 'braked_stop' and 'paper' (validated), and 'paper' sorts "
               "after 'braked_stop': <= 'braked_stop' is == 'braked_stop'")
EQUIVALENT = {
    ('paper_estimate', 'if i_base > 0.0 and i_payload > 0.0:',
     'if i_base >= 0.0 and i_payload > 0.0:'): _INERTIA,
    ('_no_resistance', 'if s.w_norm > 0.0 and not s.w_max > 0.0:',
     'if s.w_norm > 0.0 and not s.w_max != 0.0:'): _OMEGA,
    ('paper_estimate', 'if rate > 0.0:', 'if rate != 0.0:'): _NORM,
    ('paper_estimate', 'if w_norm > 0.0:', 'if w_norm != 0.0:'): _NORM,
    ('paper_estimate', 'np.zeros(3), axis_tool)', 'np.zeros( 4), axis_tool)'): _LONGER,
    ('paper_estimate', 'w_max = 0.0', 'w_max = 1.0'): _INERTIA,
    ('stick_intent', 'stick = np.empty(6)', 'stick = np.empty( 7)'): _LONGER,
    ('mode_candidate', 'if size == 0.0:', 'if size <= 0.0:'): _NORM,
    ('parallel_ratio', _CONDITION, 'if na > 0.0 and nb > -1.0 and np.sum(a * b) >= '
     '(1.0 - 1e-12) * na * nb:'): _NB_ZERO,
    ('Governor._braked_stop', 'v_max=scale * v_norm if v_norm > 0.0 else math.nan,',
     'v_max=scale * v_norm if v_norm != 0.0 else math.nan,'): _NORM,
    ('paper_estimate', 'if i_base > 0.0 and i_payload > 0.0:',
     'if i_base > 0.0 and i_payload > -1.0:'): _INERTIA,
    ('paper_estimate', 'if w_max > 0.0:', 'if w_max != 0.0:'): _OMEGA,
    ('paper_estimate', 'w_max = 0.0', 'w_max = -1.0'): _INERTIA,
    ('mode_candidate', 'nominal = law.nominal_linear if part == 0 else law.nominal_angular',
     'nominal = law.nominal_linear if part <= 0 else law.nominal_angular'): _PART_ZERO,
    ('paper_estimate',
     'residual = math.sqrt(res) / math.sqrt(norm) if norm > 0.0 else math.inf',
     'residual = math.sqrt(res) / math.sqrt(norm) if norm > -1.0 else math.inf'
     ): _EMPTY_RESIDUAL,
    ('parallel_ratio', _CONDITION, 'if na != 0.0 and nb > 0.0 and np.sum(a * b) >= '
     '(1.0 - 1e-12) * na * nb:'): _NORM,
    ('cap_scale', 'if v_norm > 0.0 and max_linear / v_norm < scale:',
     'if v_norm != 0.0 and max_linear / v_norm < scale:'): _NORM,
    ('law_of', 'law = np.zeros(1, kernels.LAW)', 'law = np.zeros( 2, kernels.LAW)'): _LONGER,
    ('paper_estimate', 'if v_norm > 0.0:', 'if v_norm != 0.0:'): _NORM,
    ('paper_estimate', 'axis_base = np.zeros(3)', 'axis_base = np.zeros( 4)'): _LONGER,
    ('mode_candidate', 'return stick.copy(), stick.copy(), 0',
     'return stick.copy(), stick.copy(), 1'): _CLIP_BITS,
    ('_no_resistance', 'if s.v_norm > 0.0 and not s.v_max > 0.0:',
     'if s.v_norm > 0.0 and not s.v_max != 0.0:'): _SPEED,
    ('brake_vector', 'top = 0.0', 'top = -1.0'): _TOP,
    ('parallel_ratio', _CONDITION, 'if na > 0.0 and nb != 0.0 and np.sum(a * b) >= '
     '(1.0 - 1e-12) * na * nb:'): _NORM,
    ('JointStateMonitor._map',
     'self._index = None if self._missing or len(lookup) != len(names) else np.array(',
     'self._index = None if self._missing or len(lookup) < len(names) else np.array('): _UNIQUE,
    ('mode_candidate', 'if mode == CLIP:', 'if mode >= CLIP:'): _CLIP_LAST,
    ('Governor._step', 'if ratio > 0.0:', 'if ratio != 0.0:'): _RATIO_SIGN,
    ('mode_candidate', 'full |= 1 << part', 'full |= 1 + part'): _PART_BIT,
    ('parallel_ratio', _CONDITION, 'if na > 0.0 and nb >= 0.0 and np.sum(a * b) >= '
     '(1.0 - 1e-12) * na * nb:'): _NB_ZERO,
    ('Governor._braked_stop', "w_max=scale * w_norm if w_norm > 0.0 else math.nan), ''",
     "w_max=scale * w_norm if w_norm != 0.0 else math.nan), ''"): _NORM,
    ('_no_resistance', 'if s.v_norm > 0.0 and not s.v_max > 0.0:',
     'if s.v_norm != 0.0 and not s.v_max > 0.0:'): _NORM,
    ('cap_scale', 'if w_norm > 0.0 and max_angular / w_norm < scale:',
     'if w_norm != 0.0 and max_angular / w_norm < scale:'): _NORM,
    ('finish', 'ratio = math.sqrt(got) / math.sqrt(req) if req > 0.0 else 1.0',
     'ratio = math.sqrt(got) / math.sqrt(req) if req != 0.0 else 1.0'): _NORM,
    ('paper_scale', 'if not w_max > 0.0:', 'if not w_max != 0.0:'): _OMEGA,
    ('paper_estimate', 'if i_base > 0.0 and i_payload > 0.0:',
     'if i_base != 0.0 and i_payload > 0.0:'): _INERTIA,
    ('paper_estimate', 'if i_base > 0.0 and i_payload > 0.0:',
     'if i_base > 0.0 and i_payload != 0.0:'): _INERTIA,
    ('paper_estimate', 'total = 0.0', 'total = 1.0'): _RATE_SUM,
    ('paper_estimate', 'if v_max > 0.0:', 'if v_max >= 0.0:'): _NAN_EITHER,
    ('paper_estimate', 'prm = prm[0]', 'prm = prm[ -1]'): _ONE,
    ('Governor.allowed', "if cfg.estimator == 'braked_stop':",
     "if cfg.estimator <= 'braked_stop':"): _ESTIMATORS,
    ('_no_resistance', 'if s.w_norm > 0.0 and not s.w_max > 0.0:',
     'if s.w_norm != 0.0 and not s.w_max > 0.0:'): _NORM,
    ('zero', 'scale=0.0 if level == ERROR else 1.0)', 'scale=0.0 if level >= ERROR else 1.0)'):
        _ERROR_LAST,
    ('Governor._step', 'if first.scale <= 0.0:', 'if first.scale == 0.0:'): _SCALE,
    ('mode_candidate', 'elif size * nominal > top:', 'elif size * nominal >= top:'):
        _AT_EQUALITY,
    ('mode_candidate', 'return stick.copy(), stick.copy(), 0',
     'return stick.copy(), stick.copy(), -1'): _CLIP_BITS,
    ('paper_estimate',
     'residual = math.sqrt(res) / math.sqrt(norm) if norm > 0.0 else math.inf',
     'residual = math.sqrt(res) / math.sqrt(norm) if norm != 0.0 else math.inf'
     ): _NORM,
    ('paper_estimate', 'if v_max > 0.0:', 'if v_max != 0.0:'): _SPEED,
    ('paper_estimate', 'if w_max > 0.0:', 'if w_max > -1.0:'): _NAN_EITHER,
    ('Governor._settings', 'if self._settings_for is not self.config:',
     'if self._settings_for != self.config:'): _SETTINGS,
    ('Governor._step', 'if not kernels.norm_squared(intent) > 0.0:',
     'if not kernels.norm_squared(intent) != 0.0:'): _NORM,
    ('Governor._step', 'if not kernels.norm_squared(candidate) > 0.0:',
     'if not kernels.norm_squared(candidate) != 0.0:'): _NORM,
    ('Governor._step', 'if second.scale <= 0.0:', 'if second.scale == 0.0:'): _SCALE,
    ('Governor._step', "if self.config.mode == 'clip':",
     "if self.config.mode <= 'clip':"): _CLIP_NAME,
    ('brake_vector', 'n = qdot.shape[0]', 'n = qdot.shape[ -1]'): _ONE,
    ('paper_estimate',
     'residual = math.sqrt(res) / math.sqrt(norm) if norm > 0.0 else math.inf',
     'residual = math.sqrt(res) / math.sqrt(norm) if norm >= 0.0 else math.inf'
     ): _EMPTY_RESIDUAL,
    ('brake_vector', 'brake[i] = -torques[i] if qdot[i] > 0.0 else torques[i]',
     'brake[i] = -torques[i] if qdot[i] >= 0.0 else torques[i]'): _STILL,
    ('paper_estimate', 'total = 0.0', 'total = -1.0'): _RATE_SUM,
    ('paper_estimate', 'if v_max > 0.0:', 'if v_max > -1.0:'): _NAN_EITHER,
    ('paper_estimate', 'if w_max > 0.0:', 'if w_max >= 0.0:'): _NAN_EITHER,
    ('paper_estimate', 'axis_tool = np.zeros(3)', 'axis_tool = np.zeros( 4)'): _LONGER,
    ('paper_estimate', 'if i_base > 0.0 and i_payload > 0.0:',
     'if i_base > -1.0 and i_payload > 0.0:'): _INERTIA,
    ('paper_estimate', 'if i_base > 0.0 and i_payload > 0.0:',
     'if i_base > 0.0 or i_payload > 0.0:'): _INERTIA,
    ('paper_estimate', 'if i_base > 0.0 and i_payload > 0.0:',
     'if i_base > 0.0 and i_payload >= 0.0:'): _INERTIA,
    ('stick_intent', 'law = law[0]', 'law = law[ -1]'): _ONE,
    ('stick_intent', 'if law.mode == CLIP:', 'if law.mode >= CLIP:'): _CLIP_LAST,
    ('mode_candidate', 'law = law[0]', 'law = law[ -1]'): _ONE,
    ('mode_candidate', 'asked = np.zeros(6)', 'asked = np.zeros( 7)'): _LONGER,
    ('mode_candidate', 'if mode == PROPORTIONAL:', 'if mode <= PROPORTIONAL:'): _MODES,
    ('mode_candidate', 'if mode == FULL_DEFLECTION:', 'if mode >= FULL_DEFLECTION:'): _MODES,
    ('parallel_ratio', _CONDITION, 'if na > 0.0 and nb > 0.0 and np.sum(a * b) > '
     '(1.0 - 1e-12) * na * nb:'): _PARALLEL,
    ('delayed_speed', 'if unit_travel <= 0.0:', 'if unit_travel == 0.0:'):
        _NOT_NEGATIVE.format('stop_distance or stop_angle times a square'),
    ('delayed_speed', 'return math.inf if b <= 0.0 else limit / b',
     'return math.inf if b == 0.0 else limit / b'): _DELAY,
    ('paper_scale', 'if v_norm > 0.0:', 'if v_norm != 0.0:'): _NORM,
    ('paper_scale', 'if w_norm > 0.0:', 'if w_norm != 0.0:'): _NORM,
    ('paper_scale', 'if not v_max > 0.0:', 'if not v_max != 0.0:'): _SPEED,
}

# Survivors that this run cannot judge and no test kills, counted as not killed (they lower the
# score), with why.
UNJUDGED = {
    ('paper_estimate', 'if rate > 0.0:', 'if rate >= 0.0:'): _DIVIDE_BY_ZERO,
    ('paper_estimate', 'if rate > 0.0:', 'if rate > -1.0:'): _DIVIDE_BY_ZERO,
    ('Governor._step', "if not (second.binding == 'estimator' and second.scale <= 1.0):",
     "if not (second.binding == 'estimator' and second.scale < 1.0):"): _EXACTLY_VOUCHED,
}


def law_lines(path, names):
    """Return ``{line: name}`` for every line of the named functions and constants of a module."""
    with open(path) as stream:
        tree = ast.parse(stream.read())
    lines = {}
    wanted = set(names)

    def visit(body, prefix):
        for node in body:
            if isinstance(node, ast.ClassDef):
                visit(node.body, f'{prefix}{node.name}.')
                continue
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                name = prefix + node.name
            elif isinstance(node, ast.Assign) and len(node.targets) == 1 and \
                    isinstance(node.targets[0], ast.Name):
                name = prefix + node.targets[0].id
            else:
                continue
            if name in wanted:
                wanted.discard(name)
                for line in range(node.lineno, node.end_lineno + 1):
                    lines[line] = name

    visit(tree.body, '')
    if wanted:
        raise SystemExit(f'{path}: no {sorted(wanted)}')
    return lines


def law_lines_by_module():
    """Return :func:`law_lines` of each module of :data:`LAW`, by its absolute path."""
    return {os.path.join(REPO, p): law_lines(os.path.join(REPO, p), names)
            for p, names in LAW.items()}


def test_command(python):
    """Return the command that tests one mutant (cosmic-ray splits it as a shell would)."""
    return shlex.join([python, '-m', 'pytest', '-x', '-q', '-p', 'no:cacheprovider',
                       *(os.path.join(REPO, t) for t in TESTS), '-k', DESELECT])


def config_text(python, timeout):
    """Return the cosmic-ray configuration (TOML) of the run."""
    paths = ', '.join(json.dumps(os.path.join(REPO, p)) for p in LAW)
    return (f'[cosmic-ray]\nmodule-path = [{paths}]\ntimeout = {timeout}\n'
            f'excluded-modules = []\ntest-command = {json.dumps(test_command(python))}\n\n'
            '[cosmic-ray.distributor]\nname = "local"\n')


def changed_line(diff, sign):
    """Return the first line a mutant's diff removes (``-``) or adds (``+``), stripped."""
    return next(line[1:].strip() for line in diff.splitlines()
                if line.startswith(sign) and not line.startswith(sign * 3))


def skip_outside_the_law(session):
    """Mark every work item outside :data:`LAW` or of an excluded operator as skipped."""
    from cosmic_ray.work_db import use_db, WorkDB
    from cosmic_ray.work_item import WorkerOutcome, WorkResult

    lines = law_lines_by_module()
    excluded = re.compile('|'.join(EXCLUDED_OPERATORS))
    kept = 0
    with use_db(session, WorkDB.Mode.open) as db:
        skip = []
        for item in db.pending_work_items:
            spec = item.mutations[0]
            inside = lines[str(spec.module_path)].get(spec.start_pos[0])
            if inside is None or excluded.match(spec.operator_name):
                skip.append(item.job_id)
            else:
                kept += 1
        db.set_multiple_results(skip, WorkResult(output='outside the law or excluded operator',
                                                 worker_outcome=WorkerOutcome.SKIPPED))
    return kept


def summary(session):
    """Return the run's counts and survivors, each survivor with its diff and reason."""
    from cosmic_ray.work_db import use_db, WorkDB
    from cosmic_ray.work_item import TestOutcome, WorkerOutcome

    lines = law_lines_by_module()
    counts = {'mutants': 0, 'killed': 0, 'survived': 0, 'incompetent': 0, 'equivalent': 0,
              'unjudged': 0}
    survivors = []
    with use_db(session, WorkDB.Mode.open) as db:
        for item, result in db.completed_work_items:
            if result.worker_outcome == WorkerOutcome.SKIPPED:
                continue
            spec = item.mutations[0]
            counts['mutants'] += 1
            if result.test_outcome == TestOutcome.KILLED:
                counts['killed'] += 1
                continue
            if result.test_outcome != TestOutcome.SURVIVED:
                counts['incompetent'] += 1
                continue
            counts['survived'] += 1
            path = str(spec.module_path)
            function = lines[path][spec.start_pos[0]]
            original, mutated = changed_line(result.diff, '-'), changed_line(result.diff, '+')
            reason = EQUIVALENT.get((function, original, mutated))
            unjudged = UNJUDGED.get((function, original, mutated))
            counts['equivalent'] += reason is not None
            counts['unjudged'] += unjudged is not None
            survivors.append({'module': os.path.relpath(path, REPO), 'function': function,
                              'line': spec.start_pos[0], 'operator': spec.operator_name,
                              'source': original, 'mutated': mutated,
                              'equivalent': reason, 'unjudged': unjudged})
    survivors.sort(key=lambda s: (s['module'], s['line'], s['operator']))
    real = counts['mutants'] - counts['equivalent']
    counts['score'] = counts['killed'] / real if real else 1.0
    return counts, survivors


def run(cosmic_ray, config, args, env):
    """Run the unmutated tests, then every pending mutant; return both durations [s]."""
    start = time.monotonic()
    baseline = subprocess.run(shlex.split(test_command(args.python)), cwd=REPO, env=env,
                              capture_output=True, text=True, check=False)
    if baseline.returncode != 0:
        print(baseline.stdout + baseline.stderr)
        raise SystemExit('the tests fail on the unmutated source: no mutation run')
    baseline_s = time.monotonic() - start
    start = time.monotonic()
    subprocess.run([cosmic_ray, 'exec', config, args.session], cwd=REPO, env=env, check=True)
    return baseline_s, time.monotonic() - start


def main(argv=None):
    """Run the mutation run; exit 1 when a survivor is neither equivalent nor unjudged."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--python', default=os.path.join(REPO, '.venv', 'bin', 'python'),
                        help="the project's interpreter, which runs the tests")
    parser.add_argument('--session', default=os.path.join(tempfile.gettempdir(),
                                                          'rms_mutation.sqlite'),
                        help='the cosmic-ray session file (an existing one is resumed)')
    parser.add_argument('--out', default=os.path.join(REPO, 'bench', 'mutation.json'))
    parser.add_argument('--timeout', type=float, default=300.0,
                        help='seconds for one mutant before it counts as killed')
    parser.add_argument('--init-only', action='store_true',
                        help='make the session and count the mutants, run none')
    parser.add_argument('--retest-survivors', action='store_true',
                        help="forget an existing session's survivors, so that they are tested "
                        'again (after a test was added)')
    parser.add_argument('--report', action='store_true',
                        help="write and print an existing session's results, run nothing")
    args = parser.parse_args(argv)
    args.python = os.path.abspath(args.python)
    cosmic_ray = os.path.join(os.path.dirname(sys.executable), 'cosmic-ray')
    env = dict(os.environ, RMS_PYTHON_KERNELS='1', PYTHONPATH=REPO)
    os.environ.update(env)
    with tempfile.NamedTemporaryFile('w', suffix='.toml', delete=False) as stream:
        stream.write(config_text(args.python, args.timeout))
        config = stream.name
    try:
        if not os.path.exists(args.session):
            subprocess.run([cosmic_ray, 'init', config, args.session], check=True)
            print(f'{skip_outside_the_law(args.session)} mutants in the law', flush=True)
        if args.init_only:
            return 0
        if args.retest_survivors:
            with sqlite3.connect(args.session) as db:
                db.execute("DELETE FROM work_results WHERE test_outcome = 'SURVIVED'")
        baseline_s = seconds = math.nan
        if not args.report:
            baseline_s, seconds = run(cosmic_ray, config, args, env)
    finally:
        os.unlink(config)
    counts, survivors = summary(args.session)
    runs = []
    if os.path.exists(args.out) and (args.report or args.retest_survivors):
        with open(args.out) as stream:
            runs = json.load(stream).get('runs', [])
    if not args.report:
        runs.append({'retest_survivors': args.retest_survivors,
                     'baseline_s': round(baseline_s, 1), 'exec_s': round(seconds, 1)})
    doc = dict(counts, tool='cosmic-ray', law=LAW, excluded_operators=EXCLUDED_OPERATORS,
               tests=TESTS, deselected=DESELECT, runs=runs, survivors=survivors)
    with open(args.out, 'w') as stream:
        json.dump(doc, stream, indent=1)
        stream.write('\n')
    killed, mutants, equivalent = counts['killed'], counts['mutants'], counts['equivalent']
    print(f'{killed} of {mutants} mutants killed, {equivalent} survivors equivalent: '
          f"{100 * counts['score']:.1f} % of the others killed; runs: {runs}")
    for s in survivors:
        tag = '  [equivalent]' if s['equivalent'] else '  [unjudged]' if s['unjudged'] else ''
        print(f"{s['module']}:{s['line']} {s['function']} {s['operator']}{tag}\n"
              f"    - {s['source']}\n    + {s['mutated']}")
    return 0 if all(s['equivalent'] or s['unjudged'] for s in survivors) else 1


if __name__ == '__main__':
    sys.exit(main())
