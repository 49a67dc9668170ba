"""``delta bench view``: what the live Foxglove view costs the lockstep suite.

One run of ``delta sim`` (lockstep, ctc, 1 kHz), the thesis circle requested over and over;
phases alternate without and with the view (``python -m delta_bringup_scripts.view.node`` and
the node Foxglove client of tests/js, decoding one message per topic and second, subscribed to
what Foxglove subscribes with the shipped layout, every tab open (``--client layout``, default:
:func:`~.layout.watched_topics`), to every channel (``--client all``, the worst case) or no client
(``--client none``)), each ``--phase`` s of wall time after ``--warmup`` s. Per phase: simulated
steps per wall second (``/clock`` advance / dt), and with the view the CPU the view and the client
used in the window (% of one core, from ``/proc``), the scene frames it drew, the messages it
forwarded per second and the scene messages the client received per second. The view's
own start-up is outside the measured windows.
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

from delta_bringup_scripts.cpu import cpu_time_s

JS = Path(__file__).resolve().parents[3] / "tests" / "js"


def _reader(proc: subprocess.Popen[str], sink: list[str]) -> threading.Thread:
    def run() -> None:
        assert proc.stdout is not None
        for line in proc.stdout:
            sink.append(line)
    t = threading.Thread(target=run, daemon=True)
    t.start()
    return t


def _wait_line(lines: list[str], pattern: str, timeout_s: float, proc: subprocess.Popen[str]) -> re.Match[str]:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        for line in list(lines):
            m = re.search(pattern, line)
            if m:
                return m
        if proc.poll() is not None:
            break
        time.sleep(0.05)
    raise RuntimeError(f"no line matching {pattern!r} within {timeout_s:g} s: {''.join(lines[-10:])}")


def _cpu_s(proc: subprocess.Popen[str] | None) -> float:
    return 0.0 if proc is None else cpu_time_s(proc.pid)


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="delta bench view", description=__doc__.split("\n\n")[0])
    parser.add_argument("--pairs", type=int, default=6,
                        help="phase pairs (without, with the view; default 6: this machine swings between phases by as "
                             "much as the effect, so many short pairs and their median)")
    parser.add_argument("--phase", type=float, default=8.0, metavar="S",
                        help="measured wall time per phase (default 8)")
    parser.add_argument("--warmup", type=float, default=3.0, metavar="S", help="settling time before each phase")
    parser.add_argument("--client", choices=("layout", "all", "none"), default="layout",
                        help="what the Foxglove client subscribes: the shipped layout's topics (default), every "
                             "channel, or no client at all")
    parser.add_argument("--poll-ms", type=float, default=None, metavar="MS",
                        help="the view's --poll-ms (default: the view's own)")
    args = parser.parse_args(argv)
    import rclpy
    from rclpy.signals import SignalHandlerOptions
    from rosgraph_msgs.msg import Clock
    from std_msgs.msg import String

    from delta_bringup_scripts.view.layout import watched_topics
    from delta_description.ros import interfaces as ifc

    node_exe = shutil.which("node")
    use_client = args.client != "none" and node_exe is not None and (JS / "node_modules").is_dir()
    topics = ["*"] if args.client == "all" else watched_topics()
    if use_client:
        print(f"delta bench view: the client subscribes {', '.join(topics)}", flush=True)
    if args.client != "none" and not use_client:
        print("delta bench view: node or tests/js/node_modules missing (npm ci in tests/js): no client", flush=True)
    sim_lines: list[str] = []
    sim = subprocess.Popen([sys.executable, "-m", "delta_bringup_scripts.cli", "sim"], stdout=subprocess.PIPE,
                           stderr=subprocess.STDOUT, text=True)
    _reader(sim, sim_lines)
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("delta_bench_view", start_parameter_services=False)
    clock = {"ns": 0}

    def on_clock(m: Any) -> None:
        clock["ns"] = m.clock.sec * 1_000_000_000 + m.clock.nanosec

    node.create_subscription(Clock, ifc.CLOCK, on_clock, ifc.CONTROL_QOS)
    pub = node.create_publisher(String, ifc.MOTION, ifc.GOAL_QOS)
    rows: list[dict[str, Any]] = []

    def spin_for(s: float) -> None:
        end = time.monotonic() + s
        while time.monotonic() < end:
            rclpy.spin_once(node, timeout_sec=0.05)

    try:
        _wait_line(sim_lines, r"Ctrl-C to stop", 90, sim)
        spin_for(1.0)
        for pair in range(args.pairs):
            for with_view in (False, True):
                pub.publish(String(data="circle"))
                view = client = None
                view_lines: list[str] = []
                client_lines: list[str] = []
                if with_view:
                    poll = [] if args.poll_ms is None else ["--poll-ms", str(args.poll_ms)]
                    view = subprocess.Popen([sys.executable, "-m", "delta_bringup_scripts.view.node", "--port", "0",
                                             *poll],
                                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
                    _reader(view, view_lines)
                    port = _wait_line(view_lines, r"serving ws://127\.0\.0\.1:(\d+)", 30, view).group(1)
                    if use_client:
                        client = subprocess.Popen([str(node_exe), str(JS / "view_client.mjs"), f"ws://127.0.0.1:{port}"],
                                                  stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                                  stderr=subprocess.STDOUT, text=True)
                        _reader(client, client_lines)
                        assert client.stdin is not None
                        client.stdin.write(json.dumps({"op": "subscribe", "topics": topics, "every_ms": 1000}) + "\n")
                        client.stdin.flush()
                spin_for(args.warmup)
                c0, t0, v0, k0 = clock["ns"], time.monotonic(), _cpu_s(view), _cpu_s(client)
                spin_for(args.phase)
                c1, t1, v1, k1 = clock["ns"], time.monotonic(), _cpu_s(view), _cpu_s(client)
                row: dict[str, Any] = {"pair": pair + 1, "view": with_view,
                                       "steps_per_s": (c1 - c0) / 1e6 / (t1 - t0)}  # 1 kHz: 1 step per ms
                if view is not None:
                    row["view_cpu_pct"] = 100 * (v1 - v0) / (t1 - t0)
                if client is not None:
                    row["client_cpu_pct"] = 100 * (k1 - k0) / (t1 - t0)
                if client is not None and client.stdin is not None:
                    client.stdin.write(json.dumps({"op": "counts"}) + "\n")
                    client.stdin.flush()
                    time.sleep(0.3)
                    counts = [json.loads(s) for s in client_lines if '"ev":"counts"' in s]
                    if counts:
                        row["client_scene_per_s"] = counts[-1]["counts"].get("/delta/scene", 0) / (
                            time.monotonic() - t0 + args.warmup)
                    client.stdin.write(json.dumps({"op": "close"}) + "\n")
                    client.stdin.flush()
                    client.wait(timeout=10)
                if view is not None:
                    view.terminate()
                    view.wait(timeout=20)
                    m = re.search(r"(\d+) frames drawn \((\d+) skipped\), (\d+) messages forwarded",
                                  "".join(view_lines))
                    if m:
                        row["frames"], row["skipped"] = int(m.group(1)), int(m.group(2))
                        row["forwarded_per_s"] = int(m.group(3)) / (args.phase + args.warmup)
                rows.append(row)
                extra = "".join(f", {k} {v:.1f}" if isinstance(v, float) else f", {k} {v}"
                                for k, v in row.items() if k not in ("pair", "view", "steps_per_s"))
                print(f"pair {row['pair']} {'with   ' if with_view else 'without'} view: "
                      f"{row['steps_per_s']:7.1f} steps/s{extra}", flush=True)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
        sim.terminate()
        sim.wait(timeout=30)
    off = [r["steps_per_s"] for r in rows if not r["view"]]
    on = [r["steps_per_s"] for r in rows if r["view"]]
    if off and on:
        mo, mn = sum(off) / len(off), sum(on) / len(on)
        change = sorted((b / a - 1) * 100 for a, b in zip(off, on, strict=False))
        mid = len(change) // 2
        median = change[mid] if len(change) % 2 else 0.5 * (change[mid - 1] + change[mid])
        print(f"lockstep steps/s: without view {mo:.1f}, with view {mn:.1f} ({(mn / mo - 1) * 100:+.1f} % of the "
              f"means); per pair: median {median:+.1f} %, from {change[0]:+.1f} to {change[-1]:+.1f} %", flush=True)
    return 0
