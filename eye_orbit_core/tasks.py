"""Independent heavy runs (reduced-model training trajectories, held-out checks, main sequences,
sweeps) as tasks on Dask distributed.

By default a LocalCluster on this machine (worker processes with one thread each, BLAS and
numba pinned to one thread, so two workers use two cores without oversubscription); with
``scheduler`` (or $DASK_SCHEDULER_ADDRESS) an existing cluster, for users who outgrow one machine.
Each finished case is written to ``store/<key>.pkl`` as it arrives, so a killed run resumes where
it stopped, and a case's result does not depend on which worker ran it or how many there were.
"""
import logging
import os
import pickle
from pathlib import Path

__all__ = ["Cluster", "connect", "run_cases", "SCHEDULER_ENV"]

SCHEDULER_ENV = "DASK_SCHEDULER_ADDRESS"
HEARTBEAT_S = 2.0  # s: progress is called at least this often while cases run
# what each worker process inherits: one thread for BLAS, OpenMP and numba's parallel kernels
WORKER_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
              "NUMBA_NUM_THREADS": "1"}


def connect(scheduler=None, workers=None):
    """A dask.distributed Client: to `scheduler` (or $DASK_SCHEDULER_ADDRESS) if given, else to a
    new LocalCluster of `workers` processes (default: the number of cores) with one thread each."""
    from distributed import Client, LocalCluster
    address = scheduler or os.environ.get(SCHEDULER_ENV)
    if address:
        try:
            return Client(address, timeout="20s")
        except OSError as e:
            raise ConnectionError(f"cannot reach the Dask scheduler at {address!r}: {e}") from None
    n = int(workers or os.cpu_count() or 1)
    if n < 1:
        raise ValueError(f"workers must be at least 1, got {n}")
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None,
                           env=WORKER_ENV, silence_logs=logging.ERROR)
    return Client(cluster)


class Cluster:
    """The Dask client of a command, connected on first need: a re-run whose cases are all in
    its store runs no FE and starts no cluster."""

    def __init__(self, scheduler=None, workers=None, client=None):
        self.scheduler, self.workers, self._client, self._own = scheduler, workers, client, False

    def client(self):
        if self._client is None:
            self._client, self._own = connect(self.scheduler, self.workers), True
        return self._client

    def close(self):
        if self._own:
            cluster = getattr(self._client, "cluster", None)
            self._client.close()
            if cluster is not None:
                cluster.close()
            self._client, self._own = None, False


def _path(store, key):
    if not key or "/" in key or key.startswith("."):
        raise ValueError(f"case key {key!r} is not a plain file name")
    return Path(store) / f"{key}.pkl"


def _save(path, result):
    tmp = path.with_suffix(".tmp")
    with open(tmp, "wb") as f:
        pickle.dump(result, f, protocol=pickle.HIGHEST_PROTOCOL)
    os.replace(tmp, path)  # a killed writer leaves no half-written case behind


def is_stored(store, key):
    """Whether a case has finished (its file is in the store), without reading it."""
    return _path(store, key).is_file()


def load_case(store, key):
    """The stored result of one case (None if it has not finished)."""
    path = _path(store, key)
    if not path.is_file():
        return None
    with open(path, "rb") as f:
        return pickle.load(f)


def _call(fn, kwargs):
    """One case on a worker (kwargs passed whole, so no case argument meets submit()'s own)."""
    return fn(**kwargs)


def run_cases(fn, cases, store, scheduler=None, workers=None, progress=None, client=None):
    """Run fn(**kwargs) for each (key, kwargs) of `cases` (a dict) as Dask tasks; return {key: result}.

    Cases already in `store` are loaded, not run again. Results are written one file each as they
    finish (any order); the returned dict is in the order of `cases`. progress(done, total) is
    called as cases finish and every HEARTBEAT_S s between. A failing case raises after the
    cases finished so far are stored."""
    from distributed import wait
    store = Path(store)
    store.mkdir(parents=True, exist_ok=True)
    results = {k: load_case(store, k) for k in cases}
    todo = [k for k, r in results.items() if r is None]
    total = len(cases)
    if progress:
        progress(total - len(todo), total)
    if todo:
        own = client is None
        client = client or connect(scheduler, workers)
        try:
            futures = {client.submit(_call, fn, cases[k], key=f"{getattr(fn, '__name__', 'case')}-{k}",
                                     pure=False): k for k in todo}
            done, pending = total - len(todo), set(futures)
            while pending:
                try:
                    finished, pending = wait(pending, timeout=HEARTBEAT_S, return_when="FIRST_COMPLETED")
                except TimeoutError:  # nothing finished within HEARTBEAT_S
                    finished = ()
                for fut in sorted(finished, key=lambda f: f.status == "error"):  # the good ones stored first
                    k = futures[fut]
                    result = fut.result()  # re-raises a case's exception here
                    _save(_path(store, k), result)
                    results[k] = result
                    done += 1
                if progress:  # also when nothing finished: a case can take minutes, the bar's clock goes on
                    progress(done, total)
        finally:
            if own:
                cluster = getattr(client, "cluster", None)
                client.close()
                if cluster is not None:
                    cluster.close()
    return {k: results[k] for k in cases}
