"""
Where a campaign's runs are made and kept: in this process or on Dask, and in a JSONL file.

- ``execute`` runs a list of ``(index, case)`` tasks, in this process (``jobs`` 1) or on
  ``dask.distributed``: an embedded ``LocalCluster`` of ``jobs`` worker processes with one
  thread each, or the cluster of an existing scheduler. Each result goes to a callback in this
  process as soon as it is finished, in whatever order the runs finish. At most a few runs per
  worker thread are queued at the scheduler at a time, so a campaign of any length holds few
  futures and its results go to the file while it runs.
- ``ResultsFile`` keeps one line per finished run with the campaign's identity (a hash of the
  arguments that determine the results). Reopened, it gives the runs already made, ignores a
  last line cut short (a process killed while writing it) and refuses a file of another
  campaign; ``locked`` holds an exclusive ``flock`` on it for the whole campaign.

Layer: sim.
"""

import contextlib
import fcntl
import hashlib
import json
import logging
import os
import signal
import sys
import threading
import time
from typing import Callable, Dict, Optional, Sequence, Tuple

Task = Tuple[int, Dict[str, object]]


class CampaignError(Exception):
    """A results file or a scheduler that the campaign cannot use; the message says why."""


class RunFailed(CampaignError):
    """
    A run raised: in this process or on a Dask worker.

    :param index: the run's index
    :param where: ``in this process`` or ``on a Dask worker``
    :param error: what it raised
    """

    def __init__(self, index: int, where: str, error: BaseException):
        super().__init__(f'run {index} failed {where}: {error!r}')
        self.index, self.where, self.error = index, where, error


def campaign_id(identity: Dict[str, object]) -> str:
    """
    Return the campaign's identity hash.

    :param identity: the arguments that determine the results (JSON-serializable)
    :returns: the first 16 hex digits of the SHA-256 of their canonical JSON
    """
    text = json.dumps(identity, sort_keys=True, separators=(',', ':'))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


class ResultsFile:
    """
    A campaign's JSONL results file: one finished run per line.

    Each line is the run's result with ``index`` (its place in the campaign), ``run`` (its
    name, e.g. ``random-93``), ``campaign`` (the identity hash) and ``campaign_args`` (the
    arguments hashed).

    :param path: the file; created on the first run appended
    :param identity: the arguments that determine the campaign's results
    :param names: the run names of the campaign, by index (checked against the file)
    """

    def __init__(self, path: str, identity: Dict[str, object], names: Sequence[str]):
        self.path = path
        self.identity = dict(identity)
        self.campaign = campaign_id(identity)
        self.names = list(names)
        self.dropped_partial = False

    @contextlib.contextmanager
    def locked(self):
        """
        Hold an exclusive lock (``flock``) on the file while the block runs; create it if needed.

        The lock is advisory and taken without waiting: two campaigns never append to one file.

        :raises CampaignError: another process holds the lock
        """
        with open(self.path, 'a') as stream:
            try:
                fcntl.flock(stream.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                raise CampaignError(f'{self.path} is in use: another rms_brake_sim holds its '
                                    'lock (one campaign at a time per results file; wait for '
                                    'it or give another --results file)') from None
            try:
                yield self
            finally:
                fcntl.flock(stream.fileno(), fcntl.LOCK_UN)

    def load(self) -> Dict[int, Dict[str, object]]:
        """
        Return the runs in the file by index, after cutting off a partially written last line.

        :raises CampaignError: a line of another campaign, an unreadable complete line, or a
            run whose index or name is not this campaign's
        """
        if not os.path.exists(self.path):
            return {}
        with open(self.path, 'rb') as stream:
            data = stream.read()
        parts = data.split(b'\n')
        if parts[-1]:
            # no newline at the end: the last line was being written when the process died
            self._truncate(len(data) - len(parts[-1]))
            self.dropped_partial = True
        runs: Dict[int, Dict[str, object]] = {}
        for number, raw in enumerate(parts[:-1], start=1):
            if not raw.strip():
                continue
            try:
                run = json.loads(raw)
            except ValueError as err:
                raise CampaignError(f'{self.path}:{number}: not a JSON line ({err}); '
                                    'the file is damaged') from None
            self._check(run, number)
            runs.setdefault(int(run['index']), run)
        return runs

    def _check(self, run: Dict[str, object], number: int) -> None:
        if not isinstance(run, dict) or 'campaign' not in run or 'index' not in run:
            raise CampaignError(f'{self.path}:{number}: not a run of rms_brake_sim')
        if run['campaign'] != self.campaign:
            theirs = json.dumps(run.get('campaign_args'), sort_keys=True)
            ours = json.dumps(self.identity, sort_keys=True)
            other = run.get('campaign_args')
            differ = sorted(k for k in set(self.identity) | set(other or {})
                            if not isinstance(other, dict) or other.get(k) != self.identity.get(k))
            raise CampaignError(
                f'{self.path} holds runs of another campaign ({run["campaign"]}: {theirs}); '
                f'this command is campaign {self.campaign} ({ours}); they differ in '
                f'{", ".join(differ) or "their hash"}. Give another --results file, or the '
                "same arguments, package version and inputs (config and URDF) as the file's")
        index = run['index']
        if not isinstance(index, int) or not 0 <= index < len(self.names) or \
                run.get('run') != self.names[index]:
            raise CampaignError(f'{self.path}:{number}: run {run.get("run")!r} at index '
                                f'{index!r} is not in this campaign')

    def _truncate(self, size: int) -> None:
        with open(self.path, 'r+b') as stream:
            stream.truncate(size)

    def append(self, run: Dict[str, object]) -> None:
        """Append one finished run (with its identity fields) as one line, flushed."""
        with open(self.path, 'a', encoding='utf-8') as stream:
            stream.write(json.dumps(run, separators=(',', ':')) + '\n')
            stream.flush()


def _progress(total: int, show: bool):
    from tqdm import tqdm
    return tqdm(total=total, unit='run', file=sys.stderr, disable=not show, dynamic_ncols=True,
                smoothing=0.05)


@contextlib.contextmanager
def dask_client(jobs: int, scheduler: Optional[str]):
    """
    Yield a ``dask.distributed`` client and a description of its cluster.

    :param jobs: worker processes of the embedded ``LocalCluster`` (one thread each)
    :param scheduler: an existing scheduler's address (``tcp://HOST:PORT``); None: embedded
    :raises CampaignError: the scheduler cannot be reached
    """
    from dask.distributed import Client, LocalCluster
    with contextlib.ExitStack() as stack:
        if scheduler:
            try:
                client = stack.enter_context(Client(scheduler, timeout='20s'))
            except (OSError, TimeoutError) as err:
                raise CampaignError(f'cannot reach the Dask scheduler {scheduler}: {err}') \
                    from None
            engine = f'scheduler {scheduler}'
        else:
            # The worker processes start with SIGINT ignored (an ignored signal stays ignored
            # across exec, and Python and asyncio then install no handler of their own): a
            # Ctrl-C on the terminal reaches the whole process group, and the workers leave it
            # to this process, which closes the cluster in order. The scheduler's HTTP routes
            # go to a free port (with None it still takes 8787, and a second campaign warns).
            main = threading.current_thread() is threading.main_thread()
            previous = signal.signal(signal.SIGINT, signal.SIG_IGN) if main else None
            try:
                cluster = stack.enter_context(LocalCluster(
                    n_workers=jobs, threads_per_worker=1, processes=True,
                    dashboard_address='127.0.0.1:0', silence_logs=logging.ERROR))
            finally:
                if main:
                    signal.signal(signal.SIGINT, previous)
            client = stack.enter_context(Client(cluster))
            from .dask_quiet import QuietHeartbeatAtClose
            client.register_plugin(QuietHeartbeatAtClose())
            engine = 'local Dask cluster'
        yield client, engine


def execute(tasks: Sequence[Task], function: Callable, on_result: Callable,
            jobs: int = 1, scheduler: Optional[str] = None, progress: bool = False,
            worker_check: Optional[Callable] = None,
            worker_stats: Optional[Callable] = None, tag: str = 'run') -> Dict[str, object]:
    """
    Run ``function(case)`` for every task and hand each result to ``on_result(index, result)``.

    :param tasks: ``(index, case)`` pairs
    :param function: an importable module-level function (Dask pickles it by reference)
    :param on_result: called in this process as each run finishes
    :param jobs: 1 (and no ``scheduler``): one after the other in this process; more: that
        many ``LocalCluster`` worker processes
    :param scheduler: the address of an existing Dask scheduler (``jobs`` is then unused)
    :param progress: show a progress bar (rate, time left) on stderr
    :param worker_check: called once on every worker before the runs; returns what must equal
        its value here (e.g. the package version)
    :param worker_stats: called on every worker after the runs; its results are returned
    :param tag: the Dask task keys' prefix (unique per campaign)
    :raises RunFailed: a run raised (the runs after it are not made; those handed to
        ``on_result`` before stay)
    :returns: ``engine``, ``workers``, ``ran``, ``wall_seconds`` and, on Dask,
        ``worker_stats`` by worker address
    """
    started = time.perf_counter()
    info: Dict[str, object] = {'engine': 'serial', 'workers': 0, 'ran': 0}
    with _progress(len(tasks), progress) as bar:
        if not tasks:
            info['engine'] = 'none (nothing to run)'
        elif jobs <= 1 and not scheduler:
            for index, case in tasks:
                try:
                    result = function(case)
                except Exception as err:  # as on Dask: the campaign stops, its file kept
                    raise RunFailed(index, 'in this process', err) from err
                on_result(index, result)
                info['ran'] += 1
                bar.update()
        else:
            with dask_client(jobs, scheduler) as (client, engine):
                info.update(_run_on_dask(client, tasks, function, on_result, bar, worker_check,
                                         worker_stats, tag))
                info['engine'] = engine
    info['wall_seconds'] = time.perf_counter() - started
    return info


def _run_on_dask(client, tasks: Sequence[Task], function: Callable, on_result: Callable, bar,
                 worker_check: Optional[Callable], worker_stats: Optional[Callable],
                 tag: str) -> Dict[str, object]:
    from dask.distributed import as_completed
    if client.scheduler_info().get('workers') == {}:
        try:
            client.wait_for_workers(1, timeout=60)
        except TimeoutError:
            raise CampaignError('the Dask scheduler has had no worker for 60 s') from None
    if worker_check is not None:
        expected = worker_check()
        try:
            found = client.run(worker_check)
        except Exception as err:  # a worker that cannot even unpickle the check
            raise CampaignError(f'a Dask worker cannot run the campaign: {err!r}') from None
        wrong = {address: value for address, value in found.items() if value != expected}
        if wrong:
            raise CampaignError(f'Dask workers with another rms_rate_governor ({expected} '
                                f'here): {wrong}')
    threads = sum(w.get('nthreads', 1) for w in client.scheduler_info()['workers'].values())
    window = max(4, 2 * threads)
    pending = iter(tasks)
    indices: Dict[str, int] = {}
    done = as_completed()

    def submit() -> None:
        for index, case in pending:
            future = client.submit(function, case, key=f'{tag}-{index}', pure=False)
            indices[future.key] = index
            done.add(future)
            return

    for _ in range(window):
        submit()
    ran = 0
    for future in done:
        index = indices.pop(future.key)
        try:
            result = future.result()
        except Exception as err:
            raise RunFailed(index, 'on a Dask worker', err) from err
        future.release()
        submit()
        on_result(index, result)
        ran += 1
        bar.update()
    info: Dict[str, object] = {'ran': ran, 'workers': len(client.scheduler_info()['workers'])}
    if worker_stats is not None:
        info['worker_stats'] = client.run(worker_stats)
    return info
