"""Thread limits for compute that runs one process per core (rollout workers, proposers, policies).

Rollouts run one simulator per worker process, so a worker's numerical libraries should use one
thread each. torch's intra-op threads are set with ``torch.set_num_threads``; numpy's BLAS (OpenBLAS,
which starts one thread per core by default) through :mod:`threadpoolctl`. OpenBLAS's threads spin
while they wait: with every core busy (the other rollout worker, another job on the machine) a
multi-threaded GEMM of the proposers' shapes — (3K, 3) rotations × (3, N) cloud points — runs tens of
times slower than on one thread. Which threads run a product does not change its value (the work is
split over output blocks), so a limit changes no result.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import torch

_CONTROLLER = None


def _blas():
    """One :class:`threadpoolctl.ThreadpoolController` per process (scanning the loaded libraries costs ms)."""
    global _CONTROLLER
    if _CONTROLLER is None:
        from threadpoolctl import ThreadpoolController

        _CONTROLLER = ThreadpoolController()
    return _CONTROLLER


@contextmanager
def compute_threads(threads: int | None) -> Iterator[None]:
    """Inside the block torch uses ``threads`` intra-op threads and numpy's BLAS at most ``threads``;
    both are restored after it. None leaves both as they are."""
    if threads is None:
        yield
        return
    prev = torch.get_num_threads()
    torch.set_num_threads(int(threads))
    try:
        with _blas().limit(limits=int(threads), user_api="blas"):
            yield
    finally:
        torch.set_num_threads(prev)


def limit_blas_threads(threads: int = 1) -> None:
    """For the rest of this process numpy's BLAS uses at most ``threads`` threads (a rollout worker,
    one per core; torch's own setting is left to the code that runs models)."""
    _blas().limit(limits=int(threads), user_api="blas")
