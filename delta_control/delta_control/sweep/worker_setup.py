"""Preloaded into the local cluster's worker processes: they ignore SIGINT.

A Ctrl-C in a terminal reaches every process of the foreground group, the spawned Dask workers
included; without this each printed a KeyboardInterrupt traceback while the client was already
stopping the sweep. The client handles Ctrl-C (keeps the finished points, closes the cluster,
whose nannies then stop the workers).
"""

from __future__ import annotations

import signal
import threading
from typing import Any


def dask_setup(worker: Any) -> None:
    """Dask's preload hook (runs in the worker process, on its main thread)."""
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)
