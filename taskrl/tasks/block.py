"""The Block environments of HiPPO (thesis 001, §2.6): Hopper Block and HalfCheetah Block.

Walls of random heights stand at regular intervals along x; the robot gets ``+1`` the first
time its torso passes each wall (sparse reward, nothing else). The observation is the robot's
usual gymnasium-v5 observation followed by 8 wall features::

    [robot obs (robot_obs_dim) | next wall (4) | previous wall (4)]
    wall features = (dx, height, length, x)

* ``dx = wall_x - torso_x``: signed offset of the wall's centre from the torso (positive
  ahead, negative behind), the thesis's "distance to the wall from the agent";
* ``height``: the wall's height above the floor; ``length``: its extent along x;
* ``x``: the x-position of the wall's centre.

The thesis lists exactly these: "the height and length of the next wall, the x-position of the
next wall, and the distance to the wall from the agent", and "the same wall observations for the
previous wall, which the agent can still interact with".

A wall counts as *passed* once the torso x is beyond its far face (``x + length / 2``); the
*next* wall is the first wall not passed, the *previous* wall the last one passed. Before the
first wall the previous wall is a phantom wall of height and length 0 one interval behind the
first wall (i.e. at the start, x = 0 with the defaults); after the last wall the next wall is a
phantom of height and length 0 one interval beyond it. Phantom walls have no geometry and give
no reward.

Values the thesis does not give (chosen here, all configurable):

* walls: ``n_walls`` (Hopper 25, HalfCheetah 50), one every ``wall_spacing`` metres (Hopper 2 m,
  HalfCheetah 4 m: room for the longer robot to land between walls), the first one
  ``wall_spacing`` ahead of the start; length (x extent) 0.2 m, 2 m wide (y);
* heights i.i.d. ``U[0.1, 0.4]`` m, drawn from ``env.np_random`` at every reset;
* the robot part is gymnasium's v5 observation (x excluded, qvel clipped to ±10 for Hopper):
  11-d for Hopper, 17-d for HalfCheetah. The thesis's 14 / 20 are rllab's robot observations
  (rllab adds the torso COM and, for Hopper, the x position); we keep gymnasium's;
* termination: Hopper's usual gymnasium unhealthy condition (z > 0.7, |pitch| < 0.2, state
  within ±100); HalfCheetah never terminates. Time limit: ``horizon`` = 1000 steps (docs/originals.md),
  reported as ``truncated``.

The walls are box geoms added to the world body of gymnasium's own XML (edited with
``xml.etree``); each box is ``max height`` tall and is moved vertically so that its top sits at the
sampled height (the part below the floor is never touched), so only ``geom_pos`` changes between
episodes and MuJoCo's bounding volumes stay valid.

Options for the thesis 001 §2.6 comparisons (all off by default, so the envs above are
unchanged):

* ``com_velocity_penalty = c``: each step's reward loses ``c · |v_com,x|``, the forward speed of
  the robot's centre of mass (the torso subtree's, finite difference across the step ÷ dt):
  the "extra penalty on the velocity of the Center of Mass" of Fig 2.6 (no coefficient in the
  thesis; the presets pick one).
* ``walls = False``: the wall-free env the DIAYN skills are trained in (thesis 001 §2.6, "an
  environment without any walls"): every wall sinks below the floor, reads height 0 and gives no
  reward (the observation keeps its size, so the same networks fit both envs).
* ``com_obs = True``: append the ground-truth centre of mass (x, z) to the observation (HIRO's
  goal space, Fig 2.7).
* reset option ``{"layout_seed": k}``: every later episode draws its wall heights from a
  generator seeded with ``k`` (one fixed configuration; ``None`` undoes it): MLSH's fixed
  environment configuration per period.
"""

from __future__ import annotations

import os
import tempfile
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import gymnasium.envs.mujoco as gym_mujoco
import numpy as np
from gymnasium import utils
from gymnasium.envs.mujoco.half_cheetah_v5 import HalfCheetahEnv
from gymnasium.envs.mujoco.hopper_v5 import HopperEnv
from gymnasium.spaces import Box

WALL_OBS_DIM = 4  # (dx, height, length, x) per wall
ASSETS = Path(gym_mujoco.__file__).parent / "assets"


def _block_xml(
    base: str, n_walls: int, spacing: float, length: float, width: float, max_height: float
) -> str:
    """gymnasium's ``base`` XML plus ``n_walls`` box geoms named ``wall_i``; returns the text."""
    root = ET.parse(ASSETS / base).getroot()
    world = root.find("worldbody")
    assert world is not None
    last_x = spacing * n_walls
    floor = world.find("geom[@name='floor']")
    if floor is not None:  # visual only (planes collide everywhere), but show the whole course
        size = [float(v) for v in floor.get("size", "20 20 0.125").split()]
        size[0] = max(size[0], last_x + 20.0)
        floor.set("size", " ".join(f"{v:g}" for v in size))
    for i in range(n_walls):
        ET.SubElement(
            world,
            "geom",
            {
                "name": f"wall_{i}",
                "type": "box",
                "pos": f"{spacing * (i + 1):g} 0 {-max_height / 2:g}",
                "size": f"{length / 2:g} {width / 2:g} {max_height / 2:g}",
                "contype": "1",
                "conaffinity": "1",
                "condim": "3",
                "rgba": "0.3 0.3 0.8 1",
            },
        )
    return ET.tostring(root, encoding="unicode")


class _BlockMixin:
    """Wall layout, reward and observation shared by both Block envs."""

    # set by the concrete classes / MujocoEnv
    model: Any
    data: Any
    np_random: np.random.Generator

    _base_env: Any
    _base_xml: str

    def _build(
        self, horizon: int, n_walls: int, wall_spacing: float, wall_length: float,
        wall_width: float, wall_height_range: tuple[float, float], kwargs: dict[str, Any],
        walls: bool = True, com_velocity_penalty: float = 0.0, com_obs: bool = False,
    ) -> None:
        """The shared constructor: walls, XML with the walls, gymnasium's env, pickling."""
        if not (np.isfinite(com_velocity_penalty) and com_velocity_penalty >= 0):
            raise ValueError(f"com_velocity_penalty must be >= 0, got {com_velocity_penalty}")
        self.walls = bool(walls)
        self.com_velocity_penalty = float(com_velocity_penalty)
        self.com_obs = bool(com_obs)
        self.layout_seed: int | None = None
        self._init_walls(n_walls, wall_spacing, wall_length, wall_width, wall_height_range, horizon)
        path = self._make_xml_file(self._base_xml)
        try:
            self._base_env.__init__(self, xml_file=path, **kwargs)
        finally:
            os.unlink(path)
        utils.EzPickle.__init__(
            self, horizon, n_walls, wall_spacing, wall_length, wall_width, wall_height_range,
            walls=self.walls, com_velocity_penalty=self.com_velocity_penalty,
            com_obs=self.com_obs, **kwargs,
        )
        self._finish_init(self._base_env._get_obs(self).size)

    def _init_walls(
        self,
        n_walls: int,
        wall_spacing: float,
        wall_length: float,
        wall_width: float,
        wall_height_range: tuple[float, float],
        horizon: int,
    ) -> None:
        lo, hi = (float(v) for v in wall_height_range)
        if not 0.0 < lo <= hi:
            raise ValueError(f"wall_height_range must satisfy 0 < low <= high, got {(lo, hi)}")
        if n_walls < 1 or wall_spacing <= wall_length or wall_length <= 0 or horizon < 1:
            raise ValueError("need n_walls >= 1, horizon >= 1, 0 < wall_length < wall_spacing")
        self.n_walls = int(n_walls)
        self.wall_spacing = float(wall_spacing)
        self.wall_length = float(wall_length)
        self.wall_width = float(wall_width)
        self.wall_height_range = (lo, hi)
        self.horizon = int(horizon)
        self.wall_x = self.wall_spacing * np.arange(1, self.n_walls + 1, dtype=np.float64)
        self.wall_heights = np.full(self.n_walls, hi)
        self._cleared = np.zeros(self.n_walls, dtype=bool)
        self._t = 0

    def _make_xml_file(self, base: str) -> str:
        text = _block_xml(
            base,
            self.n_walls,
            self.wall_spacing,
            self.wall_length,
            self.wall_width,
            self.wall_height_range[1],
        )
        fd, path = tempfile.mkstemp(prefix="taskrl_block_", suffix=".xml")
        with os.fdopen(fd, "w") as f:
            f.write(text)
        return path

    def _finish_init(self, robot_obs_dim: int) -> None:
        self.robot_obs_dim = int(robot_obs_dim)
        self._wall_geom_ids = np.array(
            [self.model.geom(f"wall_{i}").id for i in range(self.n_walls)], dtype=np.int64
        )
        self._torso_id = self.model.body("torso").id
        dim = self.robot_obs_dim + 2 * WALL_OBS_DIM + (2 if self.com_obs else 0)
        self.observation_space = Box(low=-np.inf, high=np.inf, shape=(dim,), dtype=np.float64)
        self._apply_heights()

    # ---- layout ------------------------------------------------------------------------
    def sample_walls(self) -> None:
        """Draw a new configuration of wall heights from ``np_random`` (done at every reset; from
        a generator seeded with ``layout_seed`` when set; all 0 without walls)."""
        lo, hi = self.wall_height_range
        rng = (self.np_random if self.layout_seed is None
               else np.random.default_rng(self.layout_seed))
        heights = rng.uniform(lo, hi, size=self.n_walls)
        self.set_wall_heights(heights if self.walls else np.zeros(self.n_walls))

    def set_wall_heights(self, heights: Any) -> None:
        """Set the wall heights (the next ``mj_forward``/step places the geoms)."""
        h = np.asarray(heights, dtype=np.float64)
        if h.shape != (self.n_walls,):
            raise ValueError(f"expected {self.n_walls} heights, got shape {h.shape}")
        self.wall_heights = h.copy()
        self._apply_heights()

    def get_extra_state(self) -> dict[str, Any]:
        """Wall heights, walls already cleared and the step counter (mid-episode checkpoints)."""
        return {"heights": self.wall_heights.tolist(), "cleared": self._cleared.tolist(),
                "t": self._t, "layout_seed": self.layout_seed}

    def set_extra_state(self, state: dict[str, Any]) -> None:
        self.set_wall_heights(state["heights"])
        self._cleared = np.asarray(state["cleared"], dtype=bool)
        self._t = int(state["t"])
        seed = state.get("layout_seed")  # absent in checkpoints written before the option
        self.layout_seed = None if seed is None else int(seed)

    def _apply_heights(self) -> None:
        half = self.wall_height_range[1] / 2.0  # box half-height (fixed size)
        top = self.wall_heights if self.walls else np.full(self.n_walls, -2.0 * half)
        self.model.geom_pos[self._wall_geom_ids, 2] = top - half

    # ---- queries -----------------------------------------------------------------------
    @property
    def torso_x(self) -> float:
        return float(self.data.body("torso").xpos[0])

    def _n_passed(self, x: float) -> int:
        """Number of walls whose far face is behind ``x`` (they are sorted by x)."""
        return int(np.searchsorted(self.wall_x + self.wall_length / 2.0, x, side="left"))

    def wall_obs(self) -> np.ndarray:
        """``(8,)``: next wall (dx, h, len, x) then previous wall (dx, h, len, x)."""
        x = self.torso_x
        k = self._n_passed(x)
        if k < self.n_walls:
            nxt = (self.wall_x[k], self.wall_heights[k], self.wall_length)
        else:
            nxt = (self.wall_x[-1] + self.wall_spacing, 0.0, 0.0)
        if k > 0:
            prev = (self.wall_x[k - 1], self.wall_heights[k - 1], self.wall_length)
        else:
            prev = (self.wall_x[0] - self.wall_spacing, 0.0, 0.0)
        return np.array(
            [nxt[0] - x, nxt[1], nxt[2], nxt[0], prev[0] - x, prev[1], prev[2], prev[0]],
            dtype=np.float64,
        )

    def _wall_reward(self) -> tuple[float, int]:
        """+1 per wall passed for the first time this episode; returns (reward, n_new)
        (always (0, 0) without walls)."""
        if not self.walls:
            return 0.0, 0
        k = self._n_passed(self.torso_x)
        new = ~self._cleared[:k]
        n_new = int(new.sum())
        self._cleared[:k] = True
        return float(n_new), n_new

    @property
    def walls_cleared(self) -> int:
        return int(self._cleared.sum())

    # ---- gymnasium API -----------------------------------------------------------------
    def _robot_obs(self) -> np.ndarray:
        """The robot's own gymnasium observation (first in this env's observation)."""
        return self._base_env._get_obs(self)

    @property
    def com_xz(self) -> np.ndarray:
        """The (x, z) of the robot's centre of mass (the torso subtree's)."""
        return self.data.subtree_com[self._torso_id][[0, 2]].copy()

    def _get_obs(self) -> np.ndarray:
        parts = [self._robot_obs(), self.wall_obs()]
        if self.com_obs:
            parts.append(self.com_xz)
        return np.concatenate(parts)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """gymnasium's reset; ``options={"layout_seed": k}`` fixes the wall heights of this and
        later episodes (``None`` undoes it; module docstring)."""
        if options and "layout_seed" in options:
            k = options["layout_seed"]
            self.layout_seed = None if k is None else int(k)
        return super().reset(seed=seed, options=options)  # type: ignore[misc]

    def _terminated(self) -> bool:
        return False

    def reset_model(self) -> np.ndarray:
        self.sample_walls()
        self._cleared[:] = False
        self._t = 0
        return super().reset_model()  # type: ignore[misc]  # sets the state, calls _get_obs

    def _get_reset_info(self) -> dict[str, Any]:
        return {
            "x_position": self.torso_x,
            "walls_cleared": 0,
            "wall_heights": self.wall_heights.copy(),
        }

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        x_before = float(self.data.subtree_com[self._torso_id][0])
        self.do_simulation(action, self.frame_skip)  # type: ignore[attr-defined]
        self._t += 1
        com_speed = abs(float(self.data.subtree_com[self._torso_id][0]) - x_before) / float(
            self.dt)  # type: ignore[attr-defined]
        reward, n_new = self._wall_reward()
        if self.com_velocity_penalty > 0:
            reward -= self.com_velocity_penalty * com_speed
        obs = self._get_obs()
        terminated = self._terminated()
        truncated = self._t >= self.horizon
        info = {
            "x_position": self.torso_x,
            "walls_cleared": self.walls_cleared,
            "new_walls_cleared": n_new,
            "com_speed": com_speed,
        }
        if self.render_mode == "human":  # type: ignore[attr-defined]
            self.render()  # type: ignore[attr-defined]
        return obs, reward, terminated, truncated, info


class HopperBlock(_BlockMixin, HopperEnv):
    """Hopper jumping over walls; falling (gymnasium's unhealthy condition) ends the episode.

    ``kwargs`` go to gymnasium's ``HopperEnv`` (e.g. ``healthy_z_range``, ``reset_noise_scale``,
    ``render_mode``); its dense reward terms are not used.
    """

    _base_env = HopperEnv
    _base_xml = "hopper.xml"

    def __init__(
        self,
        horizon: int = 1000,
        n_walls: int = 25,
        wall_spacing: float = 2.0,
        wall_length: float = 0.2,
        wall_width: float = 2.0,
        wall_height_range: tuple[float, float] = (0.1, 0.4),
        walls: bool = True,
        com_velocity_penalty: float = 0.0,
        com_obs: bool = False,
        **kwargs: Any,
    ) -> None:
        self._build(horizon, n_walls, wall_spacing, wall_length, wall_width, wall_height_range,
                    kwargs, walls, com_velocity_penalty, com_obs)

    def _terminated(self) -> bool:
        return (not self.is_healthy) and self._terminate_when_unhealthy


class HalfCheetahBlock(_BlockMixin, HalfCheetahEnv):
    """HalfCheetah jumping over walls (never terminates; truncated at ``horizon``).

    ``kwargs`` go to gymnasium's ``HalfCheetahEnv``; its dense reward terms are not used.
    """

    _base_env = HalfCheetahEnv
    _base_xml = "half_cheetah.xml"

    def __init__(
        self,
        horizon: int = 1000,
        n_walls: int = 50,
        wall_spacing: float = 4.0,
        wall_length: float = 0.2,
        wall_width: float = 2.0,
        wall_height_range: tuple[float, float] = (0.1, 0.4),
        walls: bool = True,
        com_velocity_penalty: float = 0.0,
        com_obs: bool = False,
        **kwargs: Any,
    ) -> None:
        self._build(horizon, n_walls, wall_spacing, wall_length, wall_width, wall_height_range,
                    kwargs, walls, com_velocity_penalty, com_obs)


__all__ = ["WALL_OBS_DIM", "HalfCheetahBlock", "HopperBlock"]
