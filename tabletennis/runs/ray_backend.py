"""Batches of episodes on a Ray cluster: ``RayBackend``, a drop-in for ``LocalBackend``.

Evaluation, the oracle and training draw every random number in the calling process (batch b of
a run with seed s from ``numpy.random.default_rng([s, ..., b])``) and hand the backend finished
``EpisodeBatch`` jobs. ``RayBackend.play_batches`` sends each batch (or, with ``task_episodes``,
each slice of a batch) as one Ray task to a worker process, which plays it with
``tabletennis.runs.episodes.play_episodes`` on its own ``BatchSimulator`` (built once per worker and
reused), and returns the outcomes in batch order. A worker only simulates, so the results are
the local backend's, bit for bit, whatever the number of workers or nodes
(tests/test_ray_backend.py checks it).

Ray is an optional extra (``pip install '.[ray]'``) and is imported only when a ``RayBackend``
connects. Without an address it starts a private local instance; with one (``HOST:PORT`` of a
head started by ``ray start --head``, ``ray://HOST:PORT`` for Ray Client, or ``auto``) it joins
that cluster. Every node needs this package installed (the workers import
``tabletennis.runs.ray_backend``), or a ``runtime_env`` that ships it; see docs/performance.md.
"""

from __future__ import annotations

import math
import os
import socket
from collections.abc import Iterator, Sequence
from typing import Any

from tabletennis.base.errors import UsageError
from tabletennis.physics.outcomes import EpisodeOutcomes
from tabletennis.primitives.library import PrimitiveLibrary
from tabletennis.runs.backends import EpisodeBatch, PartsBackend, play_batch
from tabletennis.runs.options import EpisodeOptions

#: The message when ray cannot be imported.
RAY_MISSING = (
    "the Ray backend needs the 'ray' package, which is not installed: "
    "pip install '.[ray]' (or: pip install ray==2.60.1)"
)
#: Seconds to wait for a TCP connection to the cluster's address before giving up.
CONNECT_TIMEOUT = 5.0


def import_ray() -> Any:
    """The ``ray`` module, or a ``UsageError`` with the install command when it is missing."""
    try:
        import ray
    except ImportError:
        raise UsageError(RAY_MISSING) from None
    return ray


def parse_address(address: str) -> tuple[str, int] | None:
    """The (host, port) that ``address`` names, or None for ``auto`` / ``local``.

    Accepts ``HOST:PORT``, ``ray://HOST:PORT`` (Ray Client) and IPv6 ``[HOST]:PORT``.

    Raises:
        UsageError: when the address has no port or a non-numeric one.
    """
    text = address.strip()
    if text in ("auto", "local"):
        return None
    body = text.split("://", 1)[1] if "://" in text else text
    host, sep, port = body.rpartition(":")
    if not sep or not host or not port.isdigit():
        raise UsageError(f"Ray address {address!r} is not HOST:PORT, ray://HOST:PORT or 'auto'")
    return host.strip("[]"), int(port)


def check_reachable(address: str, timeout: float = CONNECT_TIMEOUT) -> None:
    """Raise a one-line ``UsageError`` unless something accepts TCP connections at ``address``.

    ``ray.init`` itself retries an unreachable address for minutes; this probe fails in
    ``timeout`` seconds. ``auto`` and ``local`` are left to Ray.
    """
    target = parse_address(address)
    if target is None:
        return
    try:
        with socket.create_connection(target, timeout=timeout):
            pass
    except OSError as exc:
        reason = exc.strerror or type(exc).__name__
        raise UsageError(
            f"cannot reach the Ray cluster at {address} ({reason}); start one with "
            "'ray start --head' and pass the address it prints"
        ) from None


class RayBackend(PartsBackend):
    """Plays batches of episodes as Ray tasks, one batch (or slice) per task.

    Args:
        address: the cluster to join (``HOST:PORT``, ``ray://HOST:PORT`` or ``auto``); None
            starts a private local instance (or uses the one this process already started).
        num_cpus: CPUs of the private local instance (default: all); ignored with an address.
        threads_per_task: CPUs each task holds and simulation threads it runs (default 1: one
            single-threaded simulator per worker process, as many workers as CPUs).
        task_episodes: split batches into tasks of at most this many episodes (default: one
            task per batch); the results do not depend on it.
        runtime_env: a Ray runtime environment for the workers (e.g. ``{"py_modules": [...]}``
            to ship this package to nodes that do not have it installed).
    """

    def __init__(
        self,
        address: str | None = None,
        *,
        num_cpus: int | None = None,
        threads_per_task: int = 1,
        task_episodes: int | None = None,
        runtime_env: dict | None = None,
    ) -> None:
        if threads_per_task < 1:
            raise UsageError(f"threads_per_task must be >= 1, got {threads_per_task}")
        if task_episodes is not None and task_episodes < 1:
            raise UsageError(f"task_episodes must be >= 1, got {task_episodes}")
        self.address = address
        self.num_cpus = num_cpus
        self.threads_per_task = int(threads_per_task)
        self.task_episodes = task_episodes
        self.runtime_env = runtime_env
        self._ray: Any = None
        self._remote: Any = None
        self._started = False
        self._libraries: dict[str, Any] = {}

    def connect(self) -> Any:
        """Import ray and join (or start) the cluster once; returns the ``ray`` module."""
        if self._ray is not None:
            return self._ray
        ray = import_ray()
        if not ray.is_initialized():
            kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False}
            if self.runtime_env is not None:
                kwargs["runtime_env"] = self.runtime_env
            if self.address is not None:
                check_reachable(self.address)
                kwargs["address"] = self.address
            else:  # a new private instance, even where 'ray start' left a default cluster
                kwargs["address"] = "local"
                if self.num_cpus is not None:
                    kwargs["num_cpus"] = int(self.num_cpus)
            try:
                ray.init(**kwargs)
            except (ConnectionError, TimeoutError, RuntimeError) as exc:
                where = self.address or "a local instance"
                first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
                hint = ""
                if self.address is not None and not os.environ.get("RAY_AUTH_MODE"):
                    hint = " (a cluster with token authentication needs RAY_AUTH_MODE=token)"
                raise UsageError(f"cannot start or join Ray at {where}: {first}{hint}") from None
            self._started = True
        self._remote = ray.remote(num_cpus=self.threads_per_task)(play_batch)
        self._ray = ray
        return ray

    def cluster_cpus(self) -> int:
        """The CPUs of the cluster (connects first)."""
        ray = self.connect()
        return int(ray.cluster_resources().get("CPU", 1))

    @property
    def batches_per_round(self) -> int:
        """How many batches to hand over at once to keep every CPU busy (two per task slot)."""
        return max(1, 2 * math.ceil(self.cluster_cpus() / self.threads_per_task))

    def _library_ref(self, library: PrimitiveLibrary) -> Any:
        key = getattr(library, "fingerprint", None) or str(id(library))
        ref = self._libraries.get(key)
        if ref is None:
            ref = self._libraries[key] = self._ray.put(library)
        return ref

    def part_size(self, batches: int, episodes: int) -> int | None:
        """``task_episodes``: the most episodes of one task (None: one task per batch)."""
        return self.task_episodes

    def run_parts(
        self, library: PrimitiveLibrary, parts: Sequence[EpisodeBatch], options: EpisodeOptions
    ) -> Iterator[tuple[int, EpisodeOutcomes]]:
        """Simulate the parts as Ray tasks; yields each as it finishes."""
        ray = self.connect()
        lib = self._library_ref(library)
        refs = [self._remote.remote(lib, part, options, self.threads_per_task) for part in parts]
        index = {ref: i for i, ref in enumerate(refs)}
        pending = list(refs)
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            for ref in ready:
                yield index[ref], ray.get(ref)

    def close(self) -> None:
        """Drop the shipped libraries and shut down the Ray instance if this backend started it."""
        self._libraries.clear()
        if self._ray is not None and self._started:
            self._ray.shutdown()
        self._ray = None
        self._remote = None
        self._started = False
