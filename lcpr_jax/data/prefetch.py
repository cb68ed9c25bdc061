"""Making batches ahead of the training loop: `make(i)` in a background thread, a few ahead."""

from __future__ import annotations

import queue
import threading


class _End:
    pass


class _Failure:
    def __init__(self, error: BaseException):
        self.error = error


class Prefetcher:
    """Runs `make(i)` for `indices` in a daemon thread, at most `depth` results ahead."""

    def __init__(self, make, indices, depth: int):
        self._queue: queue.Queue = queue.Queue(maxsize=max(1, depth))
        self._stop = threading.Event()
        self._thread = threading.Thread(
            target=self._run, args=(make, list(indices)), daemon=True, name="tuple-prefetch"
        )
        self._thread.start()

    def _put(self, item) -> bool:
        # A timeout so the thread notices close() even when nobody consumes.
        while not self._stop.is_set():
            try:
                self._queue.put(item, timeout=0.05)
                return True
            except queue.Full:
                continue
        return False

    def _run(self, make, indices) -> None:
        try:
            for i in indices:
                if self._stop.is_set() or not self._put((i, make(i))):
                    return
        except BaseException as err:  # handed to the consumer, which re-raises it
            self._put(_Failure(err))
            return
        self._put(_End())

    def __iter__(self):
        while True:
            item = self._queue.get()
            if isinstance(item, _End):
                return
            if isinstance(item, _Failure):
                raise item.error
            yield item

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=10)
