"""Ray, the one engine for work across machines (an optional extra: ``pip install 'bulletdrive[ray]'``).

``collect --backend ray`` and ``sweep --backend ray`` submit plain functions as Ray tasks through
:func:`ray_map`; the tasks return their results (a unit's files, a run's metrics) to the driver, which
writes them, so workers need bulletdrive installed but no shared disk.
"""
from __future__ import annotations

import logging
from collections.abc import Callable, Iterator, Sequence
from typing import Any

from bulletdrive.errors import BadInput, WorkFailed

log = logging.getLogger(__name__)

BACKENDS = ("local", "ray")


def check_backend(backend: str, address: str | None) -> None:
    """BadInput unless ``backend`` is known, ``address`` goes with ray only and Ray is installed."""
    if backend not in BACKENDS:
        raise BadInput(f"--backend: expected one of {', '.join(BACKENDS)}, got {backend!r}")
    if address is not None and backend != "ray":
        raise BadInput("--address: only with --backend ray")
    if backend == "ray":
        try:
            import ray  # noqa: F401
        except ImportError:
            raise BadInput("--backend ray: Ray is not installed (pip install 'bulletdrive[ray]')") from None


def ray_connect(address: str | None) -> Any:
    """The ``ray`` module, connected: to the running cluster at ``address`` ("auto" = the one this machine
    joined; host:port of the head), else to an already initialised session, else to a new local one."""
    import ray

    if ray.is_initialized():
        return ray
    if address:
        try:
            ray.init(address=address, log_to_driver=False)
        except (ConnectionError, ValueError, RuntimeError) as e:
            raise BadInput(f"--address {address}: cannot connect to a Ray cluster "
                           f"({' '.join(str(e).split())[:200]})") from None
    else:
        try:
            ray.init(include_dashboard=False, log_to_driver=False)
        except Exception as e:  # Ray raises a bare Exception when its processes start too slowly
            raise WorkFailed(f"could not start a local Ray instance ({' '.join(str(e).split())[:200]}); "
                             "start one with `ray start --head` and pass --address auto") from None
    log.info("ray: %s CPUs in the cluster", ray.cluster_resources().get("CPU", 0))
    return ray


def start_local_ray(num_cpus: int, pythonpath: str | None = None, attempts: int = 3) -> Any:
    """A new local Ray instance with ``num_cpus`` CPUs (tests and benchmarks); its workers import bulletdrive
    from ``pythonpath`` when given. Ray gives its raylet 30 s to start, so a busy machine may need another try."""
    import ray

    env = {"env_vars": {"PYTHONPATH": pythonpath}} if pythonpath else None
    for attempt in range(attempts):
        try:
            ray.init(num_cpus=num_cpus, include_dashboard=False, log_to_driver=False, runtime_env=env)
            return ray
        except Exception:  # Ray raises a bare Exception when its processes start too slowly
            ray.shutdown()
            if attempt == attempts - 1:
                raise
    return ray


def ray_map(fn: Callable[..., Any], args: Sequence[tuple], address: str | None = None,
            num_cpus: float = 1.0, max_in_flight: int | None = None,
            should_stop: Callable[[], bool] = lambda: False) -> Iterator[tuple[int, Any]]:
    """Run ``fn(*a)`` for every ``a`` in ``args`` as Ray tasks; yields ``(index, result)`` as each finishes
    (any order). At most ``max_in_flight`` tasks are submitted at once (default: twice the cluster's CPUs),
    so results are collected as they come rather than piling up in the object store. It ends early when
    ``should_stop()`` turns true (checked every 0.5 s); ending or closing it early (an interrupt, an error in
    the caller) cancels the tasks still pending."""
    ray = ray_connect(address)
    task = ray.remote(num_cpus=num_cpus, max_retries=0)(fn)
    limit = max_in_flight or max(2, int(2 * ray.cluster_resources().get("CPU", 1)))
    todo = list(enumerate(args))[::-1]
    pending: dict[Any, int] = {}
    try:
        while (todo or pending) and not should_stop():
            while todo and len(pending) < limit:
                i, a = todo.pop()
                pending[task.remote(*a)] = i
            ready, _ = ray.wait(list(pending), num_returns=1, timeout=0.5)
            for ref in ready:
                i = pending.pop(ref)
                yield i, ray.get(ref)
    finally:
        for ref in pending:
            ray.cancel(ref, force=True)
