"""CPU time of processes and threads from Linux ``/proc`` (for the benchmarks' "% of a core")."""

from __future__ import annotations

import os
from pathlib import Path

_TICK = os.sysconf("SC_CLK_TCK")


def cpu_time_s(pid: int, tid: int | None = None) -> float:
    """User + system CPU time of process ``pid`` (every thread) or of its thread ``tid`` so far, s;
    0 once it is gone."""
    path = f"/proc/{pid}/stat" if tid is None else f"/proc/{pid}/task/{tid}/stat"
    try:
        fields = Path(path).read_text().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / _TICK


def thread_cpu_times_s(pid: int) -> dict[int, float]:
    """CPU time so far of each thread of process ``pid``, s, by thread id (a thread that ended meanwhile
    is left out)."""
    try:
        tids = [int(t) for t in os.listdir(f"/proc/{pid}/task")]
    except OSError:
        return {}
    return {tid: cpu_time_s(pid, tid) for tid in tids if Path(f"/proc/{pid}/task/{tid}").exists()}


__all__ = ["cpu_time_s", "thread_cpu_times_s"]
