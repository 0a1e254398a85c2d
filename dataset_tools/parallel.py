"""An ordered, bounded process-pool map: the one piece of parallelism `convert` and `collect` share.

Results come back in input order, so the output dataset is the same for any number of workers, and only
a few items are in flight at once, so memory stays flat however long the input is (unlike
`multiprocessing.Pool.imap`, which consumes its whole input iterator eagerly).
"""

import multiprocessing
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import ProcessPoolExecutor


def ordered_map[Item, Result](
    function: Callable[[Item], Result],
    items: Iterable[Item],
    workers: int,
    initializer: Callable[..., None] | None = None,
    initargs: tuple = (),
) -> Iterator[Result]:
    """Yield `function(item)` for every item, computed by `workers` processes (0: in this process).

    `initializer(*initargs)` runs once per worker (for instance to build a simulator) before its first
    item. An exception raised for an item is re-raised here, in order. Workers are forked from a clean
    "forkserver" process: forking this process, which has torch loaded and threads running, can
    deadlock, and "spawn" would re-import the main program (and torch) in every worker.
    """
    if workers < 0:
        raise ValueError(f"--workers must be >= 0, got {workers}")
    if workers == 0:
        if initializer is not None:
            initializer(*initargs)
        for item in items:
            yield function(item)
        return

    in_flight_limit = 2 * workers
    context = multiprocessing.get_context("forkserver")
    # The fork server imports only the worker's module, not the main program (which may import torch).
    context.set_forkserver_preload([function.__module__])
    pool = ProcessPoolExecutor(
        max_workers=workers,
        mp_context=context,
        initializer=initializer,
        initargs=initargs,
    )
    try:
        iterator = iter(items)
        pending = deque()
        for item in iterator:
            pending.append(pool.submit(function, item))
            if len(pending) >= in_flight_limit:
                break
        while pending:
            result = pending.popleft().result()
            for item in iterator:
                pending.append(pool.submit(function, item))
                break
            yield result
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
