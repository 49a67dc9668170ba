"""``delta bench record``: how many messages per second the recorder keeps without loss, where a
message's time goes, and read-back speed.

1. Writer alone: :class:`BagWriter` appending a real ``sensor_msgs/JointState`` CDR blob (6 joints),
   per chunk size / compression.
2. Per-message breakdown (``--breakdown``, on by default): a publisher process fills a deep
   subscription queue of this process over real DDS while nothing takes (at most 5,000: Fast
   DDS holds no more in a reader); then the same ``N`` queued messages are taken by each way of
   taking (rclpy's SingleThreadedExecutor as the old recorder spun it, the same on a lean node,
   the EventsExecutor with a message-only callback, a bare ``take_message`` loop, the recorder's
   own :meth:`RecorderNode.drain`), and the taken messages are written by each way of writing
   (the old per-message callback, :meth:`BagWriter.write`, :meth:`BagWriter.write_batch`, the
   mcap writer alone): microseconds per message of each part, best of ``--repeat``. The fill
   publisher's own rate shows what one publisher process can send.
3. Recorder over DDS: the recorder node runs as its own process (as under ``delta sim --record``)
   on a domain of its own; ``--publishers`` other processes publish JointState (6 joints, reliable,
   keep-last ``--publisher-depth`` = 1000 as the suite's control streams; pre-serialized bytes, so
   a publisher costs little) in phases of increasing rate, every message numbered in its stamp
   (``sec`` = phase, ``nanosec`` = publisher * 1e8 + k). After each phase every publisher waits
   (up to the gap) until the recorder acknowledged all its messages. The bag is then read back
   and every phase's recorded messages compared with what was published (distinct numbers, so
   duplicates would not count). Per phase: achieved publish rate, recorded, lost, the recorder
   process's CPU (of a core, per message, and its main thread's share), the publishers' CPU and
   the CPU of every process on the machine (other work sharing the cores shows there). A phase
   whose publishers fell 3 % short of the target is marked publisher-limited. The lossless rate
   is the highest achieved rate of a phase that lost nothing, every slower phase having lost
   nothing either; the recorder's summary line says how many of the lost messages DDS reported
   lost (samples the publishers' histories dropped before the recorder's reader acknowledged
   them) -- those never reached the recorder.
4. Read-back of that bag: :func:`read_bag` (stream + CRC) plus decoding, and ``rosbags``'
   ``AnyReader`` with deserialization, in messages per second.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import struct
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from delta_bringup_scripts.cpu import cpu_time_s

TOPIC = "/delta/bench"
TYPE = "sensor_msgs/msg/JointState"
#: nanosec = publisher index * STRIDE + k (k < STRIDE messages per publisher and phase).
STRIDE = 100_000_000
_STAMP = struct.Struct("<iI")  # header.stamp (sec, nanosec) right after the 4-byte CDR encapsulation


def joint_state_cdr(joints: int = 6) -> bytes:
    """A ``sensor_msgs/JointState`` of ``joints`` joints as CDR (rosbags' serializer: canonical bytes)."""
    import numpy as np
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    js, header, stamp = (store.types[t] for t in (TYPE, "std_msgs/msg/Header", "builtin_interfaces/msg/Time"))
    msg = js(header=header(stamp=stamp(sec=0, nanosec=0), frame_id=""), name=[f"j{i}" for i in range(joints)],
             position=np.full(joints, 0.1), velocity=np.full(joints, 0.2), effort=np.full(joints, 0.3))
    return bytes(store.serialize_cdr(msg, TYPE))


def stamp_of(data: bytes) -> tuple[int, int]:
    """``(sec, nanosec)`` of a JointState's header stamp, read from its CDR bytes."""
    sec, nsec = _STAMP.unpack_from(data, 4)
    return int(sec), int(nsec)


def _all_cpu() -> dict[int, float]:
    """pid -> CPU time so far (s) of every process on the machine (what else is using the cores;
    ``/proc/stat`` misses ticks on this VM, the per-process counts agree with each other)."""
    out: dict[int, float] = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            out[int(entry)] = cpu_time_s(int(entry))
    return out


def _cores_used(before: dict[int, float], after: dict[int, float], seconds: float) -> float:
    """Cores used by the processes alive at both samples, on average over ``seconds``."""
    return sum(after[p] - before[p] for p in after.keys() & before.keys()) / seconds


# ----- the publisher processes ----------------------------------------------------------------
def publisher_main(argv: list[str]) -> int:
    """A benchmark publisher (``python -m delta_bringup_scripts.bag.bench --publisher ...``).

    Prints ``ready`` once matched with a subscriber, waits for ``go T0`` on stdin (``T0``: a
    ``time.monotonic()`` instant, the same clock in every process), publishes phase ``i`` from
    ``T0 + i * (phase + gap)`` at ``rate / of`` messages per second (bursts as due, sleeping in
    between), then waits until every message is acknowledged and prints one JSON line per phase.
    ``--burst N``: publish N messages as fast as it can once matched, wait for the acknowledgements,
    print ``done`` and exit.
    """
    p = argparse.ArgumentParser(prog="delta bench record --publisher")
    p.add_argument("--publisher", type=int, required=True, help="index of this publisher")
    p.add_argument("--of", type=int, default=1, help="number of publishers sharing each rate")
    p.add_argument("--rates", type=float, nargs="*", default=[])
    p.add_argument("--phase", type=float, default=2.0)
    p.add_argument("--gap", type=float, default=1.0)
    p.add_argument("--burst", type=int, default=0)
    p.add_argument("--depth", type=int, default=1000)
    a = p.parse_args(argv)
    import rclpy
    from rclpy.duration import Duration
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState

    rclpy.init()
    node = rclpy.create_node(f"delta_bench_publisher_{a.publisher}", start_parameter_services=False)
    qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=a.depth, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.VOLATILE)
    pub = node.create_publisher(JointState, TOPIC, qos)
    publish = pub.handle.publish_raw
    buf = bytearray(joint_state_cdr())
    pack = _STAMP.pack_into
    base = a.publisher * STRIDE
    end = time.monotonic() + 60
    while pub.get_subscription_count() < 1 and time.monotonic() < end:
        time.sleep(0.02)
    if pub.get_subscription_count() < 1:
        print("no subscriber within 60 s", file=sys.stderr, flush=True)
        return 1
    if a.burst:
        t0 = time.perf_counter()
        for k in range(a.burst):
            pack(buf, 4, 0, base + k)
            publish(bytes(buf))
        dt = time.perf_counter() - t0
        pub.wait_for_all_acked(Duration(seconds=30))
        print(json.dumps({"sent": a.burst, "seconds": dt}), flush=True)
        print("done", flush=True)
        sys.stdin.readline()  # stay alive until told (the subscriber may still be matched with us)
        return 0
    print("ready", flush=True)
    line = sys.stdin.readline().split()
    if len(line) != 2 or line[0] != "go":
        return 1
    t_go = float(line[1])
    results = []
    for phase, total_rate in enumerate(a.rates):
        rate = total_rate / a.of
        n = round(rate * a.phase)
        t0 = t_go + phase * (a.phase + a.gap)
        while (rest := t0 - time.monotonic()) > 0:
            time.sleep(rest)
        sent = 0
        cpu0 = time.process_time()
        while sent < n:
            due = min(n, int((time.monotonic() - t0) * rate) + 1)
            while sent < due:
                pack(buf, 4, phase, base + sent)
                publish(bytes(buf))
                sent += 1
            if sent < n and (rest := t0 + sent / rate - time.monotonic()) > 0:
                time.sleep(rest)
        dt = time.monotonic() - t0
        cpu = time.process_time() - cpu0
        acked = pub.wait_for_all_acked(Duration(seconds=max(0.1, a.gap - 0.2)))
        results.append({"phase": phase, "sent": sent, "seconds": dt, "cpu_s": cpu, "acked": bool(acked)})
    for r in results:
        print(json.dumps(r), flush=True)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


def _start_publisher(env: dict[str, str], args: Sequence[str]) -> subprocess.Popen[str]:
    return subprocess.Popen([sys.executable, "-m", "delta_bringup_scripts.bag.bench", "--publisher", *args],
                            env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)


def _read_line(proc: subprocess.Popen[str], what: str) -> str:
    """The publisher's next line (blocking: the publisher gives up on its own, 60 s without a
    subscriber, 30 s without acknowledgements, and then exits, which ends the line)."""
    assert proc.stdout is not None
    line = proc.stdout.readline()
    if not line:
        raise RuntimeError(f"publisher (pid {proc.pid}) exited before saying {what!r}")
    return line.strip()


# ----- 1. the writer alone --------------------------------------------------------------------
def _writer_us(n: int, blob: bytes, directory: Path, **kw: Any) -> float:
    """Microseconds per :meth:`BagWriter.write` of ``blob`` (close included)."""
    from delta_bringup_scripts.bag.writer import BagWriter, qos_profile_dict

    w = BagWriter(directory, **kw)
    w.add_topic(TOPIC, TYPE, [qos_profile_dict()])
    t0 = time.perf_counter()
    for k in range(n):
        w.write(TOPIC, blob, 10**18 + k * 1000, 10**18 + k * 1000, k + 1)
    w.close()
    return 1e6 * (time.perf_counter() - t0) / n


# ----- 2. the per-message breakdown -----------------------------------------------------------
def _fill(env: dict[str, str], n: int,
          meanwhile: Callable[[], None] = lambda: None) -> tuple[subprocess.Popen[str], float]:
    """A publisher process puts ``n`` messages into our subscription; returns it once acknowledged,
    and the rate it published them at, msg/s. ``meanwhile`` runs once the publisher is started
    (the recorder node subscribes only once it sees a publisher)."""
    pub = _start_publisher(env, ["0", "--burst", str(n), "--depth", str(n)])
    meanwhile()
    burst = json.loads(_read_line(pub, "{...}"))
    if _read_line(pub, "done") != "done":
        raise RuntimeError("the fill publisher failed")
    return pub, burst["sent"] / burst["seconds"]


def _breakdown(env: dict[str, str], n: int, repeat: int, tmp: Path) -> list[tuple[str, float]]:
    """Per-message microseconds of each part of recording one message (see the module docstring)."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState

    from delta_bringup_scripts.bag.writer import BagWriter, qos_profile_dict

    # Fast DDS holds at most ~5,000 samples per reader whatever the depth (deeper: the rest waits
    # in the publisher for retransmission), so n <= 5,000 are all queued before the clock starts.
    qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=n, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.VOLATILE)
    out: list[tuple[str, float]] = []
    taken: list[tuple[bytes, dict[str, Any]]] = []
    publisher_rates: list[float] = []

    def run(label: str, lean: bool, how: str) -> None:
        """Best of ``repeat`` fills of ``n`` messages, each taken the way ``how`` says."""
        best = float("inf")
        short = ""
        got = [0]

        def on_msg(data: bytes, info: dict[str, Any]) -> None:
            got[0] += 1

        def on_msg_only(data: bytes) -> None:
            got[0] += 1

        for _ in range(repeat):
            got[0] = 0
            kw: dict[str, Any] = {"start_parameter_services": False} if lean else {}
            node = rclpy.create_node("delta_bench_breakdown", **kw)
            if not lean:  # the old recorder: rescan, flush and matched-file timers
                for period in (0.5, 0.05, 0.05):
                    node.create_timer(period, lambda: None)
            cb: Any = on_msg_only if how == "events" else on_msg
            sub = node.create_subscription(JointState, TOPIC, cb, qos, raw=True)
            pub, rate = _fill(env, n)
            publisher_rates.append(rate)
            try:
                t0 = time.perf_counter()
                if how in ("single", "events"):
                    from rclpy.experimental import EventsExecutor

                    ex: Any = SingleThreadedExecutor() if how == "single" else EventsExecutor()
                    ex.add_node(node)
                    while got[0] < n and time.perf_counter() - t0 < 60:
                        ex.spin_once(timeout_sec=0.1)
                    ex.shutdown()
                else:
                    taken.clear()
                    take = sub.handle.take_message
                    while len(taken) < n:
                        r = take(JointState, True)
                        if r is None:
                            break
                        taken.append(r)
                    got[0] = len(taken)
                dt = time.perf_counter() - t0
            finally:
                assert pub.stdin is not None
                pub.stdin.close()
                pub.wait(timeout=30)
                node.destroy_node()
            best = min(best, 1e6 * dt / max(1, got[0]))
            if got[0] != n:
                short = f" (only {got[0]} of {n} queued)"
        out.append((label + short, best))

    run("SingleThreadedExecutor.spin_once(0.1), node with parameter services + 3 timers (old recorder)",
        False, "single")
    run("SingleThreadedExecutor.spin_once(0.1), lean node (no parameter services, no timers)", True, "single")
    try:
        run("EventsExecutor.spin_once(0.1), message-only raw callback (no message info)", True, "events")
    except Exception as exc:  # reported, the breakdown goes on
        out.append((f"EventsExecutor: failed: {type(exc).__name__}: {exc}", float("nan")))
    run("take_message(raw=True) in a loop (no executor)", True, "take")
    def recorder_drain() -> None:
        """The recorder's own hot path: RecorderNode.drain (take_message + write_batch) of a full queue."""
        from delta_bringup_scripts.bag.recorder_node import RecorderNode

        best = float("inf")
        for k in range(repeat):
            w = BagWriter(tmp / f"drain{k}")
            node = RecorderNode(w, [TOPIC], depth=n)

            def subscribe(node: RecorderNode = node) -> None:
                end = time.monotonic() + 30
                while TOPIC not in node.subscribed and time.monotonic() < end:
                    node.rescan()
                    time.sleep(0.02)

            pub, rate = _fill(env, n, subscribe)
            publisher_rates.append(rate)
            try:
                t0 = time.perf_counter()
                got = node.drain()
                dt = time.perf_counter() - t0
            finally:
                assert pub.stdin is not None
                pub.stdin.close()
                pub.wait(timeout=30)
                w.close()
                node.destroy_node()
                shutil.rmtree(tmp / f"drain{k}", ignore_errors=True)
            best = min(best, 1e6 * dt / max(1, got))
        out.append(("RecorderNode.drain: take_message + write_batch, the new recorder's path (first batch "
                    "registers the channel)", best))

    recorder_drain()
    best = max(publisher_rates)
    out.append((f"one publisher process filling the queue (raw bytes, as fast as it can): {best:,.0f} msg/s "
                "at best", 1e6 / best))

    # Writing the taken messages, each way (no DDS from here on).
    def old_callback(w: BagWriter) -> Callable[[bytes, dict[str, Any]], None]:
        def cb(data: bytes, info: dict[str, Any]) -> None:  # the old RecorderNode._on_message
            if TOPIC not in w.topics:
                w.add_topic(TOPIC, TYPE, [qos_profile_dict()])
            received = int(info.get("received_timestamp") or time.time_ns())
            w.write(TOPIC, data, received, int(info.get("source_timestamp") or 0),
                    info.get("publication_sequence_number"))
        return cb

    def timed(label: str, fn: Callable[[BagWriter], None], **kw: Any) -> None:
        best = float("inf")
        for k in range(repeat):
            d = tmp / f"w{len(out)}_{k}"
            w = BagWriter(d, **kw)
            t0 = time.perf_counter()
            fn(w)
            w.close()
            best = min(best, 1e6 * (time.perf_counter() - t0) / len(taken))
            shutil.rmtree(d, ignore_errors=True)
        out.append((label, best))

    def per_message_callback(w: BagWriter) -> None:
        cb = old_callback(w)
        for data, info in taken:
            cb(data, info)

    def per_message_write(w: BagWriter) -> None:
        w.add_topic(TOPIC, TYPE, [qos_profile_dict()])
        for data, info in taken:
            w.write(TOPIC, data, info["received_timestamp"], info["source_timestamp"],
                    info["publication_sequence_number"])

    def batches(w: BagWriter) -> None:
        w.add_topic(TOPIC, TYPE, [qos_profile_dict()])
        for i in range(0, len(taken), 100):
            w.write_batch(TOPIC, [(info["received_timestamp"], data, info["source_timestamp"],
                                   info["publication_sequence_number"]) for data, info in taken[i:i + 100]])

    def mcap_only(w: BagWriter) -> None:
        w.add_topic(TOPIC, TYPE, [qos_profile_dict()])
        add = w._mcap.add_message  # the mcap writer's own cost
        for k, (data, info) in enumerate(taken):
            add(1, info["received_timestamp"], data, info["source_timestamp"], k)

    if taken:
        timed("old per-message callback (info.get, topic check) + BagWriter.write", per_message_callback)
        timed("BagWriter.write per message", per_message_write)
        timed("BagWriter.write_batch, batches of 100 (tuples built from the infos)", batches)
        timed("mcap Writer.add_message alone (chunk 256 KiB, no compression)", mcap_only)
        timed("mcap Writer.add_message alone, lz4 chunks", mcap_only, compression="lz4")
    return out


# ----- 3. the recorder over DDS ---------------------------------------------------------------
def _recorder_threads(pid: int) -> list[int]:
    try:
        return [int(t) for t in os.listdir(f"/proc/{pid}/task")]
    except OSError:
        return []


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["--publisher"]:
        return publisher_main(argv)
    parser = argparse.ArgumentParser(prog="delta bench record", description=__doc__.split("\n\n")[0])
    parser.add_argument("--rates", type=float, nargs="*",
                        default=[5000, 10000, 15000, 20000, 25000, 30000, 40000],
                        help="total publish rates to try, msg/s (default 5000 ... 40000; none: skip)")
    parser.add_argument("--phase", type=float, default=2.0, metavar="S", help="seconds per rate (default 2)")
    parser.add_argument("--gap", type=float, default=1.5, metavar="S",
                        help="pause after each phase: acknowledgements, recorder catching up (default 1.5)")
    parser.add_argument("--publishers", type=int, default=1, metavar="P",
                        help="publisher processes sharing each rate (default 1)")
    parser.add_argument("--publisher-depth", type=int, default=1000, metavar="N",
                        help="keep-last depth of the publishers (default 1000, as the suite's control streams): a "
                             "sample the recorder has not acknowledged when N newer ones are published is lost")
    parser.add_argument("--recorder-arg", action="append", default=[], metavar="ARG",
                        help="extra argument for the recorder (repeatable, e.g. --recorder-arg=--compression=lz4)")
    parser.add_argument("--recorder-module", default="delta_bringup_scripts.bag.recorder_node",
                        help="module run as the recorder (python -m MODULE DIR ...), to compare versions")
    parser.add_argument("--writer-messages", type=int, default=100_000, help="messages for the writer-only test")
    parser.add_argument("--breakdown", action=argparse.BooleanOptionalAction, default=True,
                        help="measure the per-message breakdown (default on)")
    parser.add_argument("--breakdown-messages", type=int, default=4000,
                        help="messages queued per breakdown measurement, <= 5000 (default 4000)")
    parser.add_argument("--repeat", type=int, default=3, help="breakdown: best of this many (default 3)")
    parser.add_argument("--keep", type=Path, default=None, metavar="DIR", help="keep the bag in DIR")
    args = parser.parse_args(argv)

    from delta_bringup_scripts.ros_env import allocate_domain_id, ros_environment

    lease = allocate_domain_id()
    env = ros_environment(domain_id=lease.domain_id)
    os.environ.update(env)
    tmp = Path(tempfile.mkdtemp(prefix="delta_bench_record_"))
    blob = joint_state_cdr()
    print(f"delta bench record (ROS_DOMAIN_ID {lease.domain_id}, {os.cpu_count()} CPUs, JointState of 6 joints, "
          f"{len(blob)} B; load average {os.getloadavg()[0]:.2f})", flush=True)
    n = args.writer_messages
    print(f"  writer alone, {n} messages (us per message, close included):")
    for label, kw in (("chunk 256 KiB, no compression (default)", {}),
                      ("chunk 256 KiB, lz4", {"compression": "lz4"}),
                      ("chunk 64 KiB, no compression", {"chunk_size": 64 * 1024}),
                      ("chunk 1 MiB, no compression", {"chunk_size": 1024 * 1024})):
        us = _writer_us(n, blob, tmp / f"writer{len(label)}", **kw)
        print(f"    {label:42s} {us:6.2f} us  ({1e6 / us:9,.0f} msg/s)", flush=True)

    import rclpy

    rclpy.init()
    try:
        if args.breakdown:
            print(f"  per-message breakdown, {args.breakdown_messages} queued messages (real DDS from a "
                  f"publisher process; us per message, best of {args.repeat}):", flush=True)
            for label, us in _breakdown(env, args.breakdown_messages, args.repeat, tmp):
                print(f"    {us:7.2f} us  {label}", flush=True)
    finally:
        rclpy.try_shutdown()

    code = _over_dds(args, env, tmp) if args.rates else 0
    if args.keep is not None and (tmp / "bench").is_dir():
        shutil.copytree(tmp / "bench", args.keep / "bench", dirs_exist_ok=True)
    shutil.rmtree(tmp, ignore_errors=True)
    lease.release()
    return code


def _over_dds(args: argparse.Namespace, env: dict[str, str], tmp: Path) -> int:
    from delta_bringup_scripts.bag.reader import read_bag

    ready = tmp / "ready"
    log = open(tmp / "recorder.log", "w")  # noqa: SIM115 -- closed below
    rec = subprocess.Popen([sys.executable, "-m", args.recorder_module, str(tmp), "--name", "bench",
                            "--topics", TOPIC, "--ready-file", str(ready), *args.recorder_arg],
                           env=env, stdout=log, stderr=subprocess.STDOUT)
    pubs: list[subprocess.Popen[str]] = []
    try:
        end = time.monotonic() + 60
        while not ready.is_file() and time.monotonic() < end and rec.poll() is None:
            time.sleep(0.05)
        if not ready.is_file():
            print("  the recorder did not start", file=sys.stderr)
            return 1
        rates = [str(r) for r in args.rates]
        for i in range(args.publishers):
            pubs.append(_start_publisher(env, [str(i), "--of", str(args.publishers), "--rates", *rates,
                                               "--phase", str(args.phase), "--gap", str(args.gap),
                                               "--depth", str(args.publisher_depth)]))
        for p in pubs:
            if _read_line(p, "ready") != "ready":
                raise RuntimeError("a publisher failed")
        time.sleep(0.5)
        t_go = time.monotonic() + 0.5
        for p in pubs:
            assert p.stdin is not None
            p.stdin.write(f"go {t_go}\n")
            p.stdin.flush()
        threads = _recorder_threads(rec.pid)
        cpu: list[dict[str, float]] = []
        for phase in range(len(args.rates)):
            t0 = t_go + phase * (args.phase + args.gap)
            while (rest := t0 - time.monotonic()) > 0:
                time.sleep(rest)
            m0, w0 = _all_cpu(), time.monotonic()
            r0, main0 = cpu_time_s(rec.pid), cpu_time_s(rec.pid, rec.pid)
            time.sleep(args.phase + args.gap - 0.05)
            m1, w1 = _all_cpu(), time.monotonic()
            r1, main1 = cpu_time_s(rec.pid), cpu_time_s(rec.pid, rec.pid)
            cpu.append({"rec": r1 - r0, "main": main1 - main0, "span": w1 - w0,
                        "machine": _cores_used(m0, m1, w1 - w0)})
        results: list[list[dict[str, Any]]] = []
        for p in pubs:
            lines = [json.loads(_read_line(p, "{...}")) for _ in args.rates]
            results.append(lines)
            p.wait(timeout=30)
    finally:
        for p in pubs:
            if p.poll() is None:
                p.kill()
        rec.send_signal(signal.SIGINT)
        try:
            rec.wait(timeout=30)
        finally:
            log.close()
    print((tmp / "recorder.log").read_text().strip().replace("\n", "\n    | "), flush=True)
    t0 = time.perf_counter()
    bag = read_bag(tmp / "bench")
    t_read = time.perf_counter() - t0
    seen: list[set[int]] = [set() for _ in args.rates]
    dups = [0] * len(args.rates)
    for m in bag.messages:
        sec, nsec = stamp_of(m.data)
        if nsec in seen[sec]:
            dups[sec] += 1
        seen[sec].add(nsec)
    t0 = time.perf_counter()
    decode = bag.decode
    for m in bag.messages:
        decode(m)
    t_decode = time.perf_counter() - t0
    print(f"  recorder over DDS ({len(threads)} threads; {args.publishers} publisher process(es), reliable "
          f"keep-last {args.publisher_depth}; {args.phase:g} s phases; CPU in % of one core: the recorder over "
          f"the phase and the {args.gap:g} s after it, the publishers over the phase):")
    print("    target msg/s | published at msg/s | recorded | lost | recorder CPU %, us/msg (main thread) "
          "| publishers CPU % | all processes (cores)")
    lossless = 0.0
    clean = True
    for i, rate in enumerate(args.rates):
        sent = sum(r[i]["sent"] for r in results)
        ach = sent / max(r[i]["seconds"] for r in results)
        got = len(seen[i])
        lost = sent - got
        c = cpu[i]
        pub_cpu = sum(r[i]["cpu_s"] for r in results) / args.phase
        acked = all(r[i]["acked"] for r in results)
        note = "" if ach >= 0.97 * rate else "  (publisher-limited)"
        note += "" if acked else "  (not all acknowledged)"
        note += f"  ({dups[i]} duplicates)" if dups[i] else ""
        print(f"    {rate:12,.0f} | {ach:18,.0f} | {got:8d} | {lost:6d} ({100.0 * lost / max(1, sent):5.2f} %) | "
              f"{100 * c['rec'] / c['span']:5.1f} %, {1e6 * c['rec'] / max(1, got):6.1f} us "
              f"({1e6 * c['main'] / max(1, got):5.1f}) | {100 * pub_cpu:5.1f} % | {c['machine']:.2f}{note}",
              flush=True)
        if lost == 0 and clean:
            lossless = max(lossless, ach)
        else:
            clean = False
    print(f"  lossless recording rate: {lossless:,.0f} msg/s (highest phase with no loss, every slower one "
          "lossless too)", flush=True)
    reported = [ln for ln in (tmp / "recorder.log").read_text().splitlines() if "reported lost by DDS" in ln]
    if reported:
        print(f"  the recorder's own count: {reported[-1].split(': ', 1)[-1]}", flush=True)
    n = len(bag.messages)
    print(f"  read-back, delta reader: {n / t_read:,.0f} msg/s raw (stream + CRC), "
          f"{n / (t_read + t_decode):,.0f} msg/s with decoding ({n} messages, "
          f"{bag.info.file_size / 1e6:.1f} MB)")
    from rosbags.highlevel import AnyReader

    t0 = time.perf_counter()
    k = 0
    with AnyReader([tmp / "bench"]) as r:
        for c_, _, raw in r.messages():
            r.deserialize(raw, c_.msgtype)
            k += 1
    print(f"  read-back, rosbags AnyReader + deserialize: {k / (time.perf_counter() - t0):,.0f} msg/s", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
