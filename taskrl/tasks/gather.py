"""Gather environments (Snake Gather, Ant Gather) as used by HiPPO.

Spec: thesis 001 §2.6 and docs/originals.md ("HiPPO"); object placement, lidar and reward
follow rllab's ``GatherEnv`` (Duan et al., 2016), which HiPPO used:

* 8 apples (+1) and 8 bombs (−1) on the even grid x, y ∈ {−6, −4, …, 4}, not within 2 of the
  origin (x² + y² < 2² is rejected), no two objects on one cell; a new configuration at every
  reset, drawn from the env's ``np_random``.
* Activity range 6, walls (in the XML) centred at ±7.
* An object is caught when the robot's xy (centre of mass of the robot, rllab's
  ``get_body_com("torso")``) is within ``catch_radius`` = 1; it is then removed.
* Two lidars (apples, bombs) of 10 bins, range 6, span 2π, reading 1 − dist/range of the
  closest object in the bin, 0 when the bin is empty; angles are relative to the robot's
  heading (ego-centric). Bin k covers angles [−span/2 + k·span/n, −span/2 + (k+1)·span/n),
  so with span 2π the object straight ahead falls in bin n/2 (rllab's layout).
* Actions: by default in [−1, 1], mapped linearly onto the motors' ctrl range (rllab's
  ``normalize(env)``, used by the HiPPO experiments; the Snake's motors take ±50);
  ``normalized_actions=False`` exposes the raw ctrl range.
* Ant: falling over (torso z ∉ [0.3, 1.0]) gives −10 (instead of any catch reward that step)
  and ends the episode. The episode also ends when no apples and no bombs are left, and is
  truncated after ``max_episode_steps`` steps.

Observation = robot ego observation (``qpos[2:]`` + ``qvel``; ``robot_obs_dim`` entries, first)
+ apple lidar (``n_bins``) + bomb lidar (``n_bins``) [+ the robot's (x, y) with ``com_obs``].

Options for the thesis 001 §2.6 comparisons (all off by default, so the envs above are
unchanged):

* ``com_velocity_penalty = c``: the reward of each step loses ``c · ‖v_com‖``, the speed over
  the ground of the robot's centre of mass (the finite difference of the robot's xy across the
  step, ÷ dt): the "extra penalty on the velocity of the Center of Mass" of Fig 2.6. The
  thesis gives no coefficient; the presets pick one (``taskrl.presets.hippo_baselines``).
* ``walls = False``: no walls around the arena (the wall-free pre-training env of the skills;
  with ``n_apples = n_bombs = 0`` the episode then only ends at ``max_episode_steps``).
* ``com_obs = True``: append the ground-truth (x, y) of the robot to the observation (after the
  lidars): what HIRO needs as its goal space (thesis 001 Fig 2.7).
* reset option ``{"layout_seed": k}``: from this reset on, every episode draws its objects from
  a generator seeded with ``k`` (the same configuration each episode) until a reset passes
  ``{"layout_seed": None}`` (MLSH's fixed environment configuration per period).
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from typing import ClassVar

import numpy as np
from gymnasium import spaces
from gymnasium.envs.mujoco import MujocoEnv

from taskrl.atomic import write_atomic

__all__ = ["AntGather", "GatherEnv", "SnakeGather", "lidar"]


def lidar(
    robot_xy,
    robot_yaw: float,
    objects_xy,
    n_bins: int = 10,
    sensor_range: float = 6.0,
    span: float = 2 * np.pi,
) -> np.ndarray:
    """Ego-centric lidar readings, shape ``(n_bins,)``.

    For each object within ``sensor_range`` the angle relative to the robot heading,
    wrapped to [−π, π), picks bin ``int((angle + span/2) / (span/n_bins))`` (objects with
    |angle| > span/2 are not seen); the bin reads ``1 − dist/sensor_range`` of its closest
    object, 0 if none.
    """
    readings = np.zeros(n_bins, dtype=np.float64)
    objs = np.asarray(objects_xy, dtype=np.float64).reshape(-1, 2)
    if objs.shape[0] == 0:
        return readings
    delta = objs - np.asarray(robot_xy, dtype=np.float64)[:2]
    dist = np.hypot(delta[:, 0], delta[:, 1])
    angle = np.arctan2(delta[:, 1], delta[:, 0]) - float(robot_yaw)
    angle = (angle + np.pi) % (2 * np.pi) - np.pi  # [-pi, pi)
    half = 0.5 * span
    seen = (dist <= sensor_range) & (np.abs(angle) <= half)
    if not np.any(seen):
        return readings
    bin_res = span / n_bins
    bins = np.clip(((angle[seen] + half) / bin_res).astype(np.int64), 0, n_bins - 1)
    intensity = 1.0 - dist[seen] / sensor_range
    np.maximum.at(readings, bins, intensity)  # closest object (highest reading) wins
    return readings


def _walls_xml(activity_range: float, walls: bool = True) -> str:
    if not walls:
        return ""
    d = activity_range + 1.0
    attrs = 'type="box" conaffinity="1" contype="0" condim="3" rgba="0.8 0.9 0.8 1"'
    return "\n".join(
        [
            f'<geom name="wall_s" {attrs} pos="0 {-d} 0" size="{d + 0.5} 0.5 1"/>',
            f'<geom name="wall_n" {attrs} pos="0 {d} 0" size="{d + 0.5} 0.5 1"/>',
            f'<geom name="wall_w" {attrs} pos="{-d} 0 0" size="0.5 {d + 0.5} 1"/>',
            f'<geom name="wall_e" {attrs} pos="{d} 0 0" size="0.5 {d + 0.5} 1"/>',
        ]
    )


_ASSETS = """
  <asset>
    <texture builtin="gradient" height="100" rgb1="1 1 1" rgb2="0 0 0" type="skybox" width="100"/>
    <texture builtin="flat" height="1278" mark="cross" markrgb="1 1 1" name="texgeom"
      random="0.01" rgb1="0.8 0.6 0.4" rgb2="0.8 0.6 0.4" type="cube" width="127"/>
    <texture builtin="checker" height="100" name="texplane" rgb1="0 0 0" rgb2="0.8 0.8 0.8"
      type="2d" width="100"/>
    <material name="MatPlane" reflectance="0.5" shininess="1" specular="1" texrepeat="60 60"
      texture="texplane"/>
    <material name="geom" texture="texgeom" texuniform="true"/>
  </asset>
"""

_LIGHT = (
    '<light cutoff="100" diffuse="1 1 1" dir="-0 0 -1.3" directional="true" exponent="1" '
    'pos="0 0 1.3" specular=".1 .1 .1"/>'
)


def snake_xml(activity_range: float = 6.0, n_links: int = 5, link_length: float = 0.5,
              walls: bool = True) -> str:
    """Planar 5-link snake in a viscous medium (Swimmer-like), motors ctrl ±50, walls.

    The head (torso) is placed so that the straight snake's centre of mass — the robot's xy —
    starts at the origin, like the Ant's: the objects' 2-unit keep-out around the origin then
    keeps every object out of the catch radius at reset."""
    half = link_length / 2
    centre = (n_links - 1) * link_length / 2
    body = ""
    for i in range(n_links - 1, 0, -1):
        pos = f"{-half:g} 0 0" if i == 1 else f"{-link_length:g} 0 0"
        body = (
            f'<body name="link{i}" pos="{pos}">'
            f'<geom density="1000" fromto="0 0 0 {-link_length:g} 0 0" size="0.1" type="capsule"/>'
            f'<joint axis="0 0 1" limited="true" name="motor{i}_rot" pos="0 0 0" '
            f'range="-100 100" type="hinge"/>{body}</body>'
        )
    motors = "\n".join(
        f'<motor ctrllimited="true" ctrlrange="-50 50" gear="1" joint="motor{i}_rot"/>'
        for i in range(1, n_links)
    )
    return f"""<mujoco model="snake_gather">
  <compiler angle="degree" coordinate="local" inertiafromgeom="true"/>
  <option density="4000" integrator="RK4" timestep="0.01" viscosity="0.1"/>
  <default>
    <geom conaffinity="0" condim="3" contype="1" material="geom" rgba="0.8 0.6 .4 1"/>
    <joint armature="0.1"/>
  </default>
{_ASSETS}
  <worldbody>
    {_LIGHT}
    <geom conaffinity="0" contype="0" condim="3" material="MatPlane" name="floor"
      pos="0 0 -0.1" rgba="0.8 0.9 0.8 1" size="40 40 0.1" type="plane"/>
    {_walls_xml(activity_range, walls)}
    <body name="torso" pos="{centre:g} 0 0">
      <camera name="track" mode="trackcom" pos="0 -3 3" xyaxes="1 0 0 0 1 1"/>
      <geom density="1000" fromto="{half:g} 0 0 {-half:g} 0 0" size="0.1" type="capsule"/>
      <joint axis="1 0 0" name="slider1" pos="0 0 0" type="slide"/>
      <joint axis="0 1 0" name="slider2" pos="0 0 0" type="slide"/>
      <joint axis="0 0 1" name="free_body_rot" pos="0 0 0" type="hinge"/>
      {body}
    </body>
  </worldbody>
  <actuator>
{motors}
  </actuator>
</mujoco>
"""


def ant_xml(activity_range: float = 6.0, gear: float = 30.0, walls: bool = True) -> str:
    """Gymnasium's ant.xml with low gear (30) and the Gather walls (none if not ``walls``)."""
    legs = [
        ("front_left_leg", 1, 1, "-1 1 0", "30 70", "left"),
        ("front_right_leg", -1, 1, "1 1 0", "-70 -30", "right"),
        ("back_leg", -1, -1, "-1 1 0", "-70 -30", "back"),
        ("right_back_leg", 1, -1, "1 1 0", "30 70", "rightback"),
    ]
    bodies = []
    for i, (name, sx, sy, axis, rng, gname) in enumerate(legs, start=1):
        a = b = f"{0.2 * sx:g} {0.2 * sy:g}"
        c = f"{0.4 * sx:g} {0.4 * sy:g}"
        bodies.append(
            f"""<body name="{name}" pos="0 0 0">
        <geom fromto="0.0 0.0 0.0 {a} 0.0" name="aux_{i}_geom" size="0.08" type="capsule"/>
        <body name="aux_{i}" pos="{a} 0">
          <joint axis="0 0 1" name="hip_{i}" pos="0.0 0.0 0.0" range="-30 30" type="hinge"/>
          <geom fromto="0.0 0.0 0.0 {b} 0.0" name="{gname}_leg_geom" size="0.08" type="capsule"/>
          <body pos="{b} 0">
            <joint axis="{axis}" name="ankle_{i}" pos="0.0 0.0 0.0" range="{rng}" type="hinge"/>
            <geom fromto="0.0 0.0 0.0 {c} 0.0" name="{gname}_ankle_geom" size="0.08"
              type="capsule"/>
          </body>
        </body>
      </body>"""
        )
    motors = "\n".join(
        f'<motor ctrllimited="true" ctrlrange="-1.0 1.0" joint="{j}" gear="{gear:g}"/>'
        for j in ["hip_4", "ankle_4", "hip_1", "ankle_1", "hip_2", "ankle_2", "hip_3", "ankle_3"]
    )
    body_xml = "\n      ".join(bodies)
    return f"""<mujoco model="ant_gather">
  <compiler angle="degree" coordinate="local" inertiafromgeom="true"/>
  <option integrator="RK4" timestep="0.01"/>
  <default>
    <joint armature="1" damping="1" limited="true"/>
    <geom conaffinity="0" condim="3" density="5.0" friction="1 0.5 0.5" margin="0.01"
      rgba="0.8 0.6 0.4 1"/>
  </default>
{_ASSETS}
  <worldbody>
    {_LIGHT}
    <geom conaffinity="1" condim="3" material="MatPlane" name="floor" pos="0 0 0"
      rgba="0.8 0.9 0.8 1" size="40 40 40" type="plane"/>
    {_walls_xml(activity_range, walls)}
    <body name="torso" pos="0 0 0.75">
      <camera name="track" mode="trackcom" pos="0 -3 0.3" xyaxes="1 0 0 0 0 1"/>
      <geom name="torso_geom" pos="0 0 0" size="0.25" type="sphere"/>
      <joint armature="0" damping="0" limited="false" margin="0.01" name="root" pos="0 0 0"
        type="free"/>
      {body_xml}
    </body>
  </worldbody>
  <actuator>
{motors}
  </actuator>
</mujoco>
"""


def _write_xml(xml: str, name: str) -> str:
    """Write ``xml`` once to a content-addressed file in the temp dir; return its path."""
    digest = hashlib.sha1(xml.encode()).hexdigest()[:16]
    folder = os.path.join(tempfile.gettempdir(), "taskrl_gather_xml")
    os.makedirs(folder, exist_ok=True)
    path = os.path.join(folder, f"{name}_{digest}.xml")
    if not os.path.exists(path):
        write_atomic(path, xml, fsync=False)  # a lost file is only written again
    return path


class GatherEnv(MujocoEnv):
    """Base class: robot MuJoCo model + apples/bombs kept in Python + two lidars."""

    metadata: ClassVar[dict] = {"render_modes": ["human", "rgb_array", "depth_array", "rgbd_tuple"]}

    #: reward (replacing any catch reward) when the robot falls over; Ant sets −10
    fall_reward = 0.0

    #: robot body whose subtree centre of mass is the robot's xy
    torso_name = "torso"

    def __init__(
        self,
        xml: str,
        xml_name: str,
        frame_skip: int,
        n_apples: int = 8,
        n_bombs: int = 8,
        activity_range: float = 6.0,
        robot_object_spacing: float = 2.0,
        catch_radius: float = 1.0,
        n_bins: int = 10,
        sensor_range: float = 6.0,
        sensor_span: float = 2 * np.pi,
        apple_reward: float = 1.0,
        bomb_reward: float = -1.0,
        max_episode_steps: int = 5000,
        reset_noise_scale: float = 0.1,
        normalized_actions: bool = True,
        com_velocity_penalty: float = 0.0,
        com_obs: bool = False,
        render_mode: str | None = None,
        **kwargs,
    ):
        if not (np.isfinite(com_velocity_penalty) and com_velocity_penalty >= 0):
            raise ValueError(f"com_velocity_penalty must be >= 0, got {com_velocity_penalty}")
        self.com_velocity_penalty = float(com_velocity_penalty)
        self.com_obs = bool(com_obs)
        self.layout_seed: int | None = None
        self.normalized_actions = bool(normalized_actions)
        self.n_apples = int(n_apples)
        self.n_bombs = int(n_bombs)
        self.activity_range = float(activity_range)
        self.robot_object_spacing = float(robot_object_spacing)
        self.catch_radius = float(catch_radius)
        self.n_bins = int(n_bins)
        self.sensor_range = float(sensor_range)
        self.sensor_span = float(sensor_span)
        self.apple_reward = float(apple_reward)
        self.bomb_reward = float(bomb_reward)
        self.max_episode_steps = int(max_episode_steps)
        self._reset_noise_scale = float(reset_noise_scale)
        self.apples = np.zeros((0, 2))
        self.bombs = np.zeros((0, 2))
        self._elapsed_steps = 0

        MujocoEnv.__init__(
            self,
            _write_xml(xml, xml_name),
            frame_skip,
            observation_space=None,
            render_mode=render_mode,
            **kwargs,
        )
        self.metadata = {**self.metadata, "render_fps": int(np.round(1.0 / self.dt))}
        self._torso_id = self.model.body(self.torso_name).id
        self.robot_obs_dim = int(self._robot_obs().size)
        self.obs_dim = self.robot_obs_dim + 2 * self.n_bins + (2 if self.com_obs else 0)
        self.observation_space = spaces.Box(-np.inf, np.inf, (self.obs_dim,), np.float64)
        low, high = self.model.actuator_ctrlrange.T.astype(np.float64)
        self._ctrl_mid, self._ctrl_half = (high + low) / 2, (high - low) / 2
        if self.normalized_actions:
            self.action_space = spaces.Box(-1.0, 1.0, low.shape, np.float32)

    def control(self, action) -> np.ndarray:
        """The motor commands for ``action``: with ``normalized_actions`` (rllab's
        ``normalize(env)``, which the HiPPO experiments wrap every env in) ``action ∈ [−1, 1]``
        maps linearly onto the actuators' ctrl range; otherwise ``action`` is the command."""
        a = np.asarray(action, dtype=np.float64)
        if not self.normalized_actions:
            return a
        return self._ctrl_mid + self._ctrl_half * np.clip(a, -1.0, 1.0)

    # ----- robot-specific hooks -------------------------------------------------------------
    def _robot_obs(self) -> np.ndarray:
        return np.concatenate([self.data.qpos.flat[2:], self.data.qvel.flat]).astype(np.float64)

    def _fell(self) -> bool:
        return False

    # ----- robot state ----------------------------------------------------------------------
    @property
    def robot_xy(self) -> np.ndarray:
        return self.data.subtree_com[self._torso_id][:2].copy()

    @property
    def robot_yaw(self) -> float:
        xmat = self.data.xmat[self._torso_id]
        return float(np.arctan2(xmat[3], xmat[0]))

    # ----- objects --------------------------------------------------------------------------
    def _sample_objects(self) -> tuple[np.ndarray, np.ndarray]:
        rng = (self.np_random if self.layout_seed is None
               else np.random.default_rng(self.layout_seed))
        half = int(self.activity_range // 2)
        taken: set[tuple[int, int]] = set()
        objs: list[tuple[int, int]] = []
        while len(objs) < self.n_apples + self.n_bombs:
            x, y = (int(v) * 2 for v in rng.integers(-half, half, size=2))
            if x * x + y * y < self.robot_object_spacing**2 or (x, y) in taken:
                continue
            taken.add((x, y))
            objs.append((x, y))
        arr = np.asarray(objs, dtype=np.float64).reshape(-1, 2)
        return arr[: self.n_apples].copy(), arr[self.n_apples :].copy()

    def readings(self) -> tuple[np.ndarray, np.ndarray]:
        xy, yaw = self.robot_xy, self.robot_yaw
        kw = {"n_bins": self.n_bins, "sensor_range": self.sensor_range, "span": self.sensor_span}
        return lidar(xy, yaw, self.apples, **kw), lidar(xy, yaw, self.bombs, **kw)

    def get_extra_state(self) -> dict:
        """Objects left and the step counter (for mid-episode checkpoints)."""
        return {"apples": self.apples.tolist(), "bombs": self.bombs.tolist(),
                "elapsed_steps": self._elapsed_steps, "layout_seed": self.layout_seed}

    def set_extra_state(self, state: dict) -> None:
        self.apples = np.asarray(state["apples"], np.float64).reshape(-1, 2)
        self.bombs = np.asarray(state["bombs"], np.float64).reshape(-1, 2)
        self._elapsed_steps = int(state["elapsed_steps"])
        seed = state.get("layout_seed")  # absent in checkpoints written before the option
        self.layout_seed = None if seed is None else int(seed)

    def _get_obs(self) -> np.ndarray:
        apple, bomb = self.readings()
        parts = [self._robot_obs(), apple, bomb]
        if self.com_obs:
            parts.append(self.robot_xy)
        return np.concatenate(parts)

    def _info(self) -> dict:
        return {
            "apples_left": len(self.apples),
            "bombs_left": len(self.bombs),
            "robot_xy": self.robot_xy,
        }

    # ----- gym API --------------------------------------------------------------------------
    def step(self, action):
        xy_before = self.robot_xy
        self.do_simulation(self.control(action), self.frame_skip)
        self._elapsed_steps += 1
        com_speed = float(np.hypot(*(self.robot_xy - xy_before)) / self.dt)
        info: dict = {"apples_caught": 0, "bombs_caught": 0, "fell": False,
                      "com_speed": com_speed}
        if self._fell():
            reward, terminated = self.fall_reward, True
            info["fell"] = True
        else:
            xy = self.robot_xy
            reward = 0.0
            r2 = self.catch_radius**2
            hit_a = np.sum((self.apples - xy) ** 2, axis=1) < r2
            hit_b = np.sum((self.bombs - xy) ** 2, axis=1) < r2
            info["apples_caught"] = int(hit_a.sum())
            info["bombs_caught"] = int(hit_b.sum())
            reward += self.apple_reward * hit_a.sum() + self.bomb_reward * hit_b.sum()
            self.apples = self.apples[~hit_a]
            self.bombs = self.bombs[~hit_b]
            terminated = (self.n_apples + self.n_bombs > 0 and len(self.apples) == 0
                          and len(self.bombs) == 0)
        if self.com_velocity_penalty > 0:
            reward -= self.com_velocity_penalty * com_speed
        truncated = (not terminated) and self._elapsed_steps >= self.max_episode_steps
        info.update(self._info())
        if self.render_mode == "human":
            self.render()
        return self._get_obs(), float(reward), bool(terminated), bool(truncated), info

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """gymnasium's reset; ``options={"layout_seed": k}`` fixes the object layout of this
        and later episodes (``None`` draws a new one each episode again; module docstring)."""
        if options and "layout_seed" in options:
            k = options["layout_seed"]
            self.layout_seed = None if k is None else int(k)
        return super().reset(seed=seed, options=options)

    def reset_model(self):
        noise = self._reset_noise_scale
        qpos = self.init_qpos + self.np_random.uniform(-noise, noise, size=self.model.nq)
        qvel = self.init_qvel + self._init_qvel_noise(noise)
        self.set_state(qpos, qvel)
        self.apples, self.bombs = self._sample_objects()
        self._elapsed_steps = 0
        return self._get_obs()

    def _init_qvel_noise(self, noise: float) -> np.ndarray:
        return self.np_random.uniform(-noise, noise, size=self.model.nv)

    def _get_reset_info(self) -> dict:
        return self._info()


class SnakeGather(GatherEnv):
    """Snake Gather: 5-link planar snake (4 motors, ctrl ±50) in a Swimmer-like viscous medium.

    Robot observation: qpos[2:] (heading + 4 joint angles) + qvel (7) = 12 entries.
    """

    def __init__(self, frame_skip: int = 4, activity_range: float = 6.0, walls: bool = True,
                 **kwargs):
        self.walls = bool(walls)
        super().__init__(
            snake_xml(activity_range, walls=self.walls),
            "snake_gather",
            frame_skip,
            activity_range=activity_range,
            **kwargs,
        )


class AntGather(GatherEnv):
    """Ant Gather: low-gear (gear 30) Ant; robot observation qpos[2:] + qvel = 27 entries.

    Falling over (torso z outside ``healthy_z_range`` = [0.3, 1.0]) gives ``fall_reward`` = −10
    and terminates the episode.
    """

    def __init__(
        self,
        frame_skip: int = 5,
        activity_range: float = 6.0,
        gear: float = 30.0,
        healthy_z_range: tuple[float, float] = (0.3, 1.0),
        fall_reward: float = -10.0,
        walls: bool = True,
        **kwargs,
    ):
        self.walls = bool(walls)
        self.healthy_z_range = (float(healthy_z_range[0]), float(healthy_z_range[1]))
        self.fall_reward = float(fall_reward)
        super().__init__(
            ant_xml(activity_range, gear, walls=self.walls),
            "ant_gather",
            frame_skip,
            activity_range=activity_range,
            **kwargs,
        )

    def _fell(self) -> bool:
        z = float(self.data.qpos[2])
        lo, hi = self.healthy_z_range
        return not (lo <= z <= hi) or not np.isfinite(self.data.qpos).all()

    def _init_qvel_noise(self, noise: float) -> np.ndarray:
        return noise * self.np_random.standard_normal(self.model.nv)
