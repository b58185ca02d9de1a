"""Ordered, bounded parallel map over chunks: a thread pool or a process pool here, or a Dask cluster.

numpy releases the GIL in its array kernels, so threads use every core for
the vectorised chunk evaluations without pickling anything. Work that holds the
GIL (the time-domain Monte Carlo's fits, :mod:`dualspin.tdmc`) runs in a pool of
processes instead (``processes=True``: started by a fork server, numba limited to
one thread each, so the workers do not oversubscribe the cores). At most two
chunks per worker are in flight, so memory stays bounded however many chunks
there are; results come back in submission order.
"""

from __future__ import annotations

import itertools
import os
from collections import deque

CHUNK = 1 << 16      # points per chunk of a sweep or a Monte Carlo run (``--chunk``'s default)


def _process_init() -> None:
    """A process-pool worker: one numba thread (the pool's processes are the parallelism)."""
    try:
        import numba

        numba.set_num_threads(1)
    except Exception:  # noqa: BLE001 - numba absent or its threading layer unavailable: nothing to limit
        pass


def ordered_map(fn, arglist, workers: int | None = None, client=None, progress=None, size=None,
                processes: bool = False, preload: tuple = ()):
    """Yield ``fn(*args)`` for every ``args`` in ``arglist`` (any iterable, consumed as the window
    of in-flight tasks moves on), in order.

    ``client``: a ``dask.distributed.Client`` to run on instead of threads.
    ``processes``: a pool of ``workers`` processes instead of threads (``fn`` and its arguments
    must pickle); ``preload``: modules the fork server imports before it forks them (each worker
    would otherwise import them itself; no module may start a thread or compile at import).
    ``progress.update(size(args))`` is called as each result is yielded.
    """
    it = iter(arglist)                       # consumed lazily: a task list of any length costs nothing
    first = list(itertools.islice(it, 2))
    it = itertools.chain(first, it)
    if client is not None:
        submit = lambda args: client.submit(fn, *args, pure=False)  # noqa: E731
        window = 2 * max(len(client.scheduler_info().get("workers", {})), 1)
        pool = None
    else:
        workers = workers or os.cpu_count() or 1
        if workers == 1 or len(first) == 1:
            for args in it:
                out = fn(*args)
                if progress:
                    progress.update(size(args) if size else 1)
                yield out
            return
        import concurrent.futures as cf

        if processes:
            import multiprocessing as mp

            ctx = mp.get_context("forkserver")
            ctx.set_forkserver_preload(list(preload))     # read when this process's fork server starts
            pool = cf.ProcessPoolExecutor(workers, mp_context=ctx, initializer=_process_init)
        else:
            pool = cf.ThreadPoolExecutor(workers)
        submit = lambda args: pool.submit(fn, *args)  # noqa: E731
        window = 2 * workers
    try:
        pending = deque()
        for args in it:
            pending.append((args, submit(args)))
            if len(pending) >= window:
                break
        while pending:
            args, fut = pending.popleft()
            out = fut.result()
            nxt = next(it, None)
            if nxt is not None:
                pending.append((nxt, submit(nxt)))
            if progress:
                progress.update(size(args) if size else 1)
            yield out
    finally:
        if pool is not None:
            pool.shutdown(cancel_futures=True)
