"""Where the runs execute: a Dask (``dask.distributed``) cluster, local or remote.

Default: a :class:`distributed.LocalCluster` of one single-threaded worker *process* per core
(a closed-loop run holds the GIL, so threads would not run in parallel), on 127.0.0.1, no
dashboard. ``address="tcp://HOST:8786"`` uses a running cluster instead (``dask scheduler``
on one machine, ``dask worker tcp://HOST:8786`` on each of the others, every one with this
suite installed in the same version: the workers import ``delta_control``).

Why Dask and not Ray (docs/sweeps.md has the longer note): Dask is already pinned here and
installs as pure-Python wheels next to the pinned numpy/scipy; its scheduler re-runs the tasks
of a worker that dies (``distributed.scheduler.allowed-failures``, 3 by default) on the
surviving or restarted workers; a ``LocalCluster`` starts in ~0.7 s on this machine; and
``dask scheduler`` / ``dask worker`` are the whole multi-machine setup. Ray would add a
dependency and a per-node runtime (raylet, object store) that tasks of 0.2-5 s exchanging a
few kB do not need; nothing measured here argued for it (Ray was not installed or measured).

Results do not depend on the cluster: each task is a pure function of its point, and the
callers order results by the point's index, never by arrival.
"""

from __future__ import annotations

import logging
import os
import socket
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from types import TracebackType
from typing import Any
from urllib.parse import urlsplit

from delta_description.errors import DeltaError, ParameterError


class ClusterError(DeltaError, RuntimeError):
    """The Dask cluster cannot be reached or has no workers."""


def parse_address(address: str) -> tuple[str, int]:
    """``tcp://HOST:PORT`` -> (host, port); ParameterError naming the address otherwise."""
    parts = urlsplit(address)
    try:
        port = parts.port
    except ValueError:
        port = None
    if parts.scheme != "tcp" or not parts.hostname or port is None or parts.path not in ("", "/"):
        raise ParameterError(f"cluster address {address!r} must be tcp://HOST:PORT (e.g. tcp://10.0.0.5:8786)")
    return parts.hostname, port


def probe_address(address: str, timeout_s: float = 5.0) -> None:
    """Refuse an address nothing listens on (before any work is set up)."""
    host, port = parse_address(address)
    try:
        with socket.create_connection((host, port), timeout=timeout_s):
            pass
    except OSError as exc:
        raise ClusterError(f"cannot reach the Dask scheduler at {address}: {exc.strerror or exc} "
                           f"(waited up to {timeout_s:g} s; start one with `dask scheduler`)") from None


@dataclass(frozen=True)
class ClusterConfig:
    """Which cluster: ``address`` (None: a LocalCluster of ``workers`` processes, default one per core)."""

    address: str | None = None
    workers: int | None = None
    connect_timeout_s: float = 10.0

    def __post_init__(self) -> None:
        if self.address is not None:
            parse_address(self.address)
            if self.workers is not None:
                raise ParameterError("--workers sizes a local cluster; it cannot be combined with --cluster")
        if self.workers is not None and (isinstance(self.workers, bool) or self.workers < 1):
            raise ParameterError(f"--workers must be >= 1, got {self.workers!r}")
        if not self.connect_timeout_s > 0:
            raise ParameterError(f"connect timeout must be > 0 s, got {self.connect_timeout_s!r}")

    def check(self) -> None:
        """Everything that can be checked before starting: the address answers."""
        if self.address is not None:
            probe_address(self.address, min(5.0, self.connect_timeout_s))

    def describe(self) -> str:
        if self.address is not None:
            return f"the Dask cluster at {self.address}"
        return f"a local Dask cluster of {self.workers or os.cpu_count() or 1} worker process(es)"


class Engine:
    """A Dask client (and, by default, its LocalCluster) as a context manager."""

    def __init__(self, config: ClusterConfig | None = None) -> None:
        self.config = config or ClusterConfig()
        self.client: Any = None
        self._cluster: Any = None

    def __enter__(self) -> Engine:
        from distributed import Client, LocalCluster

        cfg = self.config
        cfg.check()
        if cfg.address is None:
            n = cfg.workers or os.cpu_count() or 1
            # No dashboard; the scheduler's HTTP endpoint (health, metrics) on a free loopback port.
            self._cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
                                         dashboard_address=None, silence_logs=logging.ERROR,
                                         scheduler_kwargs={"dashboard": False, "dashboard_address": "127.0.0.1:0"},
                                         preload=["delta_control.sweep.worker_setup"])
            self.client = Client(self._cluster)
        else:
            try:
                self.client = Client(cfg.address, timeout=cfg.connect_timeout_s)
            except (OSError, TimeoutError) as exc:
                raise ClusterError(f"cannot connect to the Dask scheduler at {cfg.address}: {exc}") from None
            try:
                self.client.wait_for_workers(1, timeout=cfg.connect_timeout_s)
            except (TimeoutError, OSError):
                self.client.close()
                raise ClusterError(f"the Dask cluster at {cfg.address} has no workers "
                                   f"(waited {cfg.connect_timeout_s:g} s; start some with "
                                   f"`dask worker {cfg.address}`)") from None
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    def close(self) -> None:
        if self.client is not None:
            try:
                self.client.close()
            finally:
                self.client = None
        if self._cluster is not None:
            try:
                self._cluster.close()
            finally:
                self._cluster = None

    @property
    def worker_count(self) -> int:
        return len(self.client.scheduler_info(n_workers=-1)["workers"]) if self.client is not None else 0

    def worker_pids(self) -> dict[str, int]:
        """Worker address -> process id (for the tests and the benchmark)."""
        pids: dict[str, int] = self.client.run(os.getpid)
        return pids

    def as_completed(self, fn: Callable[[Any], Any], items: Sequence[Any]
                     ) -> Iterator[tuple[int, Any, BaseException | None]]:
        """Run ``fn`` on every item; yield ``(position, result, error)`` as each finishes.

        ``error`` is set when the task itself could not complete (e.g. its worker died more
        often than the scheduler allows); a task whose worker dies is otherwise re-run on
        another worker by the scheduler. Unfinished tasks are cancelled when the caller stops
        iterating (Ctrl-C included).
        """
        from distributed import as_completed

        futures = [self.client.submit(fn, item, pure=False) for item in items]
        where = {f.key: i for i, f in enumerate(futures)}
        try:
            for fut in as_completed(futures):
                i = where[fut.key]
                if fut.status == "finished":
                    yield i, fut.result(), None
                else:
                    yield i, None, fut.exception()
        finally:
            pending = [f for f in futures if not f.done()]
            if pending and self.client is not None:
                self.client.cancel(pending)

    def map(self, fn: Callable[[Any], Any], items: Sequence[Any]) -> list[tuple[Any, BaseException | None]]:
        """``fn`` on every item, results in the items' order."""
        out: list[tuple[Any, BaseException | None]] = [(None, None)] * len(items)
        for i, res, err in self.as_completed(fn, items):
            out[i] = (res, err)
        return out


__all__ = ["ClusterConfig", "ClusterError", "Engine", "parse_address", "probe_address"]
