"""
SIGINT and SIGTERM for the package's ROS processes: exit 0, promptly, from any moment.

Two defaults make a signal dangerous to these processes, and both are replaced here.

- **rclpy's handlers** (the default of ``rclpy.init``) shut every context down from a thread of
  rclpy's own the instant a signal comes, while the main thread may be building a wait set (it
  fails: "the given context is not valid"), taking a message or destroying the node.
- **Python's KeyboardInterrupt** is raised at whatever bytecode runs next, and that can be
  Python code that numba's compiled wrapper calls without checking for an error: boxing a
  namedtuple result unpickles its class, and when that raises, the wrapper calls a NULL pointer.
  A core dump of a governor killed by SIGSEGV 0.07 s after SIGINT shows exactly this
  (``_PyObject_Call(callable=NULL)`` from ``cpython::...stop_kernel::braked_stop``); before
  these handlers, 2 of 15 governors signalled under load on a 2-core machine died so.

So these processes take the signals themselves (:func:`install`) and initialise rclpy without
its handlers (:func:`init`). What a signal does depends on the phase it comes in:

- ``imports`` (from :func:`install` until :func:`imported`): it raises :class:`Interrupted`
  at once, unless numba's Python code is running (a SIGALRM then looks again every
  :data:`RETRY` until it is not);
- ``start-up`` (building the node, loading and warming the kernels): it is recorded, and the
  start-up looks for it between its steps (:func:`check`, :func:`requested`);
- ``spinning`` (:func:`spin`): it is recorded; the spin waits at most :data:`POLL` at a time
  and ends at the next wake-up, after the callback in progress, if any;
- ``stopping`` (:func:`stopping`: the node being destroyed): it is recorded.

Then the main thread alone destroys the node and shuts rclpy down, and the process exits 0.
Nothing here imports rclpy at module level, so a process can take the signals before its heavy
imports.

Layer: ros.
"""

import os
import signal
import sys
from typing import List

# The longest a spin waits before it looks for a signal [s]: a signal is taken between two
# waits, so this bounds the time from the signal to the end of spinning (plus the callback in
# progress).
POLL = 0.05
SIGNALS = (signal.SIGINT, signal.SIGTERM)
# How soon a signal deferred during the imports (numba's code was running) is looked at again [s]
RETRY = 0.01
PHASES = ('imports', 'start-up', 'spinning', 'stopping')

_received: List[int] = []
_phase = ['imports']


class Interrupted(Exception):
    """A signal came before the node spun: the start-up ends."""


def _in_numba(frame) -> bool:
    """Return whether ``frame`` or one of its callers is numba's Python code."""
    numba = sys.modules.get('numba')
    if numba is None or not getattr(numba, '__file__', None):
        return False
    root = os.path.dirname(numba.__file__) + os.sep
    while frame is not None:
        if frame.f_code.co_filename.startswith(root):
            return True
        frame = frame.f_back
    return False


def _handler(signum, frame) -> None:
    if signum != signal.SIGALRM:
        _received.append(signum)
    if _phase[0] == 'imports' and _received:
        if _in_numba(frame):
            # look again in RETRY, when numba's code has most likely returned
            signal.setitimer(signal.ITIMER_REAL, RETRY)
            return
        raise Interrupted(signal.Signals(_received[0]).name)


def install() -> None:
    """Take SIGINT and SIGTERM from now on, in the ``imports`` phase."""
    _received.clear()
    _phase[0] = 'imports'
    for signum in SIGNALS + (signal.SIGALRM,):
        signal.signal(signum, _handler)


def installed() -> bool:
    """Return whether this module takes SIGINT and SIGTERM."""
    return all(signal.getsignal(signum) is _handler for signum in SIGNALS)


def phase() -> str:
    """Return the phase a signal would come in."""
    return _phase[0]


def imported() -> None:
    """Enter the ``start-up`` phase: a signal is recorded, and :func:`check` acts on it."""
    _phase[0] = 'start-up'


def stopping() -> None:
    """Enter the ``stopping`` phase: a signal is recorded and interrupts nothing."""
    _phase[0] = 'stopping'


def received() -> List[str]:
    """Return the names of the signals received since :func:`install`."""
    return [signal.Signals(s).name for s in _received]


def requested() -> bool:
    """Return whether a signal has come (the process is asked to stop)."""
    return bool(_received)


def check() -> None:
    """Raise :class:`Interrupted` if a signal has come: a point where the start-up can end."""
    if _received:
        raise Interrupted(signal.Signals(_received[0]).name)


def takes_signals(pid: int) -> bool:
    """
    Return whether process ``pid`` catches SIGINT and SIGTERM (its ``SigCgt`` in /proc).

    The interpreter catches SIGINT from its first instant (KeyboardInterrupt) and SIGTERM only
    once a program of its takes it: for these processes, once :func:`install` has run.
    """
    wanted = (1 << (signal.SIGINT - 1)) | (1 << (signal.SIGTERM - 1))
    try:
        with open(f'/proc/{pid}/status', encoding='ascii') as stream:
            for line in stream:
                if line.startswith('SigCgt:'):
                    return int(line.split()[1], 16) & wanted == wanted
    except OSError:
        pass
    return False


def init(args=None, context=None) -> None:
    """Initialise rclpy without its signal handlers (these processes take the signals)."""
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    rclpy.init(args=args, context=context, signal_handler_options=SignalHandlerOptions.NO)


def spin(node, poll: float = POLL, until=None) -> None:
    """
    Spin ``node`` until a signal comes, its context is shut down or ``until()`` is true.

    A signal during the spin is taken between two waits, so at most ``poll`` after it (plus the
    callback in progress), spinning ends and the caller tears the node down alone.
    """
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

    _phase[0] = 'spinning'
    executor = SingleThreadedExecutor(context=node.context)
    executor.add_node(node)
    try:
        while not _received and node.context.ok() and not (until and until()):
            executor.spin_once(timeout_sec=poll)
    except ExternalShutdownException:
        pass
    finally:
        stopping()
        executor.remove_node(node)
        executor.shutdown(timeout_sec=0.0)
