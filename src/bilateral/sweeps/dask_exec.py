"""The Dask executor: a local cluster of worker processes, or an existing scheduler.

Each worker runs whole chunks (:func:`bilateral.sweeps.chunk.run_chunk`) in a
single Dask thread; numba's own threads get the worker's share of the cores. At
most ``IN_FLIGHT_PER_THREAD`` chunks per worker thread are queued at a time, so
the scheduler holds a bounded number of tasks whatever the sweep's size and a
result is written soon after it is computed.
"""

from __future__ import annotations

import os
from collections.abc import Iterator, Sequence

from ..errors import ConfigError
from .chunk import run_chunk, warm
from .plan import Plan

IN_FLIGHT_PER_THREAD = 2


class DaskExecutor:
    """Run chunks on Dask: ``client`` given, ``workers`` (a local cluster) or ``scheduler``."""

    def __init__(self, client=None, workers: int | None = None, scheduler: str | None = None,
                 connect_timeout_s: float = 10.0):
        given = sum(x is not None for x in (client, workers, scheduler))
        if given != 1:
            raise ConfigError("--workers", "give one of client, --workers N, --scheduler ADDR",
                              "one of them")
        if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int)
                                    or workers < 1):
            raise ConfigError("--workers", f"{workers!r}", "an integer >= 1")
        self.client, self.workers, self.scheduler = client, workers, scheduler
        self.timeout = connect_timeout_s
        self._own_client = self._cluster = None

    def __enter__(self):
        try:
            from distributed import Client, LocalCluster
        except ImportError:
            raise ConfigError("--workers", "needs dask and distributed",
                              'pip install "bilateral[sweep]"') from None
        if self.workers is not None:
            threads = max(1, (os.cpu_count() or 1) // self.workers)
            self._cluster = LocalCluster(n_workers=self.workers, threads_per_worker=1, processes=True,
                                         dashboard_address=None,
                                         env={"NUMBA_NUM_THREADS": str(threads)})
            self._own_client = Client(self._cluster)
            self.where = f"a local Dask cluster of {self.workers} processes"
        elif self.scheduler is not None:
            if not self.scheduler.startswith(("tcp://", "tls://", "inproc://", "ucx://")):
                raise ConfigError("--scheduler", f"{self.scheduler!r} is not an address",
                                  "tcp://HOST:PORT of a running `dask scheduler`")
            try:
                self._own_client = Client(self.scheduler, timeout=self.timeout)
            except (OSError, TimeoutError) as err:
                raise ConfigError("--scheduler", f"cannot reach {self.scheduler} within "
                                  f"{self.timeout:g} s ({type(err).__name__})",
                                  "tcp://HOST:PORT of a running `dask scheduler`") from None
            self.where = f"the Dask cluster at {self.scheduler}"
        else:
            self.where = "the given Dask client"
        client = self.client or self._own_client
        self.parallel = max(1, sum(client.nthreads().values()))
        if not client.nthreads():
            self._close()
            raise ConfigError("--scheduler", "the cluster has no workers", "start `dask worker ADDR`")
        return self

    def __exit__(self, *exc):
        self._close()
        return False

    def _close(self):
        if self._own_client is not None:
            self._own_client.close()
        if self._cluster is not None:
            self._cluster.close()

    @property
    def _client(self):
        return self.client or self._own_client

    def warm(self, toml: str) -> None:
        """Load the compiled kernels once in every worker present now (in parallel)."""
        client = self._client
        futures = [client.submit(warm, toml, workers=[w], allow_other_workers=False, pure=False)
                   for w in client.nthreads()]
        client.gather(futures)

    def run_one(self, toml: str, changes, metrics, stability):
        """One chunk, always on the same worker (the calibration runs compare their times)."""
        client = self._client
        first = sorted(client.nthreads())[0]
        return client.submit(run_chunk, toml, changes, metrics, stability, pure=False,
                             workers=[first], allow_other_workers=False).result()

    def map_chunks(self, plan: Plan, toml: str, chunks: Sequence[int]) -> Iterator[tuple[int, dict]]:
        from distributed import as_completed

        client = self._client
        queue = list(chunks)[::-1]
        limit = IN_FLIGHT_PER_THREAD * self.parallel
        index = {}

        def submit():
            c = queue.pop()
            lo, hi = plan.point_range(c)
            f = client.submit(run_chunk, toml, plan.changes(lo, hi), plan.metrics, plan.stability,
                              pure=False)
            index[f.key] = c
            return f

        first = [submit() for _ in range(min(limit, len(queue)))]
        running = as_completed(first)
        for future in running:
            c = index.pop(future.key)
            result = future.result()
            if queue:
                running.add(submit())
            future.release()
            yield c, result
