"""Real-time scheduling for the threads that close a control loop (the hardware bridge, the
in-loop controller, the emulated driver firmware).

On a shared machine the loop's process competes with planners, recorders and clients; a burst
of their work (planning a move, a client starting up) delays the loop by tens of ms exactly when
a move starts. ``SCHED_FIFO`` lets the loop's threads preempt them. Linux allows it to root or
with ``CAP_SYS_NICE`` (or an ``rtprio`` limit); the kernel's RT throttling (95 % by default) keeps
a runaway loop from locking the machine -- where it is on: the project's VMs run with it off
(``/proc/sys/kernel/sched_rt_runtime_us`` equal to the period), so SCHED_FIFO threads that fill
both cores starve every normal process. Where it is not allowed the thread runs as before and
the caller logs why.
"""

from __future__ import annotations

import os

from delta_description.errors import ParameterError


def set_realtime_priority(priority: int, whole_process: bool = False, others_priority: int | None = None) -> str:
    """Run the *calling thread* (and the threads it starts from now on) under ``SCHED_FIFO`` at
    ``priority`` (1..99; 0 = leave the scheduling alone); with ``whole_process`` every thread the
    process has already started too (the DDS threads that deliver its messages: a loop whose
    messages wait for a normal thread to be scheduled gains little), at ``others_priority`` if
    given (1..``priority``), else at ``priority``. Returns what happened, for the log.

    A lower ``others_priority`` is for a loop that publishes from a SCHED_FIFO thread: the DDS
    threads it shares locks with (the writer's, taken by the threads that handle the readers'
    acknowledgements) must not wait behind normal processes -- a lock held by a starved normal
    thread stalls the loop (priority inversion; the likely cause of the 0.3 s stalls of ``delta hw``
    at 1 kHz under load before, docs/benchmarks.md) --, nor, at the loop's own priority, queue the
    loop's thread behind them (SCHED_FIFO threads of equal priority do not preempt each other).
    """
    if priority <= 0:
        return "normal scheduling"
    if not 1 <= priority <= 99:
        raise ParameterError(f"real-time priority must be 0 (off) or 1..99, got {priority}")
    others = priority if others_priority is None else int(others_priority)
    if whole_process and not 1 <= others <= priority:
        raise ParameterError(f"real-time priority of the other threads must be 1..{priority} (the loop's), "
                             f"got {others}")
    if not hasattr(os, "sched_setscheduler"):
        return f"SCHED_FIFO {priority} not available on this OS: normal scheduling"
    threads = 0
    if whole_process:
        for tid in os.listdir("/proc/self/task") if os.path.isdir("/proc/self/task") else ():
            try:
                os.sched_setscheduler(int(tid), os.SCHED_FIFO, os.sched_param(others))
                threads += 1
            except PermissionError as exc:  # without CAP_SYS_NICE: the same refusal as below
                return f"SCHED_FIFO {priority} refused ({exc.strerror or exc}): normal scheduling"
            except OSError:  # a thread that just ended
                continue
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except OSError as exc:  # PermissionError without CAP_SYS_NICE
        return f"SCHED_FIFO {priority} refused ({exc.strerror or exc}): normal scheduling"
    if not whole_process:
        return f"SCHED_FIFO priority {priority}"
    n_others = max(0, threads - 1)  # the calling thread was among those set
    if others == priority:
        return f"SCHED_FIFO priority {priority}, every thread of the process ({n_others} others)"
    return f"SCHED_FIFO priority {priority}, the process's {n_others} other threads at {others}"


__all__ = ["set_realtime_priority"]
