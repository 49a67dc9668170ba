"""The ``delta`` command: one entry point, one subcommand per job.

Each subcommand lives in ``delta_bringup_scripts/commands/<name>.py`` and defines
``HELP`` (one line), ``add_arguments(parser)`` and ``run(args) -> int``. Command modules
import the heavy libraries (Pinocchio, rclpy) only inside ``run``, so ``delta --help`` is fast.

Exit codes: what ``run`` returns; 2 for a :class:`~delta_description.errors.DeltaError` (its
message on stderr); 130 for Ctrl-C (SIGINT) and 143 for SIGTERM (``timeout``, ``kill``), with one
line saying so and no traceback, whichever command was running.
"""

from __future__ import annotations

import argparse
import importlib
import signal
import sys
import threading
from types import ModuleType

from delta_description.errors import DeltaError

#: Subcommand name -> module under delta_bringup_scripts.commands, in --help order.
COMMANDS: dict[str, str] = {
    "robot": "robot",
    "urdf": "urdf",
    "bench": "bench",
    "ik": "ik",
    "fk": "fk",
    "workspace": "workspace",
    "demo": "demo",
    "run": "run",
    "report": "report",
    "sweep": "sweep",
    "tune": "tune",
    "sim": "sim",
    "hw": "hw",
    "driver-emulator": "driver_emulator",
    "target": "target",
    "circle": "circle",
    "pick-place": "pick_place",
    "home": "home",
    "stop": "stop",
    "conveyor": "conveyor",
    "record": "record",
    "replay": "replay",
    "analyze": "analyze",
    "bag": "bag",
    "view": "view",
}


def _load(module: str) -> ModuleType:
    return importlib.import_module(f"delta_bringup_scripts.commands.{module}")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="delta",
        description="Drive, simulate, benchmark and inspect 3-DOF Delta robots.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name, module in COMMANDS.items():
        mod = _load(module)
        p = sub.add_parser(name, help=mod.HELP, description=mod.HELP)
        mod.add_arguments(p)
        p.set_defaults(_run=mod.run)
    return parser


def _ros_shutdown(exc: BaseException) -> bool:
    """``exc`` is rclpy's ExternalShutdownException (its own signal handler shut the context down
    under a spinning call: a command that left rclpy's handlers installed got SIGINT / SIGTERM)."""
    executors = sys.modules.get("rclpy.executors")
    return executors is not None and isinstance(exc, executors.ExternalShutdownException)


def main(argv: list[str] | None = None) -> int:
    from delta_bringup_scripts.supervisor import Shutdown, handle_signals

    parser = build_parser()
    args = parser.parse_args(argv)
    # SIGTERM ends a command as Ctrl-C does (an exception in the main thread: clean-up runs);
    # commands that supervise processes (delta sim, delta hw) install their own handlers.
    in_main = threading.current_thread() is threading.main_thread()
    restore = handle_signals((signal.SIGTERM,)) if in_main else None
    name = f"delta {args.command}"
    try:
        code: int = args._run(args)
    except DeltaError as exc:
        print(f"{name}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{name}: interrupted (SIGINT)", file=sys.stderr)
        return 128 + signal.SIGINT
    except Shutdown as exc:
        print(f"{name}: {'interrupted' if exc.signum == signal.SIGINT else 'stopped'} ({exc})", file=sys.stderr)
        return exc.exit_code
    except Exception as exc:
        if not _ros_shutdown(exc):
            raise
        print(f"{name}: stopped (signal)", file=sys.stderr)
        return 128 + signal.SIGINT
    finally:
        if restore is not None:
            restore()
    return code


if __name__ == "__main__":
    sys.exit(main())
