"""SCHED_FIFO for a loop's threads: the calling thread at the loop's priority, the process's other
threads (DDS) at theirs, threads started later inheriting the caller's. Run in a child process:
the scheduling of the test process itself stays as it is."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys

import pytest

from delta_description.errors import ParameterError
from delta_description.realtime import set_realtime_priority

CHILD = r"""
import json, os, threading
from delta_description.realtime import set_realtime_priority
started = threading.Event(); done = threading.Event()
def other():
    started.set(); done.wait()
before = threading.Thread(target=other); before.start(); started.wait()
note = set_realtime_priority(40, whole_process=True, others_priority=35)
started.clear(); after = threading.Thread(target=other); after.start(); started.wait()
prio = {"note": note, "main": os.sched_getparam(threading.get_native_id()).sched_priority,
        "before": os.sched_getparam(before.native_id).sched_priority,
        "after": os.sched_getparam(after.native_id).sched_priority,
        "policy_before": os.sched_getscheduler(before.native_id) == os.SCHED_FIFO}
done.set(); before.join(); after.join()
print(json.dumps(prio))
"""


@pytest.mark.skipif(not hasattr(os, "sched_setscheduler"), reason="SCHED_FIFO is Linux-only")
def test_the_loop_thread_above_the_threads_already_running() -> None:
    out = subprocess.run([sys.executable, "-c", CHILD], capture_output=True, text=True, timeout=30, check=True)
    got = json.loads(out.stdout)
    if "refused" in got["note"]:
        pytest.skip(f"SCHED_FIFO not allowed here: {got['note']}")
    # (the other threads: ours and whatever the imports started, numpy's BLAS pool among them)
    assert re.fullmatch(r"SCHED_FIFO priority 40, the process's [1-9]\d* other threads at 35", got["note"])
    assert got["policy_before"] and (got["main"], got["before"], got["after"]) == (40, 35, 40)


@pytest.mark.parametrize(("priority", "others", "message"), [
    (100, None, "real-time priority must be 0 (off) or 1..99, got 100"),
    (40, 41, "real-time priority of the other threads must be 1..40 (the loop's), got 41"),
    (40, 0, "real-time priority of the other threads must be 1..40 (the loop's), got 0"),
])
def test_bad_priorities_are_refused_before_anything_changes(priority: int, others: int | None, message: str) -> None:
    with pytest.raises(ParameterError, match=message.replace("(", r"\(").replace(")", r"\)")):
        set_realtime_priority(priority, whole_process=True, others_priority=others)
    assert os.sched_getscheduler(0) == os.SCHED_OTHER
