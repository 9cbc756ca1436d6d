"""The ``ray`` engine of the benchmark: each episode a Ray task (see :mod:`benchmarks.engines`).

Ray is imported when the engine starts, never when ``asvdock`` parses its arguments. Without an
address the engine starts a local Ray runtime with ``workers`` CPUs for the run and stops it
afterwards; with one (``auto``, ``HOST:6379``) it joins that cluster, whose nodes must have
asv-docking installed, and uses every CPU the cluster offers (``workers`` is ignored).

The local runtime listens on the loopback interface only (GCS, raylet, workers, runtime-env
agent; no dashboard, no metrics port): Ray's servers bind to the node's address, and the
engine makes that ``127.0.0.1`` (Ray otherwise resolves even an explicit ``127.0.0.1`` to the
machine's network address, where Ray's unauthenticated services would be open to the
network). A runtime that comes up elsewhere is shut down and refused. A cluster's
``--address`` is the user's own set-up, and left as it is.

Each task takes one CPU. A task whose worker dies (a node lost, SIGKILL, a segfault) is retried
once by Ray (``max_retries=1``, the same episode again) and then reported as
:class:`asv.parallel.WorkerDied`; an exception inside an episode is already a row
(:func:`benchmarks.docking.run_job`). The driver waits with a timeout (``ray.wait``), so Ctrl-C
is seen at once and a cluster that lost every CPU is reported instead of waited for.
"""

from __future__ import annotations

import importlib.util
import ipaddress
import logging
import sys
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from typing import Any

from asv.errors import ConfigurationError
from asv.parallel import WorkerDied

POLL_S = 1.0  # s between checks of the driver while tasks run
OBJECT_STORE_BYTES = 200 * 1024**2  # a local runtime's object store: rows are small
LOOPBACK = "127.0.0.1"  # the one address a local runtime listens on


@contextmanager
def _loopback_node() -> Iterator[None]:
    """Let ``ray.init(_node_ip_address="127.0.0.1")`` keep that address for the block.

    Ray replaces a localhost node address with the machine's network address unless its
    cluster mode is off (``RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0``, read once into
    ``ray._private.ray_constants.ENABLE_RAY_CLUSTER`` when Ray is imported): it is turned off
    for the start of the local runtime only, so that joining a cluster later in the same
    process still finds this machine's address.
    """
    try:
        from ray._private import ray_constants
    except ImportError:  # another Ray layout: __enter__ checks the address it got
        yield
        return
    previous = getattr(ray_constants, "ENABLE_RAY_CLUSTER", True)
    ray_constants.ENABLE_RAY_CLUSTER = False
    try:
        yield
    finally:
        ray_constants.ENABLE_RAY_CLUSTER = previous


def _is_loopback(address: str) -> bool:
    try:
        return ipaddress.ip_address(address).is_loopback
    except ValueError:
        return False


class RayEngine:
    """Episodes as Ray tasks on a local runtime (``address`` None) or an existing cluster."""

    name = "ray"

    def __init__(self, workers: int, address: str | None = None) -> None:
        if importlib.util.find_spec("ray") is None:  # checked before anything is written
            raise ConfigurationError("--engine ray needs Ray: pip install ray")
        self.workers = workers
        self.address = address
        self._started = False

    def __enter__(self) -> RayEngine:
        import ray

        if ray.is_initialized():  # a caller's runtime: use it, leave it running
            return self
        common = {"include_dashboard": False, "logging_level": logging.ERROR}
        try:
            if self.address is None:
                # Workers search the driver's sys.path, so provider modules the driver can
                # import (a user's own, the tests') are found in the workers too.
                job = ray.job_config.JobConfig(code_search_path=[p for p in sys.path if p])
                with _loopback_node():
                    ray.init(
                        num_cpus=self.workers,
                        object_store_memory=OBJECT_STORE_BYTES,
                        log_to_driver=False,
                        job_config=job,
                        _node_ip_address=LOOPBACK,
                        **common,
                    )
                self._started = True
                self._check_loopback(ray)
            else:
                ray.init(address=self.address, **common)
        except ConnectionError as exc:
            raise ConfigurationError(f"--address {self.address}: cannot join ({exc})") from exc
        self._started = True
        if self.address is not None:
            self.workers = int(ray.cluster_resources().get("CPU", 0))
        return self

    def _check_loopback(self, ray: Any) -> None:
        """Shut the local runtime down and refuse it unless it came up on loopback."""
        node_ip = ray.util.get_node_ip_address()
        if not _is_loopback(node_ip):
            self.__exit__()
            raise ConfigurationError(
                f"--engine ray: the local Ray runtime came up on {node_ip}, not on loopback, "
                "where its unauthenticated services would be open to the network; use "
                "--engine local, or --address with a cluster you have secured"
            )

    def __exit__(self, *exc: object) -> None:
        if self._started:
            import ray

            ray.shutdown()
            self._started = False

    def run(
        self, fn: Callable[[Any], Any], jobs: Sequence[Any], on_result: Callable[[int, Any], None]
    ) -> None:
        """Submit every job as a task; ``on_result(index, result)`` as each finishes.

        Raises
        ------
        KeyboardInterrupt
            Ctrl-C, or raised inside a task (Ray reports it as a cancelled task); the tasks
            still running are cancelled first.
        ConfigurationError
            The cluster has no CPU left to run the remaining tasks.
        Exception
            What ``fn`` raised inside a task (the remaining tasks are cancelled).
        """
        import ray
        from ray.exceptions import TaskCancelledError, WorkerCrashedError

        task = ray.remote(num_cpus=1, max_retries=1)(fn)
        refs = {task.remote(job): index for index, job in enumerate(jobs)}
        try:
            while refs:
                ready, _ = ray.wait(list(refs), num_returns=1, timeout=POLL_S)
                if not ready:
                    if not ray.cluster_resources().get("CPU", 0):
                        raise ConfigurationError(
                            f"the Ray cluster has no CPU left; {len(refs)} episodes not run"
                        )
                    continue
                for ref in ready:
                    index = refs.pop(ref)
                    try:
                        result = ray.get(ref)
                    except WorkerCrashedError:
                        result = WorkerDied(None, "Ray WorkerCrashedError, after one retry")
                    except TaskCancelledError:
                        # A task that raised KeyboardInterrupt (Ray's own cancellation signal).
                        raise KeyboardInterrupt from None
                    # Any other RayTaskError is also an instance of the task's exception: it
                    # propagates as that.
                    on_result(index, result)
        finally:
            for ref in refs:
                ray.cancel(ref, force=True)
