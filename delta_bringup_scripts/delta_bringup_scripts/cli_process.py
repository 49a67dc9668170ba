"""A ``delta`` subcommand running as its own process, its output collected line by line.

``delta demo`` drives ``delta sim`` this way, and the system tests drive ``delta sim``,
``delta hw`` and ``delta driver-emulator`` exactly as a user in another terminal would.
"""

from __future__ import annotations

import re
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path


def delta_executable() -> str:
    """The ``delta`` console script next to the running interpreter."""
    return str(Path(sys.executable).with_name("delta"))


def run_delta(args: Sequence[str], env: Mapping[str, str],
              timeout_s: float = 120.0) -> subprocess.CompletedProcess[str]:
    """``delta <args>`` run to its end (output captured), as a user types it in another terminal."""
    return subprocess.run([delta_executable(), *args], env=dict(env), capture_output=True, text=True,
                          timeout=timeout_s, check=False)


class DeltaProcess:
    """``delta <args>`` started at once, stdout and stderr merged into :attr:`lines`.

    Args:
        args: the subcommand and its arguments.
        env: the process environment (``delta_bringup_scripts.ros_env.ros_environment``).
        echo: called with each line as it arrives (e.g. to show it), or ``None``.
    """

    def __init__(self, args: Sequence[str], env: Mapping[str, str],
                 echo: Callable[[str], None] | None = None) -> None:
        self.args = list(args)
        self.proc = subprocess.Popen([delta_executable(), *self.args], env=dict(env), stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, text=True)
        self.lines: list[str] = []
        self._echo = echo
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        if self.proc.stdout is None:
            return
        for raw in self.proc.stdout:
            line = raw.rstrip()
            self.lines.append(line)
            if self._echo is not None:
                self._echo(line)

    def wait_for(self, pattern: str, timeout_s: float, start: int = 0) -> re.Match[str] | None:
        """The first output line from line ``start`` on (``len(lines)`` before an event: a line the
        event causes, not an earlier one alike) matching the regular expression ``pattern``,
        waiting up to ``timeout_s``; ``None`` if it did not come (or the process ended first)."""
        rx = re.compile(pattern)
        end = time.monotonic() + timeout_s
        seen = start
        while True:
            lines = self.lines
            for line in lines[seen:]:
                m = rx.search(line)
                if m:
                    return m
            seen = len(lines)
            if self.proc.poll() is not None and not self._reader.is_alive():
                return None
            if time.monotonic() > end:
                return None
            time.sleep(0.05)

    def expect(self, pattern: str, timeout_s: float, start: int = 0) -> re.Match[str]:
        """As :meth:`wait_for`, but raise ``DeltaError`` (with the output's tail) if it did not come."""
        m = self.wait_for(pattern, timeout_s, start)
        if m is None:
            from delta_description.errors import DeltaError

            raise DeltaError(f"{pattern!r} not seen in the output of delta {' '.join(self.args)} within "
                             f"{timeout_s:g} s:\n{self.tail()}")
        return m

    def tail(self, n: int = 40) -> str:
        """The last ``n`` output lines, for error messages."""
        return "\n".join(self.lines[-n:])

    def pids(self) -> dict[str, int]:
        """The node processes ``delta sim``/``delta hw`` reported (lines ``<name>_node pid N``)."""
        out = {}
        for line in self.lines:
            parts = line.split()
            if len(parts) == 3 and parts[1] == "pid" and parts[0].endswith("_node"):
                out[parts[0]] = int(parts[2])
        return out

    def stop(self, sig: int = signal.SIGINT, timeout_s: float = 30.0) -> int:
        """Send ``sig`` (Ctrl-C by default) unless it already ended; its exit code (killed after
        ``timeout_s``)."""
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
        try:
            return self.proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            return self.proc.wait(timeout=10)
        finally:
            self._reader.join(timeout=5)


__all__ = ["DeltaProcess", "delta_executable", "run_delta"]
