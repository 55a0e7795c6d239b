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
  these handlers, 2 of 13 governors signalled under load on a 2-core machine died so.

So these processes take the signals themselves (:func:`install`) and initialise rclpy without
its handlers (:func:`init`). What a signal does depends on the phase it comes in:

- ``start-up`` (from :func:`install` until the node spins: the imports, the model, loading and
  warming the compiled kernels, DDS entities): it raises :class:`Interrupted` at once, unless
  the Python code running is code that a compiled kernel's wrapper called (:func:`_unchecked`);
  then a SIGALRM looks again every :data:`RETRY` until it is not. Where Python ignores an
  exception (a weakref callback), it would be lost: it is raised again every :data:`RERAISE`
  until the start-up has ended. With a ``deadline`` (the executables give
  :data:`START_UP_DEADLINE`), a start-up still going that long after a signal ends the process
  with exit 0;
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
import threading
import time
from typing import List, Optional

# The longest a spin waits before it looks for a signal [s]: a signal is taken between two
# waits, so this bounds the time from the signal to the end of spinning (plus the callback in
# progress).
POLL = 0.05
SIGNALS = (signal.SIGINT, signal.SIGTERM)
# How soon a signal that came while a kernel's wrapper ran Python code is looked at again [s]
RETRY = 0.01
# How often an Interrupted of the start-up is raised again until the start-up has ended [s]
RERAISE = 0.2
# The longest a start-up goes on after a signal before the process ends at once [s]; the
# executables pass it to install(). 1 s, so that with the exit itself a signalled start-up ends
# within 2 s.
START_UP_DEADLINE = 1.0
PHASES = ('start-up', 'spinning', 'stopping')

_received: List[int] = []
_phase = ['start-up']
_SERIALIZE = os.path.join('numba', 'core', 'serialize.py')


class Interrupted(Exception):
    """A signal came before the node spun: the start-up ends."""


def _unchecked(frame) -> bool:
    """
    Return whether ``frame`` runs Python code whose errors a compiled kernel's wrapper ignores.

    Boxing a namedtuple result, numba's wrapper unpickles the class
    (``numba.core.serialize._numba_unpickle``, and what that calls) and calls it without
    checking for NULL. The class's ``__new__`` (built by ``eval``: ``<string>``) is counted too,
    as any code so built: looking again 10 ms later costs nothing. numba's other Python code
    (compiling, loading its cache) is called with errors checked and may be interrupted.
    """
    if frame is not None and frame.f_code.co_filename == '<string>':
        return True
    while frame is not None:
        code = frame.f_code
        if code.co_name == '_numba_unpickle' and code.co_filename.endswith(_SERIALIZE):
            return True
        frame = frame.f_back
    return False


def _handler(signum, frame) -> None:
    if signum != signal.SIGALRM:
        _received.append(signum)
    if _phase[0] == 'start-up' and _received:
        if _unchecked(frame):
            # look again in RETRY, once the wrapper's call has most likely returned
            signal.setitimer(signal.ITIMER_REAL, RETRY)
            return
        # Raised where Python ignores exceptions (a weakref callback of importlib's module
        # locks swallowed one: the start-up went on to spin), it would be lost; so it is
        # raised again every RERAISE until the start-up has ended (stopping() cancels it).
        signal.setitimer(signal.ITIMER_REAL, RERAISE)
        raise Interrupted(signal.Signals(_received[0]).name)


def install(deadline: Optional[float] = None, name: str = '') -> None:
    """
    Take SIGINT and SIGTERM from now on, in the ``start-up`` phase.

    :param deadline: when given, a start-up still going ``deadline`` seconds after a signal
        ends the process at once with exit 0 (:func:`_watch`). The Python handler runs only
        between two bytecodes, so a signal that comes while the start-up is in a long call
        (loading a compiled kernel from its cache: over a second on a loaded 2-core machine)
        is acted on only when that call returns. A thread sees the signal at once, through the
        interpreter's wakeup fd, and keeps the deadline.
    :param name: the process's name in the deadline's message
    """
    _received.clear()
    _phase[0] = 'start-up'
    if deadline is not None:
        # the watch first: a signal taken by the handlers below finds it running
        read, write = os.pipe()
        os.set_blocking(write, False)
        threading.Thread(target=_watch, args=(read, deadline, name), daemon=True,
                         name='start-up deadline').start()
        signal.set_wakeup_fd(write, warn_on_full_buffer=False)
    for signum in SIGNALS + (signal.SIGALRM,):
        signal.signal(signum, _handler)


def _watch(read: int, deadline: float, name: str) -> None:
    """End the process once a start-up is still going ``deadline`` after a signal."""
    while True:
        got = os.read(read, 16)
        signums = [s for s in got if s in SIGNALS]
        if not signums or _phase[0] != 'start-up':
            if _phase[0] != 'start-up':
                return
            continue
        time.sleep(deadline)
        if _phase[0] == 'start-up':
            sys.stderr.write(f'{name}: {signal.Signals(signums[0]).name} during start-up, which '
                             f'had not ended {deadline:g} s after it: exit now\n')
            sys.stderr.flush()
            sys.stdout.flush()
            os._exit(0)
        return


def installed() -> bool:
    """Return whether this module takes SIGINT and SIGTERM."""
    return all(signal.getsignal(signum) is _handler for signum in SIGNALS)


def phase() -> str:
    """Return the phase a signal would come in."""
    return _phase[0]


def stopping() -> None:
    """Enter the ``stopping`` phase: a signal is recorded and interrupts nothing."""
    _phase[0] = 'stopping'
    # no SIGALRM of a look again left to come when the interpreter has given the signals back
    signal.setitimer(signal.ITIMER_REAL, 0.0)


def received() -> List[str]:
    """Return the names of the signals received since :func:`install`."""
    return [signal.Signals(s).name for s in _received]


def requested() -> bool:
    """Return whether a signal has come (the process is asked to stop)."""
    return bool(_received)


def caused(err: BaseException) -> bool:
    """
    Return whether ``err`` ended the start-up because of a signal.

    That is :class:`Interrupted`, or any error raised while the start-up was taking a signal:
    C code that gets the Interrupted from Python code it calls may raise its own error instead
    (numpy's C extension, interrupted while it imports ``datetime``, raises ImportError).
    """
    return isinstance(err, Interrupted) or (_phase[0] == 'start-up' and bool(_received))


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


def run(body, name: str, on_interrupt=None) -> int:
    """
    Run a process's ``body()`` with the signals taken from now on; return its exit code.

    :func:`install` with :data:`START_UP_DEADLINE`, then ``body()``. A start-up that a signal
    ends (:func:`caused`) returns 0, after ``on_interrupt()`` when given; any other error goes
    out.
    """
    try:
        install(deadline=START_UP_DEADLINE, name=name)
        return body()
    except Exception as err:  # what a signal interrupts can raise anything
        interrupted = caused(err)
        stopping()
        if not interrupted:
            raise
        if on_interrupt is not None:
            on_interrupt()
        return 0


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
