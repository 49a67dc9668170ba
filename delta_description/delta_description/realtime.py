"""Real-time scheduling for the threads that close a control loop (the hardware bridge, the
in-loop controller, the emulated driver firmware).

On a shared machine the loop's process competes with planners, recorders and clients; a burst
of their work (planning a move, a client starting up) delays the loop by tens of ms exactly when
a move starts. ``SCHED_FIFO`` lets the loop's threads preempt them. Linux allows it to root or
with ``CAP_SYS_NICE`` (or an ``rtprio`` limit); the kernel's RT throttling (95 % by default) keeps
a runaway loop from locking the machine. Where it is not allowed the thread runs as before and
the caller logs why.
"""

from __future__ import annotations

import os

from delta_description.errors import ParameterError


def set_realtime_priority(priority: int, whole_process: bool = False) -> str:
    """Run the *calling thread* (and the threads it starts from now on) under ``SCHED_FIFO`` at
    ``priority`` (1..99; 0 = leave the scheduling alone); with ``whole_process`` every thread the
    process has already started too (the DDS threads that deliver its messages: a loop whose
    messages wait for a normal thread to be scheduled gains little). Returns what happened, for the log."""
    if priority <= 0:
        return "normal scheduling"
    if not 1 <= priority <= 99:
        raise ParameterError(f"real-time priority must be 0 (off) or 1..99, got {priority}")
    if not hasattr(os, "sched_setscheduler"):
        return f"SCHED_FIFO {priority} not available on this OS: normal scheduling"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except OSError as exc:  # PermissionError without CAP_SYS_NICE
        return f"SCHED_FIFO {priority} refused ({exc.strerror or exc}): normal scheduling"
    if not whole_process:
        return f"SCHED_FIFO priority {priority}"
    threads = 1
    for tid in os.listdir("/proc/self/task") if os.path.isdir("/proc/self/task") else ():
        try:
            os.sched_setscheduler(int(tid), os.SCHED_FIFO, os.sched_param(priority))
            threads += 1
        except OSError:  # a thread that just ended
            continue
    return f"SCHED_FIFO priority {priority}, every thread of the process ({threads - 1})"


__all__ = ["set_realtime_priority"]
