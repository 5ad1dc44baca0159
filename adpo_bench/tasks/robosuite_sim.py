"""robosuite for the robomimic tasks: a quiet import, the environments, their state and observations.

The tasks are robomimic's state-based Lift, Can and Square: the Panda arm with robosuite's default
composite controller (OSC_POSE for the arm, GRIP for the gripper), 20 Hz control, sparse reward,
no renderer. robosuite is an optional dependency (``pip install 'adpo-bench[manipulation]'``);
importing this module does not import it, :func:`import_robosuite` does.

Observations are computed here from the simulator, not read from robosuite's observables, in
the layout of robosuite ≤ 1.4 that robomimic's data and the DPPO reference use:
``robot0_eef_pos (3), robot0_eef_quat (4), robot0_gripper_qpos (2)`` then the object part

* lift: ``cube_pos, cube_quat, gripper_to_cube_pos`` (10), where ``gripper_to_cube_pos`` is
  eef − cube as in robosuite ≤ 1.4 (1.5 flipped its sign);
* can / square: ``<obj>_pos, <obj>_quat, <obj>_to_robot0_eef_pos, <obj>_to_robot0_eef_quat``
  (14), the object's pose in the gripper frame last (1.5 puts it first, and computes it from
  the previous control step's object pose, so it is all zeros right after a reset).

Quaternions are (x, y, z, w); ``robot0_eef_quat`` is the eef *body*'s orientation, as in the
data sets recorded with robosuite ≤ 1.4. Every value is a function of the simulator state, so
saving that state (:func:`get_sim_state`) and restoring it continues an episode exactly.
"""

from __future__ import annotations

import contextlib
import io
import logging
import sys
import types
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from adpo_bench.extras import MissingExtra, install_hint

INSTALL_HINT = install_hint("manipulation")
ROBOT = "Panda"
CONTROL_FREQ = 20
ROBOT_KEYS: tuple[tuple[str, int], ...] = (("robot0_eef_pos", 3), ("robot0_eef_quat", 4), ("robot0_gripper_qpos", 2))


class RobosuiteUnavailable(MissingExtra):
    """robosuite (the ``manipulation`` extra) is not installed or does not import."""


@dataclass(frozen=True)
class ManipulationLayout:
    """One robomimic task: its robosuite env, its object and the object keys in robosuite ≤ 1.4 order."""

    task: str
    env_name: str
    object_name: str
    object_keys: tuple[tuple[str, int], ...]
    horizon: int

    @property
    def obs_keys(self) -> tuple[tuple[str, int], ...]:
        return ROBOT_KEYS + self.object_keys

    @property
    def obs_dim(self) -> int:
        return sum(size for _, size in self.obs_keys)

    @property
    def object_dim(self) -> int:
        return sum(size for _, size in self.object_keys)


def _pose_keys(obj: str) -> tuple[tuple[str, int], ...]:
    return ((f"{obj}_pos", 3), (f"{obj}_quat", 4), (f"{obj}_to_robot0_eef_pos", 3), (f"{obj}_to_robot0_eef_quat", 4))


LAYOUTS: dict[str, ManipulationLayout] = {
    "lift": ManipulationLayout(
        "lift", "Lift", "cube", (("cube_pos", 3), ("cube_quat", 4), ("gripper_to_cube_pos", 3)), 300
    ),
    "can": ManipulationLayout("can", "PickPlaceCan", "Can", _pose_keys("Can"), 300),
    "square": ManipulationLayout("square", "NutAssemblySquare", "SquareNut", _pose_keys("SquareNut"), 400),
}


def _quiet_macros() -> None:
    """robosuite reads ``robosuite.macros_private`` at import; without one it logs set-up advice."""
    if "robosuite.macros_private" not in sys.modules:
        shim = types.ModuleType("robosuite.macros_private")
        shim.CONSOLE_LOGGING_LEVEL = "ERROR"  # type: ignore[attr-defined]
        shim.FILE_LOGGING_LEVEL = None  # type: ignore[attr-defined]
        sys.modules["robosuite.macros_private"] = shim


@contextlib.contextmanager
def _silenced() -> Iterator[None]:
    """Swallow what robosuite prints on import and construction (it is advice, not results)."""
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        yield


def import_robosuite() -> Any:
    """robosuite, imported without its console noise; a one-line error naming the extra if missing."""
    if "robosuite" in sys.modules and hasattr(sys.modules["robosuite"], "make"):
        return sys.modules["robosuite"]
    _quiet_macros()
    try:
        with _silenced():
            import robosuite
    except ImportError as exc:
        raise RobosuiteUnavailable(f"the manipulation tasks need robosuite: {INSTALL_HINT} ({exc})") from None
    logging.getLogger("robosuite_logs").setLevel(logging.ERROR)
    for handler in logging.getLogger("robosuite_logs").handlers:
        handler.setLevel(logging.ERROR)
    return robosuite


def env_kwargs(task: str) -> dict[str, Any]:
    """The keyword arguments :func:`make_raw_env` gives ``robosuite.make`` (recorded with demonstrations)."""
    robosuite = import_robosuite()
    with _silenced():
        controller = robosuite.load_composite_controller_config(robot=ROBOT)
    return {
        "robots": ROBOT,
        "controller_configs": controller,
        "has_renderer": False,
        "has_offscreen_renderer": False,
        "use_camera_obs": False,
        "use_object_obs": True,
        "reward_shaping": False,
        "control_freq": CONTROL_FREQ,
        "horizon": LAYOUTS[task].horizon,
        "ignore_done": True,
        "hard_reset": False,
    }


def robosuite_version() -> str:
    return str(import_robosuite().__version__)


def make_raw_env(task: str, seed: int | None = None) -> Any:
    """The robosuite env of ``task`` (never done by itself: the harness keeps the time limit)."""
    robosuite = import_robosuite()
    kwargs = env_kwargs(task)
    with _silenced():
        return robosuite.make(LAYOUTS[task].env_name, seed=seed, **kwargs)


# --- poses -------------------------------------------------------------------------------------
def _transforms() -> Any:
    import_robosuite()
    import robosuite.utils.transform_utils as transforms

    return transforms


def object_body_id(env: Any, layout: ManipulationLayout) -> int:
    if layout.task == "lift":
        return int(env.cube_body_id)
    return int(env.obj_body_id[layout.object_name])


def eef_pose(env: Any) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(position of the eef site, (x, y, z, w) quaternion of the eef body), in the world frame."""
    T = _transforms()
    robot = env.robots[0]
    position = np.array(env.sim.data.site_xpos[robot.eef_site_id["right"]], dtype=np.float64)
    quat = T.convert_quat(np.array(env.sim.data.get_body_xquat(robot.robot_model.eef_name["right"])), to="xyzw")
    return position, np.asarray(quat, dtype=np.float64)


def object_pose(env: Any, layout: ManipulationLayout) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    T = _transforms()
    body = object_body_id(env, layout)
    position = np.array(env.sim.data.body_xpos[body], dtype=np.float64)
    quat = T.convert_quat(np.array(env.sim.data.body_xquat[body]), to="xyzw")
    return position, np.asarray(quat, dtype=np.float64)


def gripper_qpos(env: Any) -> NDArray[np.float64]:
    robot = env.robots[0]
    return np.array([env.sim.data.qpos[i] for i in robot._ref_gripper_joint_pos_indexes["right"]], dtype=np.float64)


def named_observations(env: Any, layout: ManipulationLayout) -> dict[str, NDArray[np.float64]]:
    """The observation's named parts, in robosuite ≤ 1.4's conventions, from the current simulator state."""
    T = _transforms()
    eef_pos, eef_quat = eef_pose(env)
    obj_pos, obj_quat = object_pose(env, layout)
    out = {"robot0_eef_pos": eef_pos, "robot0_eef_quat": eef_quat, "robot0_gripper_qpos": gripper_qpos(env)}
    obj = layout.object_name
    if layout.task == "lift":
        out.update(cube_pos=obj_pos, cube_quat=obj_quat, gripper_to_cube_pos=eef_pos - obj_pos)
        return out
    world_in_gripper = T.pose_inv(T.pose2mat((eef_pos, eef_quat)))
    relative = T.pose_in_A_to_pose_in_B(T.pose2mat((obj_pos, obj_quat)), world_in_gripper)
    rel_pos, rel_quat = T.mat2pose(relative)
    out[f"{obj}_pos"] = obj_pos
    out[f"{obj}_quat"] = obj_quat
    out[f"{obj}_to_robot0_eef_pos"] = np.asarray(rel_pos, dtype=np.float64)
    out[f"{obj}_to_robot0_eef_quat"] = np.asarray(rel_quat, dtype=np.float64)
    return out


def flatten_observation(named: dict[str, Any], layout: ManipulationLayout) -> NDArray[np.float64]:
    """Concatenate named parts in the layout's order, checking each part's size."""
    parts = []
    for key, size in layout.obs_keys:
        value = np.asarray(named[key], dtype=np.float64).reshape(-1)
        if value.shape != (size,):
            raise ValueError(f"observation part {key!r} has {value.size} values, expected {size}")
        parts.append(value)
    return np.concatenate(parts)


def observation(env: Any, layout: ManipulationLayout) -> NDArray[np.float64]:
    return flatten_observation(named_observations(env, layout), layout)


# --- state ---------------------------------------------------------------------------------------
CONTROLLER_REFERENCES = ("initial_joint", "initial_ref_pos", "initial_ref_ori_mat")


def _arm_controller(env: Any) -> Any:
    return env.robots[0].composite_controller.part_controllers["right"]


def _mujoco_handles(env: Any) -> tuple[Any, Any]:
    return env.sim.model._model, env.sim.data._data


def get_sim_state(env: Any) -> dict[str, Any]:
    """Everything that determines the env's future: MuJoCo's integration state, the env's RNG, the
    gripper's command integrator (robosuite's grippers integrate the sign of their action over steps,
    and a soft reset keeps it) and the arm controller's episode references (the joint posture its
    nullspace torques hold, drawn with the reset's joint noise)."""
    import mujoco

    model, data = _mujoco_handles(env)
    kind = mujoco.mjtState.mjSTATE_INTEGRATION
    physics = np.empty(mujoco.mj_stateSize(model, kind))
    mujoco.mj_getState(model, data, physics, kind)
    gripper = env.robots[0].gripper["right"]
    arm = _arm_controller(env)
    return {
        "physics": physics,
        "rng": env.rng.bit_generator.state,
        "gripper": np.array(gripper.current_action),
        "controller": {key: np.array(getattr(arm, key)) for key in CONTROLLER_REFERENCES},
    }


def set_sim_state(env: Any, state: dict[str, Any]) -> None:
    import mujoco

    model, data = _mujoco_handles(env)
    mujoco.mj_setState(model, data, np.asarray(state["physics"], dtype=np.float64), mujoco.mjtState.mjSTATE_INTEGRATION)
    mujoco.mj_forward(model, data)
    env.rng.bit_generator.state = state["rng"]
    env.robots[0].gripper["right"].current_action = np.array(state["gripper"], dtype=np.float64)
    arm = _arm_controller(env)
    for key in CONTROLLER_REFERENCES:
        setattr(arm, key, np.array(state["controller"][key], dtype=np.float64))
    # a controller caches the robot's pose, Jacobian and mass matrix until a step marks them stale: a
    # fresh env's cache is its reset pose, so mark it stale for the next step to read the restored sim
    for controller in env.robots[0].composite_controller.part_controllers.values():
        if hasattr(controller, "new_update"):
            controller.new_update = True


def seed_env(env: Any, seed: int) -> None:
    """Reseed the env's own generator in place (its placement sampler and robot share the object)."""
    env.rng.bit_generator.state = np.random.default_rng(seed).bit_generator.state
