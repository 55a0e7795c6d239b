"""
``rms_governor_demo``: replay the bundled SRMS 32K session through the governor and report.

Starts ``rate_governor`` (on the bag's time) and ``rms_bag_replay`` as separate processes,
records the governor's topics to ``OUTPUT/bag``, then writes ``OUTPUT/report.json`` and
``OUTPUT/plot.png`` and prints the report.

Layer: tools (command-line programs over the other layers).
"""

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
from typing import Dict, List, Optional, Sequence

from ..bags.report import analyse, format_report, load, plot
from ..core.resources import data_path
from ..ros.launch_support import replay_arguments


def executable(name: str) -> str:
    """Return the path of one of this package's executables (next to this Python first)."""
    here = os.path.join(os.path.dirname(sys.executable), name)
    found = here if os.path.exists(here) else shutil.which(name)
    if not found:
        raise FileNotFoundError(f'{name} is not installed')
    return found


def run_replay(bag: str, output: str, config: str, mode: str = '', rate: float = 1.0,
               params: Sequence[str] = (), timeout: Optional[float] = None,
               governor_log=None) -> Dict[str, object]:
    """
    Replay ``bag`` through a governor process, record to ``output``; return the report.

    The governor runs on the bag's time with TwistStamped commands (the bundled bags').

    :param bag: the bag to play
    :param output: the recorded bag (must not exist)
    :param config: the governor's parameter file
    :param mode: '' or a mode override
    :param rate: playback rate factor
    :param params: extra ``name:=value`` parameter overrides for the governor
    :param timeout: how long the replay may take [s] (default: generous)
    :param governor_log: a file for the governor's output (default: inherit)
    """
    argv = [executable('rate_governor'), '--ros-args', '--params-file', config,
            '-p', 'use_sim_time:=true', '-p', 'stamped:=true']
    if mode:
        argv += ['-p', f'mode:={mode}']
    for item in params:
        argv += ['-p', item]
    governor = subprocess.Popen(argv, stdout=governor_log, stderr=subprocess.STDOUT
                                if governor_log else None)
    try:
        replay = subprocess.run([executable('rms_bag_replay'),
                                 *replay_arguments(bag, output, str(rate))],
                                timeout=timeout, check=False)
        if replay.returncode != 0:
            raise RuntimeError(f'rms_bag_replay exited with {replay.returncode}')
    finally:
        governor.send_signal(signal.SIGINT)
        try:
            governor.wait(10)
        except subprocess.TimeoutExpired:
            governor.kill()
            governor.wait()
    return analyse(load(output))


def main(argv: Optional[List[str]] = None) -> int:
    """Run the demo."""
    parser = argparse.ArgumentParser(prog='rms_governor_demo', description=__doc__.split('\n')[1])
    parser.add_argument('--bag', default=data_path('bags', 'srms_32k_session'))
    parser.add_argument('--config', default=data_path('config', 'srms_32k.yaml'))
    parser.add_argument('--mode', default='', help="override the config file's mode")
    parser.add_argument('--rate', type=float, default=1.0)
    parser.add_argument('--output', default='demo_output', help='replaced if it exists')
    args = parser.parse_args(argv)
    if os.path.exists(args.output):
        shutil.rmtree(args.output)
    os.makedirs(args.output)
    bag = os.path.join(args.output, 'bag')
    print(f'replaying {args.bag} through rate_governor ({args.config}) at rate {args.rate:g}',
          flush=True)
    try:
        with open(os.path.join(args.output, 'governor.log'), 'w') as log:
            report = run_replay(args.bag, bag, args.config, args.mode, args.rate,
                                governor_log=log)
    except (RuntimeError, FileNotFoundError) as err:
        print(f'rms_governor_demo: {err}', file=sys.stderr)
        return 1
    with open(os.path.join(args.output, 'report.json'), 'w', encoding='utf-8') as stream:
        json.dump(report, stream, indent=1)
    plot(load(bag), os.path.join(args.output, 'plot.png'),
         title=f'rate governor, SRMS 32K session: {os.path.basename(args.bag)}')
    print(format_report(report))
    print(f'wrote {bag}, {args.output}/report.json, {args.output}/plot.png, '
          f'{args.output}/governor.log')
    return 0 if report['above_safe'] == 0 else 3


if __name__ == '__main__':
    sys.exit(main())
