"""BLAS on one thread while a command (or a cohort's task) runs, so that no result depends on the machine's cores."""

from threadpoolctl import threadpool_limits


def single_blas_thread() -> threadpool_limits:
    """BLAS on one thread while a command runs, so that no result depends on the machine's core count.

    A multi-threaded BLAS sums a matrix product in an order that depends on
    its threads; Dask's workers run with one (``distributed``'s nanny sets
    ``OPENBLAS_NUM_THREADS=1``), so a command does the same and a cohort on
    any scheduler writes the bytes of the commands run one by one
    (:mod:`pipeline.cohort`).

    Returns
    -------
    threadpoolctl.threadpool_limits
        A context manager: BLAS on one thread inside its ``with`` block.
    """
    return threadpool_limits(limits=1, user_api="blas")
