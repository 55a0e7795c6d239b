"""
The ``rate_governor`` executable: SIGINT and SIGTERM taken first, then the node's imports.

The node's module imports numpy, numba, pinocchio and rclpy, seconds of start-up on a busy
machine. The signals are taken before them (:mod:`.signals`), so Ctrl-C at any moment of the
start-up ends the process with exit 0 instead of a traceback.

Layer: ros.
"""

import gc
import sys

from . import signals


def main(args=None) -> int:
    """Take the signals, import the node and run it."""
    def body():
        from .node import main as node_main
        return node_main(args)

    def interrupted():
        print(f'rate_governor: {signals.received()[0]} during start-up: stopping',
              file=sys.stderr)
        # the interpreter's exit would walk the heap (node.main says why)
        gc.freeze()

    return signals.run(body, 'rate_governor', on_interrupt=interrupted)


if __name__ == '__main__':
    sys.exit(main())
