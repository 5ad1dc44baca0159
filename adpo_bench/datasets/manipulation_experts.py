"""Scripted experts for the robomimic tasks (lift, can, square), driven by privileged simulator state.

Each expert is a waypoint controller on robosuite's OSC_POSE delta actions: approach above the
object, descend, close, lift, then (can) carry and drop it in its compartment or (square) turn
the nut square to the peg, lower it down the peg and let go. At every reset it draws a *style*:
an operator of one of robomimic's three skill levels ("better", "okay", "worse": noise, speed,
chances of pausing and of fumbling the first grasp), gains, waypoint offsets and heights. So,
like robomimic's multi-human data, the demonstrations differ in path and pace and behaviour
cloning on them is imperfect. Every random number comes from the generator the expert was
given: the same seed and the same env state give the same actions.

An expert reads the simulator (object, handle and peg poses, the gripper's command integrator)
but never writes it. ``expert.act(env)`` returns the raw 7-D robosuite action in [-1, 1].
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from adpo_bench.tasks import robosuite_sim

Vector = NDArray[np.float64]

POSITION_SCALE = 0.05  # metres per unit of position action (the OSC controller's output_max)
ROTATION_SCALE = 0.5  # radians per unit of rotation action
OPEN, CLOSE = -1.0, 1.0
UP = np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True)
class Operator:
    """A demonstrator's skill, as in robomimic's multi-human data (its "better", "okay" and "worse" operators)."""

    name: str
    noise_scale: float  # times the style's action noise
    speed_scale: float  # times the style's speed cap
    pause_prob: float  # chance of a pause at each phase change
    fumble_prob: float  # chance that the first grasp is let go on the way up, then grasped again


OPERATORS = (
    Operator("better", noise_scale=1.0, speed_scale=1.0, pause_prob=0.15, fumble_prob=0.05),
    Operator("okay", noise_scale=1.6, speed_scale=0.85, pause_prob=0.3, fumble_prob=0.15),
    Operator("worse", noise_scale=2.4, speed_scale=0.7, pause_prob=0.45, fumble_prob=0.3),
)


@dataclass(frozen=True)
class Knobs:
    """The ranges a task's expert draws its per-episode style from (uniform), and its chance events."""

    gain: tuple[float, float] = (1.0, 2.0)  # position action per POSITION_SCALE of error
    max_speed: tuple[float, float] = (0.7, 1.0)  # cap on each position action component
    rot_gain: tuple[float, float] = (0.8, 1.4)  # rotation action per ROTATION_SCALE of error
    noise: tuple[float, float] = (0.02, 0.12)  # std of the arm's action noise (rotation: half of it)
    noise_correlation: float = 0.7  # AR(1) coefficient of that noise: human jitter is smooth
    fine_noise: float = 0.35  # noise factor in the careful phases (aligning, descending, placing)
    operators: tuple[Operator, ...] = OPERATORS  # one is drawn per episode, uniformly
    pause_steps: tuple[int, int] = (2, 10)  # a pause's length in steps, inclusive
    fumble_height: tuple[float, float] = (0.003, 0.008)  # how far up it is let go (m): below success
    close_steps: tuple[int, int] = (10, 14)  # steps spent closing the gripper before lifting, inclusive
    approach_offset: float = 0.03  # max horizontal offset of the first hover point (m)
    grasp_offset: float = 0.006  # max horizontal offset of the grasp point (m)
    hover: tuple[float, float] = (0.06, 0.12)  # hover height above the grasp point (m)
    grasp_dz: tuple[float, float] = (-0.006, 0.006)  # grasp height relative to the object's origin (m)
    yaw_jitter_deg: float = 8.0  # max error of the grasp yaw (degrees)
    lift: tuple[float, float] = (0.08, 0.16)  # lift height above the grasp (lift; m)
    carry_height: tuple[float, float] = (1.02, 1.08)  # grip-site height while carrying (can, square; m)
    place_offset: float = 0.02  # max horizontal offset of the drop point (can; m)
    release_height: tuple[float, float] = (0.92, 0.97)  # height of the can's origin when let go (can; m)
    lower_speed: tuple[float, float] = (0.35, 0.6)  # speed cap while lowering the nut down the peg (square)
    handle_shift: tuple[float, float] = (0.002, 0.012)  # grasp point along the handle, outwards (square; m)


KNOBS: dict[str, Knobs] = {
    "lift": Knobs(),
    "can": Knobs(
        grasp_offset=0.004, hover=(0.08, 0.14), grasp_dz=(-0.01, 0.01), yaw_jitter_deg=20.0, carry_height=(1.0, 1.05)
    ),
    "square": Knobs(grasp_offset=0.003, hover=(0.05, 0.10), grasp_dz=(0.0, 0.008), yaw_jitter_deg=5.0),
}


@dataclass(frozen=True)
class Style:
    """One episode's draw from :class:`Knobs`."""

    operator: Operator
    gain: float
    max_speed: float
    rot_gain: float
    noise: float
    close_steps: int
    approach_offset: Vector
    grasp_offset: Vector
    hover: float
    grasp_dz: float
    yaw_jitter: float
    lift: float
    carry_height: float
    place_offset: Vector
    release_height: float
    lower_speed: float
    handle_shift: float

    @classmethod
    def draw(cls, knobs: Knobs, rng: np.random.Generator) -> Style:
        def between(bounds: tuple[float, float]) -> float:
            return float(rng.uniform(*bounds))

        def disc(radius: float) -> Vector:
            angle, r = rng.uniform(0.0, 2 * math.pi), radius * math.sqrt(rng.uniform())
            return np.array([r * math.cos(angle), r * math.sin(angle), 0.0])

        yaw_jitter = math.radians(knobs.yaw_jitter_deg)
        operator = knobs.operators[int(rng.integers(len(knobs.operators)))]
        return cls(
            operator=operator,
            gain=between(knobs.gain),
            max_speed=between(knobs.max_speed) * operator.speed_scale,
            rot_gain=between(knobs.rot_gain),
            noise=between(knobs.noise) * operator.noise_scale,
            close_steps=int(rng.integers(knobs.close_steps[0], knobs.close_steps[1] + 1)),
            approach_offset=disc(knobs.approach_offset),
            grasp_offset=disc(knobs.grasp_offset),
            hover=between(knobs.hover),
            grasp_dz=between(knobs.grasp_dz),
            yaw_jitter=float(rng.uniform(-yaw_jitter, yaw_jitter)),
            lift=between(knobs.lift),
            carry_height=between(knobs.carry_height),
            place_offset=disc(knobs.place_offset),
            release_height=between(knobs.release_height),
            lower_speed=between(knobs.lower_speed),
            handle_shift=between(knobs.handle_shift),
        )


class Command(NamedTuple):
    """What a phase asks for this step: a grip-site target, the fingers' yaw, the gripper, a speed cap."""

    target: Vector
    finger_yaw: float
    grip: float
    speed: float = 1.0


# --- geometry ----------------------------------------------------------------------------------
def wrap(angle: float, period: float = 2 * math.pi) -> float:
    """``angle`` shifted by a multiple of ``period`` into [-period/2, period/2)."""
    return (angle + period / 2) % period - period / 2


def nearest_equivalent(angle: float, reference: float, period: float) -> float:
    """The angle congruent to ``angle`` modulo ``period`` that is closest to ``reference``."""
    return reference + wrap(angle - reference, period)


def yaw_of(rotation: Vector) -> float:
    """Heading of a frame's x axis in the world's horizontal plane."""
    return math.atan2(rotation[1, 0], rotation[0, 0])


def quat_to_matrix(quat_xyzw: Vector) -> Vector:
    x, y, z, w = quat_xyzw / np.linalg.norm(quat_xyzw)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def rotation_vector(rotation: Vector) -> Vector:
    """Axis times angle of a rotation matrix (its log map), stable near 0 and π."""
    angle = math.acos(float(np.clip((np.trace(rotation) - 1.0) / 2.0, -1.0, 1.0)))
    skew = np.array([rotation[2, 1] - rotation[1, 2], rotation[0, 2] - rotation[2, 0], rotation[1, 0] - rotation[0, 1]])
    if angle < 1e-6:
        return skew / 2.0
    if angle > math.pi - 1e-3:
        symmetric = (rotation + np.eye(3)) / 2.0
        axis = symmetric[int(np.argmax(np.diag(symmetric)))]
        return axis / np.linalg.norm(axis) * angle
    return skew * (angle / (2.0 * math.sin(angle)))


def gripper_down(finger_yaw: float) -> Vector:
    """The grip site's orientation pointing straight down with its finger axis (site x) at ``finger_yaw``."""
    c, s = math.cos(finger_yaw), math.sin(finger_yaw)
    return np.array([[c, s, 0.0], [s, -c, 0.0], [0.0, 0.0, -1.0]])


def yaw_error(rotation: Vector, finger_yaw: float) -> float:
    return abs(wrap(yaw_of(rotation) - finger_yaw))


# --- simulator reads ---------------------------------------------------------------------------
def grip_site(env: Any) -> tuple[Vector, Vector]:
    """Position and rotation matrix of the grip site, the frame the OSC controller moves."""
    site = env.robots[0].eef_site_id["right"]
    position = np.array(env.sim.data.site_xpos[site], dtype=np.float64)
    return position, np.array(env.sim.data.site_xmat[site], dtype=np.float64).reshape(3, 3)


def gripper_command(env: Any) -> float:
    """The Panda gripper's integrated command in [-1 (open), 1 (closed)]; robosuite keeps it across soft resets."""
    return float(env.robots[0].gripper["right"].current_action[-1])


def site_position(env: Any, name: str) -> Vector:
    return np.array(env.sim.data.site_xpos[env.sim.model.site_name2id(name)], dtype=np.float64)


def object_pose(env: Any, layout: robosuite_sim.ManipulationLayout) -> tuple[Vector, float]:
    """The task object's position and yaw."""
    position, quat = robosuite_sim.object_pose(env, layout)
    return position, yaw_of(quat_to_matrix(quat))


# --- the experts -------------------------------------------------------------------------------
FINGER_START_YAW = math.pi / 2  # robosuite's start pose has the finger axis along world y
MIN_FINGER_YAW, MAX_FINGER_YAW = math.radians(-20.0), math.radians(290.0)  # inside the Panda's wrist range
TURN_HEIGHT = 1.0  # least grip-site height for large wrist turns: low and close to the base the arm jams (m)
LOST_DISTANCE = 0.03  # an object this far from the grip site is no longer held (m)
HANDLE_LOST_DISTANCE = 0.045  # the same for the nut's handle, which slides along the fingers' axis as it is carried
MAX_TURN = math.radians(150.0)  # largest wrist turn to square the nut: the controller takes the short way round
CAN_BOTTOM = 0.06  # the can's bottom is this far below its body's origin (m)
BIN_WALL_TOP = 0.9  # height of the bins' walls and dividers (m)
DROP_INSET = 0.06  # distance of the drop point from its compartment's corner nearest the robot, per axis (m)
DROP_MARGIN = 0.045  # least distance of the drop point from its compartment's walls (m)
RETREAT = 0.12  # how far the hand rises after letting go (m)


class ScriptedExpert:
    """Phase machine shared by the experts: pauses, noise and the P controller; subclasses write :meth:`plan`."""

    task = ""
    knobs = Knobs()
    fine_phases = frozenset({"align", "descend", "close", "square_up", "lower"})

    def __init__(self, rng: np.random.Generator, knobs: Knobs | None = None) -> None:
        self.rng = rng
        if knobs is not None:
            self.knobs = knobs
        self.layout = robosuite_sim.LAYOUTS[self.task]
        self._style: Style | None = None
        self.phase = "approach"
        self.phase_steps = 0
        self.steps = 0
        self.grasps = 0
        self.anchor = np.zeros(3)
        self._released_at = np.zeros(3)
        self._pause_left = 0
        self._noise = np.zeros(6)
        self._grip = OPEN
        self._fumble_height = math.inf

    @property
    def style(self) -> Style:
        if self._style is None:
            raise RuntimeError("call expert.reset(env) at the start of each episode, before expert.act(env)")
        return self._style

    def reset(self, env: Any) -> None:
        """Start an episode: draw a new style and go back to the first phase."""
        self._style = Style.draw(self.knobs, self.rng)
        self.phase, self.phase_steps, self.steps, self.grasps = "approach", 0, 0, 0
        self.anchor = grip_site(env)[0]
        self._pause_left = 0
        self._noise = np.zeros(6)
        self._grip = OPEN
        self._fumble_height = math.inf
        self.on_reset(env)

    def act(self, env: Any) -> Vector:
        """The raw robosuite action (7,) for the env's current state."""
        style = self.style
        position, rotation = grip_site(env)
        noise = self._next_noise(style) * (self.knobs.fine_noise if self.phase in self.fine_phases else 1.0)
        if self._pause_left > 0:
            self._pause_left -= 1
            arm = np.zeros(6)
        else:
            command = self.plan(env, position, rotation)
            self._grip = command.grip
            move = np.clip(style.gain * (command.target - position) / POSITION_SCALE, -1.0, 1.0)
            cap = min(command.speed, style.max_speed)
            turn = rotation_vector(gripper_down(command.finger_yaw) @ rotation.T)
            arm = np.concatenate([np.clip(move, -cap, cap), np.clip(style.rot_gain * turn / ROTATION_SCALE, -1, 1)])
            self.phase_steps += 1
        self.steps += 1
        return np.clip(np.concatenate([arm + noise, [self._grip]]), -1.0, 1.0)

    # for subclasses
    def on_reset(self, env: Any) -> None:
        """Per-episode set-up, after the style is drawn."""

    def plan(self, env: Any, position: Vector, rotation: Vector) -> Command:
        raise NotImplementedError

    def goto(self, phase: str) -> None:
        """Enter ``phase``, perhaps after a human-like pause."""
        self.phase, self.phase_steps = phase, 0
        if self.rng.uniform() < self.style.operator.pause_prob:
            self._pause_left = int(self.rng.integers(self.knobs.pause_steps[0], self.knobs.pause_steps[1] + 1))

    def start_grasp(self, at: Vector) -> None:
        """Close on ``at``; the first grasp of an episode may be fumbled on the way up."""
        self.anchor = np.array(at)
        self.grasps += 1
        fumble = self.grasps == 1 and self.rng.uniform() < self.style.operator.fumble_prob
        self._fumble_height = float(self.rng.uniform(*self.knobs.fumble_height)) if fumble else math.inf
        self.goto("close")

    def fumbles(self, position: Vector) -> bool:
        return position[2] - self.anchor[2] >= self._fumble_height

    def hover_point(self, grasp_point: Vector) -> Vector:
        """Where the approach aims: above the grasp point, off to the side by the style's offset (less on retries)."""
        style = self.style
        return grasp_point + style.approach_offset * (1.0 if self.grasps == 0 else 0.3) + style.hover * UP

    def let_go(self, position: Vector, finger_yaw: float) -> Command:
        """Lost or fumbled: stop and open (the Panda's fingers take a few steps), rise a little, approach again."""
        if self.phase != "release":
            self.goto("release")
            self._released_at = np.array(position)
        elif self.phase_steps >= 14:
            self.goto("approach")
        rise = 0.0 if self.phase_steps < 6 else 0.04
        return Command(self._released_at + rise * UP, finger_yaw, OPEN, 0.6)

    def _next_noise(self, style: Style) -> Vector:
        rho = self.knobs.noise_correlation
        fresh = self.rng.normal(0.0, style.noise, 6) * [1.0, 1.0, 1.0, 0.5, 0.5, 0.5]
        self._noise = rho * self._noise + math.sqrt(1.0 - rho * rho) * fresh
        return self._noise


class LiftExpert(ScriptedExpert):
    """Reach the cube, grasp it across two faces, lift it and hold it up."""

    task = "lift"
    knobs = KNOBS["lift"]

    def on_reset(self, env: Any) -> None:
        self._yaw = self._grasp_yaw(env)

    def _grasp_yaw(self, env: Any) -> float:
        _, cube_yaw = object_pose(env, self.layout)
        return nearest_equivalent(cube_yaw, FINGER_START_YAW, math.pi / 2) + self.style.yaw_jitter

    def plan(self, env: Any, position: Vector, rotation: Vector) -> Command:
        s = self.style
        cube, _ = object_pose(env, self.layout)
        grasp_point = cube + s.grasp_offset + s.grasp_dz * UP
        if self.phase == "approach":
            self._yaw = self._grasp_yaw(env)
            target = self.hover_point(grasp_point)
            if (
                np.linalg.norm(target - position) < 0.02
                and yaw_error(rotation, self._yaw) < math.radians(6.0)
                and gripper_command(env) <= OPEN
            ):
                self.goto("align")
            return Command(target, self._yaw, OPEN)
        if self.phase == "align":  # straight above the grasp point
            target = grasp_point + s.hover * UP
            if np.linalg.norm((target - position)[:2]) < 0.006 or self.phase_steps > 30:
                self.goto("descend")
            return Command(target, self._yaw, OPEN)
        if self.phase == "descend":
            if np.linalg.norm(grasp_point - position) < 0.006 or self.phase_steps > 40:
                self.start_grasp(grasp_point)
            return Command(grasp_point, self._yaw, OPEN, 0.8)
        if self.phase == "close":
            if self.phase_steps >= s.close_steps:
                self.goto("lift")
            return Command(self.anchor, self._yaw, CLOSE)
        if self.phase == "lift":  # and hold it up to the end
            if self.fumbles(position) or position[2] - cube[2] > LOST_DISTANCE + 0.005:
                return self.let_go(position, self._yaw)
            return Command(self.anchor + s.lift * UP, self._yaw, CLOSE, 0.6)
        if self.phase == "release":
            return self.let_go(position, self._yaw)
        raise AssertionError(f"unknown phase {self.phase!r}")


class CanExpert(ScriptedExpert):
    """Grasp the can from above, carry it over the walls to its compartment, drop it in and back off."""

    task = "can"
    knobs = KNOBS["can"]

    def on_reset(self, env: Any) -> None:
        self._yaw = FINGER_START_YAW + self.style.yaw_jitter  # the can is round: any yaw grasps it
        self._drop = self._drop_point(env)

    def _drop_point(self, env: Any) -> Vector:
        """A point in the can's compartment near its corner closest to the robot: the far corner is out of reach."""
        centre = np.array(env.target_bin_placements[env.object_id], dtype=np.float64)
        half = np.array([env.bin_size[0] / 4.0, env.bin_size[1] / 4.0, 0.0])
        towards_far_side = np.sign(centre - np.asarray(env.robots[0].base_pos, dtype=np.float64)) * [1.0, 1.0, 0.0]
        drop = centre - half * towards_far_side + DROP_INSET * towards_far_side + self.style.place_offset
        low, high = centre - half + DROP_MARGIN, centre + half - DROP_MARGIN
        return np.array([*np.clip(drop[:2], low[:2], high[:2]), centre[2]])

    def plan(self, env: Any, position: Vector, rotation: Vector) -> Command:
        s = self.style
        can, _ = object_pose(env, self.layout)
        grasp_point = can + s.grasp_offset + s.grasp_dz * UP
        held = np.linalg.norm((can - position)[:2]) < LOST_DISTANCE and abs(can[2] - position[2]) < 0.04
        if self.phase == "approach":
            target = self.hover_point(grasp_point)
            target[2] = max(target[2], s.carry_height - 0.06)  # over the bin's walls
            if np.linalg.norm(target - position) < 0.02 and gripper_command(env) <= OPEN:
                self.goto("align")
            return Command(target, self._yaw, OPEN)
        if self.phase == "align":
            target = grasp_point + s.hover * UP
            if np.linalg.norm((target - position)[:2]) < 0.005 or self.phase_steps > 30:
                self.goto("descend")
            return Command(target, self._yaw, OPEN)
        if self.phase == "descend":
            error = grasp_point - position
            if (abs(error[2]) < 0.01 and np.linalg.norm(error[:2]) < 0.01) or self.phase_steps > 30:
                self.start_grasp(grasp_point)
            return Command(grasp_point, self._yaw, OPEN, 0.8)
        if self.phase == "close":
            if self.phase_steps >= s.close_steps:
                self.goto("lift")
            return Command(self.anchor, self._yaw, CLOSE)
        if self.phase == "lift":
            if self.fumbles(position) or (self.phase_steps > 4 and not held):
                return self.let_go(position, self._yaw)
            if can[2] - CAN_BOTTOM > BIN_WALL_TOP + 0.01:
                self.goto("carry")
            return Command(np.array([self.anchor[0], self.anchor[1], s.carry_height]), self._yaw, CLOSE)
        if self.phase == "carry":
            if not held:
                return self.let_go(position, self._yaw)
            target = np.array([self._drop[0], self._drop[1], s.carry_height])
            if np.linalg.norm((target - position)[:2]) < 0.015 or self.phase_steps > 120:
                self.goto("lower")
            return Command(target, self._yaw, CLOSE)
        if self.phase == "lower":
            target = np.array([self._drop[0], self._drop[1], position[2] + s.release_height - can[2]])
            if can[2] < s.release_height + 0.005 or self.phase_steps > 30:
                self.anchor = position
                self.goto("drop")
            return Command(target, self._yaw, CLOSE, 0.8)
        if self.phase == "drop":
            if self.phase_steps >= 8:
                self.goto("retreat")
            return Command(self.anchor, self._yaw, OPEN)
        if self.phase == "retreat":  # success needs the hand away from the can
            return Command(self.anchor + RETREAT * UP, self._yaw, OPEN)
        if self.phase == "release":
            return self.let_go(position, self._yaw)
        raise AssertionError(f"unknown phase {self.phase!r}")


class SquareExpert(ScriptedExpert):
    """Grasp the square nut by its handle, turn it square to the peg, slide it down the peg and let go."""

    task = "square"
    knobs = KNOBS["square"]

    def on_reset(self, env: Any) -> None:
        self._handle_site = env.nuts[env.nut_id].important_sites["handle"]
        self._peg = np.array(env.sim.data.body_xpos[env.peg1_body_id], dtype=np.float64)
        self._rest_height = float(env.table_offset[2]) + 0.01  # the nut's origin when it lies on the table
        self._yaw = FINGER_START_YAW
        self._placing_yaw = FINGER_START_YAW
        self._lowest = math.inf
        self._stall_steps = 0
        self._near_steps = 0
        self.retries = 0

    def _on_peg(self, nut: Vector) -> bool:
        """robosuite's test of the nut being around its peg, less the hand's distance."""
        return bool(np.linalg.norm((nut - self._peg)[:2]) < 0.03 and nut[2] < self._rest_height + 0.04)

    def _grasp_yaw(self, nut_yaw: float) -> float:
        """Fingers across the handle (along the nut's y axis), in [0, π) so that the turn to the peg stays in range."""
        return nearest_equivalent(nut_yaw + math.pi / 2, math.pi / 2, math.pi) + self.style.yaw_jitter

    def _turn_to_peg(self, finger_yaw: float, nut_yaw: float) -> float:
        """The finger yaw that squares the nut with the axis-aligned peg, turning as little as it can while
        keeping the wrist in range and the handle off the far side: with the handle pointing away from the
        robot the hand would have to reach past the peg, at the edge of the Panda's workspace."""

        def cost(turn: float) -> float:
            handle_x = math.cos(nut_yaw + turn)  # the handle points along the nut's x axis
            in_range = MIN_FINGER_YAW <= finger_yaw + turn <= MAX_FINGER_YAW
            return abs(turn) + (0.0 if handle_x < -0.5 else 0.3) + (0.0 if in_range and handle_x < 0.5 else 10.0)

        squaring = wrap(-nut_yaw, math.pi / 2)
        turns = [squaring + k * math.pi / 2 for k in range(-2, 3)]
        return finger_yaw + min((t for t in turns if abs(t) < MAX_TURN), key=cost)

    def plan(self, env: Any, position: Vector, rotation: Vector) -> Command:
        s = self.style
        nut, nut_yaw = object_pose(env, self.layout)
        handle = site_position(env, self._handle_site)
        outward = np.array([math.cos(nut_yaw), math.sin(nut_yaw), 0.0])
        grasp_point = handle + s.handle_shift * outward + s.grasp_offset + s.grasp_dz * UP
        held = np.linalg.norm(handle - position) < HANDLE_LOST_DISTANCE
        if self.phase == "approach":
            if self._on_peg(nut):  # dropped onto the peg after all: nothing left to do
                self.anchor = position
                self.goto("retreat")
            self._yaw = self._grasp_yaw(nut_yaw)
            target = self.hover_point(grasp_point)
            if yaw_error(rotation, self._yaw) > math.radians(20.0):
                target[2] = max(target[2], TURN_HEIGHT)
            if (
                np.linalg.norm(target - position) < 0.02
                and yaw_error(rotation, self._yaw) < math.radians(5.0)
                and gripper_command(env) <= OPEN
            ):
                self.goto("align")
            return Command(target, self._yaw, OPEN)
        if self.phase == "align":
            self._yaw = self._grasp_yaw(nut_yaw)
            target = grasp_point + s.hover * UP
            aligned = np.linalg.norm((target - position)[:2]) < 0.004 and yaw_error(rotation, self._yaw) < 0.05
            if aligned or self.phase_steps > 40:
                self.goto("descend")
            return Command(target, self._yaw, OPEN)
        if self.phase == "descend":
            if np.linalg.norm(grasp_point - position) < 0.005 or self.phase_steps > 40:
                self.start_grasp(grasp_point)
            return Command(grasp_point, self._yaw, OPEN, 0.6)
        if self.phase == "close":
            if self.phase_steps >= s.close_steps:
                self.goto("lift")
            return Command(self.anchor, self._yaw, CLOSE)
        if self.phase == "lift":
            if self.fumbles(position) or (self.phase_steps > 4 and not held):
                return self.let_go(position, self._yaw)
            if nut[2] > self._peg[2] + 0.11:  # the nut's underside is above the peg's top
                finger_yaw = nearest_equivalent(yaw_of(rotation), self._yaw, 2 * math.pi)  # unwrapped: the wrist's turn
                self._placing_yaw = self._turn_to_peg(finger_yaw, nut_yaw)
                self.goto("square_up")
            return Command(np.array([position[0], position[1], s.carry_height]), self._yaw, CLOSE, 0.8)
        if self.phase in ("square_up", "lower"):
            if not held and self._on_peg(nut):
                self.anchor = position
                self.goto("drop")
            elif not held:
                return self.let_go(position, self._yaw)
            # the nut turns with the hand: aim the hand so that the nut's centre comes over the peg
            nut_error = np.array([self._peg[0] - nut[0], self._peg[1] - nut[1], 0.0])
            near = np.linalg.norm(nut_error) < 0.015
            if self.phase == "square_up":
                self._near_steps = self._near_steps + 1 if near else 0
                squared = abs(wrap(nut_yaw, math.pi / 2)) < math.radians(4.0)
                if (squared and np.linalg.norm(nut_error) < 0.004) or self._near_steps > 25:
                    self._lowest, self._stall_steps, self._near_steps = nut[2], 0, 0
                    self.goto("lower")
                target = position + nut_error
                target[2] = s.carry_height
                return Command(target, self._placing_yaw, CLOSE)
            if nut[2] < self._lowest - 0.002:
                self._lowest, self._stall_steps = nut[2], 0
            else:
                self._stall_steps += 1
            if nut[2] < self._peg[2] + 0.005:  # well down the peg
                self.anchor = position
                self.goto("drop")
            elif self._stall_steps > 12:  # caught on the peg's top: back up and square up again
                self.retries += 1
                self.goto("square_up")
            descent = self._rest_height - nut[2] if np.linalg.norm(nut_error) < 0.008 else 0.0  # straight down only
            return Command(position + nut_error + descent * UP, self._placing_yaw, CLOSE, s.lower_speed)
        if self.phase == "drop":
            if self.phase_steps >= 8:
                self.goto("retreat")
            return Command(self.anchor, self._placing_yaw, OPEN)
        if self.phase == "retreat":
            return Command(self.anchor + RETREAT * UP, self._placing_yaw, OPEN, 0.6)
        if self.phase == "release":
            return self.let_go(position, self._yaw)
        raise AssertionError(f"unknown phase {self.phase!r}")


EXPERTS: dict[str, type[ScriptedExpert]] = {"lift": LiftExpert, "can": CanExpert, "square": SquareExpert}


def make_expert(task: str, rng: np.random.Generator, knobs: Knobs | None = None) -> ScriptedExpert:
    """The scripted expert of ``task``, drawing all its randomness from ``rng``."""
    if task not in EXPERTS:
        raise ValueError(f"no scripted expert for task {task!r}; known: {', '.join(EXPERTS)}")
    return EXPERTS[task](rng, knobs)


def episode_rngs(seed: int, episode: int) -> tuple[int, np.random.Generator]:
    """(env seed, expert generator) of episode ``episode`` of a run seeded with ``seed``."""
    env_seq, expert_seq = np.random.SeedSequence([seed, episode]).spawn(2)
    return int(env_seq.generate_state(1)[0]), np.random.default_rng(expert_seq)


@dataclass(frozen=True)
class EpisodeResult:
    operator: str
    steps: int
    first_success: int | None  # steps to the first success, None if it never succeeded
    success_steps: int  # steps on which the success condition held
    success_at_end: bool
    grasps: int
    final_phase: str


def rollout_episode(env: Any, expert: ScriptedExpert, *, stop_at_success: bool = False) -> EpisodeResult:
    """Reset ``expert`` on the env's current (just reset) episode and step it to the time limit."""
    horizon = robosuite_sim.LAYOUTS[expert.task].horizon
    expert.reset(env)
    first_success: int | None = None
    success_steps = steps = 0
    for steps in range(1, horizon + 1):
        _, reward, _, _ = env.step(expert.act(env))
        if reward >= 1.0:
            success_steps += 1
            first_success = steps if first_success is None else first_success
            if stop_at_success:
                break
    return EpisodeResult(
        expert.style.operator.name,
        steps,
        first_success,
        success_steps,
        bool(env._check_success()),
        expert.grasps,
        expert.phase,
    )


def expert_success(task: str, episodes: int = 50, seed: int = 0, progress: bool = True) -> dict[str, Any]:
    """Roll the expert of ``task`` out for ``episodes`` whole episodes (to the time limit), one after another in
    one env, episode ``i`` seeded by :func:`episode_rngs` ``(seed, i)``.

    An episode succeeds if the task's success condition (reward >= 1) holds on any step, as the
    benchmark scores it; its length is the number of steps to the first success.
    """
    from tqdm import tqdm

    if episodes < 1:
        raise ValueError(f"episodes must be at least 1, got {episodes}")
    env = robosuite_sim.make_raw_env(task, seed=seed)
    results = []
    for episode in tqdm(range(episodes), desc=f"{task} expert", unit="episode", disable=not progress):
        env_seed, rng = episode_rngs(seed, episode)
        robosuite_sim.seed_env(env, env_seed)
        env.reset()
        result = rollout_episode(env, make_expert(task, rng))
        success = result.first_success is not None
        results.append({"episode": episode, "env_seed": env_seed, "success": success, **asdict(result)})
    lengths = [r["first_success"] for r in results if r["first_success"] is not None]
    return {
        "task": task,
        "episodes": episodes,
        "seed": seed,
        "success_rate": float(np.mean([r["success"] for r in results])),
        "success_at_end_rate": float(np.mean([r["success_at_end"] for r in results])),
        "mean_length": float(np.mean(lengths)) if lengths else None,
        "per_episode": results,
    }
