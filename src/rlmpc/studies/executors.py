"""Where the chunks of a campaign run: in this process, on local worker processes, on Dask.

Each executor takes the chunks and the function that runs one (a module-level function,
so that spawned workers and Dask import it by name) and yields the results as chunks
finish. Local workers are spawned with single-threaded BLAS, ignore Ctrl-C (the parent
stops them) and end when the campaign's process dies.
"""

from __future__ import annotations

import ctypes
import multiprocessing
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from contextlib import contextmanager
from typing import Any

from ..errors import CampaignError, DependencyError
from .campaign_spec import Chunk

__all__: list[str] = []

# The work of one chunk: its rows, error envelopes and traces (rlmpc.studies.campaign.run_chunk).
Work = Callable[[Chunk], dict[str, Any]]

def _serial(chunks: Sequence[Chunk], work: Work) -> Iterator[dict[str, Any]]:
    for chunk in chunks:
        yield work(chunk)


# Worker processes run one thread of BLAS each: the products of a step are tiny, and threads
# that an idle-waiting BLAS keeps spinning compete with the other workers for the cores.
_SINGLE_THREADED = {name: "1" for name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS",
                                           "MKL_NUM_THREADS")}


_PR_SET_PDEATHSIG = 1  # linux/prctl.h
_WATCH_INTERVAL_S = 0.5


def _watch_parent(parent: int) -> None:
    """Worker initializer: ignore Ctrl-C, and end this worker when the campaign's process
    ``parent`` dies.

    The worker was started with SIGINT blocked (:func:`_children_ignore_sigint`): ignoring
    it discards one that came during start-up, and only then is it unblocked.

    Invariant: a worker never outlives its campaign, even one killed with SIGKILL (it would
    hold its memory and, through it, the multiprocessing resource tracker). On Linux the kernel
    kills it (PR_SET_PDEATHSIG); everywhere a daemon thread sees the parent change and exits.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
        except (OSError, AttributeError):
            pass  # the watchdog thread below still ends the worker
    if os.getppid() != parent:  # the parent died before the signal was armed
        os._exit(1)

    def watchdog() -> None:
        while os.getppid() == parent:
            time.sleep(_WATCH_INTERVAL_S)
        os._exit(1)

    threading.Thread(target=watchdog, name="rlmpc-parent-watchdog", daemon=True).start()


@contextmanager
def _children_ignore_sigint() -> Iterator[None]:
    """While open, processes started from this (main) thread start with Ctrl-C blocked, and
    ignore it from their initializer on (:func:`_watch_parent`).

    Ctrl-C is the parent's to handle: it stops the workers. A worker that saw it itself would
    die with a traceback when it came during its start-up. A blocked signal mask is inherited
    through fork and exec. Blocking it here is not enough for this process: the kernel hands
    a Ctrl-C to any thread that does not block it (a progress bar's monitor thread), and
    Python then raises KeyboardInterrupt in the main thread all the same, possibly between a
    worker's spawn and the write of its start-up data (the worker then dies with a
    traceback, never registered with the pool). So the Python handler is deferred
    too: a Ctrl-C during the spawns is recorded and raised when they are done; none is lost.
    """
    if threading.current_thread() is not threading.main_thread():
        yield  # only the main thread runs Python's signal handlers
        return
    caught: list[int] = []
    handler = signal.signal(signal.SIGINT, lambda number, frame: caught.append(number))
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)  # a pending one is recorded
        signal.signal(signal.SIGINT, handler)
    if caught:
        if callable(handler):
            handler(signal.SIGINT, None)  # Python's default raises KeyboardInterrupt
        elif handler is not signal.SIG_IGN:
            raise KeyboardInterrupt


def _local(chunks: Sequence[Chunk], workers: int, work: Work) -> Iterator[dict[str, Any]]:
    """Chunks on a pool of fresh local processes, at most 2 per worker queued at a time.

    The processes are spawned (not forked) so that they start with single-threaded BLAS; each
    ends when this process dies, and all end at once when the campaign stops early (Ctrl-C, a
    failed write, a dead worker) instead of finishing their chunks.
    """
    saved = {name: os.environ.get(name) for name in _SINGLE_THREADED}
    os.environ.update(_SINGLE_THREADED)
    executor = ProcessPoolExecutor(max_workers=workers,
                                   mp_context=multiprocessing.get_context("spawn"),
                                   initializer=_watch_parent, initargs=(os.getpid(),))
    stopped_early = True
    try:
        queue = list(reversed(chunks))
        running: set[Future[dict[str, Any]]] = set()
        try:
            with _children_ignore_sigint():  # the first submits spawn the workers
                while queue and len(running) < 2 * workers:
                    running.add(executor.submit(work, queue.pop()))
            while queue or running:
                while queue and len(running) < 2 * workers:
                    running.add(executor.submit(work, queue.pop()))
                done, running = wait(running, return_when=FIRST_COMPLETED)
                for future in done:
                    result = future.result()
                    yield result
        except BrokenProcessPool as e:  # from a result or from a submit after the death
            raise CampaignError(
                f"a worker process died ({e}); finished chunks are kept, rerun to resume"
            ) from None
        stopped_early = False
    finally:
        # Stopped early, running chunks' results would be dropped: do not wait for them (a
        # broken pool has terminated its workers itself).
        if stopped_early and not getattr(executor, "_broken", False):
            for process in list((getattr(executor, "_processes", None) or {}).values()):
                process.terminate()
        executor.shutdown(wait=True, cancel_futures=True)
        for name, value in saved.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value


def _connect(address: str) -> Any:
    """A client of an existing Dask distributed scheduler (the caller closes it)."""
    try:
        from distributed import Client
    except ImportError:
        raise DependencyError(
            "--scheduler needs Dask distributed; install it with: pip install 'rlmpc[dask]'"
        ) from None
    try:
        return Client(address, timeout="10s")
    except (OSError, TimeoutError, ValueError) as e:
        raise CampaignError(f"cannot reach the Dask scheduler at {address!r}: {e}") from None


def _dask(chunks: Sequence[Chunk], client: Any, work: Work) -> Iterator[dict[str, Any]]:
    """Chunks on the Dask scheduler of ``client``."""
    from distributed import as_completed

    futures = [client.submit(work, chunk, pure=False) for chunk in chunks]
    for future in as_completed(futures):
        yield future.result()
        future.release()
