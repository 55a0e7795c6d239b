"""
How late this machine wakes from a 5 ms sleep: the reason ``rms_bag_replay`` shifts schedules.

Usage: ``python3 bench/sleep_jitter.py [--seconds 20]``. Prints the count of wake-ups more than
20 ms late and the ten latest, in seconds.
"""

import argparse
import time


def main(argv=None):
    """Run the measurement."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    parser.add_argument('--seconds', type=float, default=20.0)
    args = parser.parse_args(argv)
    late = []
    end = time.monotonic() + args.seconds
    while time.monotonic() < end:
        start = time.monotonic()
        time.sleep(0.005)
        over = time.monotonic() - start - 0.005
        if over > 0.02:
            late.append(round(over, 3))
    print(f'{len(late)} wake-ups over 20 ms late in {args.seconds:g} s; latest: '
          f'{sorted(late)[-10:]}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
