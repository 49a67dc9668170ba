"""The plant node's settings, declared once (ROS-free).

Every parameter of the plant node is a field here or in
:class:`delta_sim.hardware.config.SerialConfig` (prefix ``serial.``): type, range, unit, default
and description are written in the field declaration, and from it come the node's ROS parameter
declarations (:func:`delta_description.ros.params.specs_from_settings`), the shipped defaults file
``delta_sim/config/plant_node.yaml`` (:func:`shipped_defaults_yaml`; a test fails when the two
disagree) and the ``delta hw`` flags.

Regenerate the shipped file after changing a field::

    python -m delta_sim.nodes.plant_config > delta_sim/delta_sim/config/plant_node.yaml
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass
from typing import Any

import yaml

from delta_description.errors import ParameterError
from delta_description.settings import defaults_of, nest, setting, validate_settings
from delta_sim.hardware.config import SerialConfig

NODE_NAME = "plant_node"
#: ROS parameter prefix of the serial settings (``serial.port`` ...).
SERIAL_PREFIX = "serial."


@dataclass(frozen=True)
class PlantNodeConfig:
    """The plant node's own settings (the serial ones are :class:`SerialConfig`)."""

    robot: str = setting("thesis_delta", "robot description: a YAML file path or a packaged robot name")
    payload_kg: float = setting(0.0, "point mass carried at the tool centre point, kg", unit="kg", min=0.0,
                                max=50.0)
    actuation: str = setting("torque", "what a command is: 'torque' (N m on /delta/joint_command) or 'motor' "
                             "(armature V on /delta/motor_command)", choices=("torque", "motor"))
    time_mode: str = setting("lockstep", "'lockstep' (plant owns /clock, steps when the command arrives) or "
                             "'realtime' (steps against the wall clock)", choices=("lockstep", "realtime"))
    rate_hz: float = setting(1000.0, "plant step rate, Hz (lockstep: dt = 1/rate_hz of simulated time; serial: "
                             "the drivers' status rate)", unit="Hz", min=10.0, max=10000.0)
    initial_position_rad: tuple[float, ...] = setting(
        (0.5, 0.5, 0.5), "joint angles at start, rad (serial: the pose moved to after homing)", unit="rad",
        min=-math.pi, max=math.pi)
    forearm_model: str = setting("rigid", "forearm inertia model", choices=("rigid", "lumped"))
    encoder_quantization: bool = setting(True, "report encoder-quantized joint angles")
    noise_std_rad: float = setting(0.0, "std of Gaussian noise on measured angles, rad", unit="rad", min=0.0,
                                   max=0.1)
    seed: int = setting(0, "seed of the measurement noise", min=0, max=2**31 - 1)
    command_timeout_s: float = setting(1.0, "wall time without a command before the controller is reported "
                                       "silent (and, in realtime mode, the plant holds), s", unit="s", min=0.01,
                                       max=600.0)
    clock_every_steps: int = setting(10, "lockstep: publish /clock every this many steps (and with every re-sent "
                                     "state); the trajectory node keeps its set-points chunks ahead of it, so /clock "
                                     "at a tenth of the control rate is off the critical path", min=1, max=10000)
    resend_period_s: float = setting(0.1, "lockstep: wall time between re-sends of the state while waiting, s",
                                     unit="s", min=0.001, max=10.0)
    spin_poll_s: float = setting(0.001, "lockstep: after a message, poll this long for the next one (the "
                                 "controller's answer) before sleeping, s; skips a thread wake-up per message on the "
                                 "critical path at the cost of CPU while an answer is due; 0 = sleep at once (and "
                                 "always under realtime_priority: a SCHED_FIFO task's yield lets no normal task run)",
                                 unit="s", min=0.0, max=0.01)
    hold_stiffness_nm_per_rad: float = setting(200.0, "hold law stiffness, N m/rad", unit="N m/rad", min=0.0,
                                               max=1e5)
    hold_damping_nm_s_per_rad: float = setting(8.0, "hold law damping, N m s/rad", unit="N m s/rad", min=0.0,
                                               max=1e4)
    max_steps: int = setting(0, "stop after this many steps (0 = run until shut down)", min=0, max=2**62)
    diagnostics_period_s: float = setting(1.0, "period of the /diagnostics summary, s", unit="s", min=0.01,
                                          max=60.0)
    start_paused: bool = setting(False, "publish the initial state but do not step until /delta/plant/start is "
                                 "called (lets recorders and test probes match every topic first)")
    autostart: bool = setting(True, "configure and activate at start-up (lifecycle); false = wait in "
                              "'unconfigured' for ~/change_state (what delta sim and delta hw do, printing "
                              "each transition)")
    controller: str = setting("", "realtime: close the loop inside this node with this control law, stepped on "
                              "every joint sample (set-points in on /delta/joint_setpoint; the commands applied are "
                              "published on the command topic); '' = commands come from the controller node",
                              choices=("", "pid", "pdg", "ctc", "mpc"))
    controller_model_error: float = setting(0.0, "in-loop controller: scale every mass of its model by 1 + this",
                                            min=-0.9, max=10.0)
    setpoint_timeout_s: float = setting(1.0, "in-loop controller: wall time without a set-point before it holds "
                                        "the last set-point's position, s", unit="s", min=0.01, max=600.0)
    realtime_priority: int = setting(0, "run this node's loop under SCHED_FIFO at this priority when the OS allows "
                                     "(realtime: the executor and serial reader threads, the DDS ones 5 below; "
                                     "lockstep: every thread, the DDS ones too); 0 = normal scheduling", min=0, max=99)
    backend: str = setting("sim", "'sim' (the simulated plant) or 'serial' (the motor drivers on serial.port; "
                           "realtime only)", choices=("sim", "serial"))

    def __post_init__(self) -> None:
        validate_settings(self, NODE_NAME)
        if len(self.initial_position_rad) != 3:
            raise ParameterError(f"{NODE_NAME}: initial_position_rad must have 3 values, got "
                                 f"{self.initial_position_rad!r}")
        if self.backend == "serial" and self.time_mode != "realtime":
            raise ParameterError(f"{NODE_NAME}: backend 'serial' runs in real time only: time_mode must be "
                                 f"'realtime', got {self.time_mode!r}")
        if self.backend == "serial" and self.start_paused:
            raise ParameterError(f"{NODE_NAME}: backend 'serial' cannot start paused (the robot is real)")
        if self.controller and self.time_mode != "realtime":
            raise ParameterError(f"{NODE_NAME}: parameter 'controller' = {self.controller!r} closes the loop in "
                                 "the plant, which is for time_mode 'realtime'; lockstep runs the controller node")

    @property
    def lockstep(self) -> bool:
        return self.time_mode == "lockstep"

    @property
    def dt_ns(self) -> int:
        """The step (lockstep) or control period, integer ns."""
        return round(1e9 / self.rate_hz)


def node_defaults() -> dict[str, Any]:
    """Every plant-node parameter's default, flat (``serial.port`` ...), from the declarations."""
    return {**defaults_of(PlantNodeConfig), **defaults_of(SerialConfig, SERIAL_PREFIX)}


def shipped_defaults_yaml() -> str:
    """The text of ``delta_sim/config/plant_node.yaml``, generated from the declarations."""
    body = yaml.safe_dump({NODE_NAME: {"ros__parameters": nest(node_defaults())}}, sort_keys=False,
                          default_flow_style=None, width=120)
    return ("# Defaults of the plant node, GENERATED from the field declarations in\n"
            "# delta_sim/nodes/plant_config.py (PlantNodeConfig) and delta_sim/hardware/config.py\n"
            "# (SerialConfig, prefix 'serial.'): edit those, then run\n"
            "#   python -m delta_sim.nodes.plant_config > delta_sim/delta_sim/config/plant_node.yaml\n"
            "# Every parameter is documented in docs/ros_interfaces.md. Override with\n"
            "# --ros-args -p name:=value (e.g. -p serial.port:=/dev/ttyUSB0) or a params file.\n" + body)


if __name__ == "__main__":
    sys.stdout.write(shipped_defaults_yaml())
