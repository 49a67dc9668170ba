"""Bringup of the node suite: which nodes, with which parameters, started how.

:func:`suite_parameters` turns the user's choices (controller, time mode, robot, scenario, ...)
into one consistent parameter set per node (same rate, robot, start pose and time mode for all;
the trajectory node's preview length from the controller's needs). :func:`start_processes`
starts every node as its own process (a parameters file in the build tree, the ROS environment
of :mod:`delta_bringup_scripts.ros_env`), :func:`make_nodes` builds the same nodes in this
process for ``--single-process``, and :func:`wait_connected` blocks until every topic link of
the pipeline is matched.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from delta_bringup_scripts.ros_env import build_dir
from delta_bringup_scripts.supervisor import Supervisor
from delta_description.errors import DeltaError


@dataclass(frozen=True)
class NodeSpec:
    """One node of the suite: its ROS name, its module (``python -m``) and its class."""

    name: str
    module: str
    cls: str


PLANT = NodeSpec("plant_node", "delta_sim.nodes.plant_node", "PlantNode")
IK = NodeSpec("ik_node", "delta_kinematics.nodes.ik_node", "IKNode")
CONTROLLER = NodeSpec("controller_node", "delta_control.nodes.controller_node", "ControllerNode")
TRAJECTORY = NodeSpec("trajectory_node", "delta_control.nodes.trajectory_node", "TrajectoryNode")
SUITE: tuple[NodeSpec, ...] = (PLANT, IK, CONTROLLER, TRAJECTORY)


@dataclass(frozen=True)
class SuiteConfig:
    """The user's choices for one bringup."""

    controller: str = "ctc"
    time_mode: str = "lockstep"
    robot: str = "thesis_delta"
    rate_hz: float = 1000.0
    actuation: str | None = None
    scenario: str = ""
    scenario_short: bool = False
    payload_kg: float = 0.0
    model_error: float = 0.0
    initial_position_rad: tuple[float, float, float] | None = None
    max_steps: int = 0
    start_paused: bool = False
    #: The plant node's joint backend: "sim" or "serial" (the motor drivers: ``delta hw``), and
    #: further plant parameters for it (serial port, joint calibration, ...) as (name, value) pairs.
    backend: str = "sim"
    plant_extra: tuple[tuple[str, Any], ...] = ()
    #: Close the loop inside the plant node (realtime only: no DDS hop between measurement and
    #: command, see delta_control.loop); False runs the controller node.
    controller_in_loop: bool = False
    #: Further trajectory-node parameters as (name, value) pairs (``delta hw``: gentler motion timing).
    trajectory_extra: tuple[tuple[str, Any], ...] = ()
    #: Further IK-node parameters as (name, value) pairs.
    ik_extra: tuple[tuple[str, Any], ...] = ()
    #: Further controller-node parameters as (name, value) pairs.
    controller_extra: tuple[tuple[str, Any], ...] = ()
    #: The bringup drives the plant node's lifecycle (configure, activate) and prints it; False:
    #: the plant configures and activates itself at start-up (``autostart``).
    managed: bool = False
    #: A gain file (``delta tune``) for the controller node ('' = the controller's defaults).
    gains_file: str = ""

    def __post_init__(self) -> None:
        if self.controller_in_loop and self.time_mode != "realtime":
            raise DeltaError("the controller runs inside the plant loop in realtime mode only; lockstep runs the "
                             f"controller node (time_mode = {self.time_mode!r})")
        if self.controller_in_loop and self.gains_file:
            raise DeltaError(f"a gain file ({self.gains_file}) is read by the controller node; the controller in the "
                             "plant loop takes its defaults: add --controller-node")
        if self.controller_in_loop and self.scenario:
            raise DeltaError(f"scenario {self.scenario!r} plays with the controller node: drop the in-loop "
                             "controller (delta sim --controller-node)")

    @property
    def nodes(self) -> tuple[NodeSpec, ...]:
        """The nodes this bringup starts (no controller node when the plant closes the loop)."""
        return tuple(n for n in SUITE if not (self.controller_in_loop and n is CONTROLLER))


def suite_parameters(cfg: SuiteConfig) -> dict[str, dict[str, Any]]:
    """Parameters of every node for ``cfg``: node name -> {parameter: value}."""
    from delta_control.loop import build_controller, preview_steps_needed
    from delta_control.scenarios import SCENARIOS
    from delta_description import load_robot
    from delta_kinematics import DeltaKinematics

    robot = load_robot(cfg.robot)
    actuation = cfg.actuation
    if cfg.scenario:
        if cfg.scenario not in SCENARIOS:
            raise DeltaError(f"unknown scenario {cfg.scenario!r}; available: {sorted(SCENARIOS)}")
        setup = SCENARIOS[cfg.scenario].build(robot, DeltaKinematics.from_robot(robot), cfg.scenario_short)
        start = np.asarray(setup.initial_theta, dtype=np.float64)
        actuation = actuation or setup.mode
        preview_wanted = setup.preview
    else:
        start = np.full(3, 0.5) if cfg.initial_position_rad is None else np.asarray(cfg.initial_position_rad)
        actuation = actuation or "torque"
        preview_wanted = True
    start_list = [float(x) for x in start]
    common = {"robot": cfg.robot, "time_mode": cfg.time_mode, "rate_hz": float(cfg.rate_hz)}
    ctrl = {**common, "controller": cfg.controller, "actuation": actuation, "model_error": float(cfg.model_error),
            "initial_position_rad": start_list, "scenario": cfg.scenario, "scenario_short": cfg.scenario_short,
            **({"gains_file": cfg.gains_file} if cfg.gains_file else {})}
    from delta_description.ros.params import load_defaults

    full_ctrl = {**load_defaults("delta_control", CONTROLLER.name), **ctrl}
    controller, _ = build_controller(full_ctrl, round(1e9 / cfg.rate_hz) * 1e-9)
    preview = preview_steps_needed(controller) if preview_wanted else 0
    in_loop = {"controller": cfg.controller, "controller_model_error": float(cfg.model_error)} \
        if cfg.controller_in_loop else {}
    out = {
        PLANT.name: {**common, "actuation": actuation, "initial_position_rad": start_list,
                     "payload_kg": float(cfg.payload_kg), "max_steps": int(cfg.max_steps),
                     "start_paused": bool(cfg.start_paused), "backend": cfg.backend, "autostart": not cfg.managed,
                     **in_loop,
                     **dict(cfg.plant_extra)},
        IK.name: {"robot": cfg.robot, **dict(cfg.ik_extra)},
        CONTROLLER.name: {**ctrl, **dict(cfg.controller_extra)},
        TRAJECTORY.name: {**common, "preview_steps": preview, "initial_position_rad": start_list,
                          "scenario": cfg.scenario, "scenario_short": cfg.scenario_short,
                          **dict(cfg.trajectory_extra)},
    }
    return {n.name: out[n.name] for n in cfg.nodes}


class _NoAliasDumper(yaml.SafeDumper):
    """rcl's parameter-file parser refuses YAML anchors/aliases: write every value out."""

    def ignore_aliases(self, data: Any) -> bool:
        return True


def write_params_file(params: Mapping[str, Mapping[str, Any]], path: Path | None = None) -> Path:
    """Write ``params`` as a ROS 2 parameters file (``node: ros__parameters: {...}``)."""
    if path is None:
        d = build_dir() / "bringup"
        d.mkdir(parents=True, exist_ok=True)
        path = d / f"params_{time.strftime('%Y%m%d_%H%M%S')}_{id(params):x}.yaml"
    from delta_description.settings import nest

    data = {name: {"ros__parameters": nest(p)} for name, p in params.items()}
    path.write_text(yaml.dump(data, Dumper=_NoAliasDumper, sort_keys=False), encoding="utf-8")
    return path


def start_processes(sup: Supervisor, params_file: Path, nodes: tuple[NodeSpec, ...] = SUITE) -> None:
    """Start each node as ``python -m <module> --ros-args --params-file <file>`` under ``sup``."""
    for spec in nodes:
        sup.start(spec.name, [sys.executable, "-m", spec.module, "--ros-args", "--params-file", str(params_file)])


def make_nodes(params: Mapping[str, Mapping[str, Any]], nodes: tuple[NodeSpec, ...] = SUITE,
               context: Any = None) -> list[Any]:
    """Build the nodes in this process (``--single-process``), with ``params`` as overrides."""
    import importlib

    from rclpy.parameter import Parameter

    out = []
    for spec in nodes:
        cls = getattr(importlib.import_module(spec.module), spec.cls)
        overrides = [Parameter(k, value=v) for k, v in params.get(spec.name, {}).items()]
        out.append(cls(parameter_overrides=overrides, context=context))
    return out


def pipeline_links(actuation: str, lockstep: bool, controller_in_loop: bool = False) -> list[str]:
    """Topics that need a publisher and a subscriber for the pipeline to be connected."""
    from delta_description.ros import interfaces as ifc

    links = [ifc.CARTESIAN_SETPOINT, ifc.JOINT_SETPOINT]
    if not controller_in_loop:  # in the loop, the plant publishes its commands for recorders only
        links += [ifc.JOINT_STATES, ifc.command_topic(actuation)]
    if lockstep:
        links.append(ifc.CLOCK)
    return links


def wait_connected(node: Any, topics: list[str], node_names: list[str], timeout_s: float,
                   sup: Supervisor | None = None) -> float:
    """Spin ``node`` until every topic has a publisher and a subscriber and every node is up.

    Returns the time it took; raises DeltaError naming what is missing after ``timeout_s`` (or
    at once if a supervised process died).
    """
    from rclpy.executors import SingleThreadedExecutor

    executor = SingleThreadedExecutor(context=node.context)
    executor.add_node(node)
    t0 = time.monotonic()
    try:
        while True:
            missing = [n for n in node_names if n not in node.get_node_names()]
            unlinked = [t for t in topics if node.count_publishers(t) < 1 or node.count_subscribers(t) < 1]
            if not missing and not unlinked:
                return time.monotonic() - t0
            if sup is not None:
                sup.check_alive()
            if time.monotonic() - t0 > timeout_s:
                raise DeltaError(f"the suite did not connect within {timeout_s:g} s: nodes missing {missing}, "
                                 f"topics without publisher or subscriber {unlinked}")
            executor.spin_once(timeout_sec=0.05)
    finally:
        executor.remove_node(node)
        executor.shutdown()
