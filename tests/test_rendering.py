"""What the TriFinger frames show, on both simulators: the blocks (red), a task's goal marker (green,
translucent) where the goal is, and the two blocks of the tower scene."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from scipy import ndimage

import cc_envs  # noqa: F401

SIMULATORS = ["pybullet", "mujoco"]
SIZE = {"render_mode": "rgb_array", "render_width": 160, "render_height": 120}


def _red(frame: np.ndarray) -> np.ndarray:
    r, g, b = (frame[..., i].astype(int) for i in range(3))
    return (r > 120) & (r > g + 60) & (r > b + 60)


def _green(frame: np.ndarray) -> np.ndarray:
    r, g, b = (frame[..., i].astype(int) for i in range(3))
    return (g > r + 30) & (g > b + 30)


def _goal_moved_to(env: gym.Env, xy: tuple[float, float]) -> np.ndarray:
    """The frame after the goal marker is placed at ``xy`` on the table (block and robot unchanged)."""
    scene = env.unwrapped.scene
    size = float(env.unwrapped.factors["size"]) if "size" in env.unwrapped.factors else 0.065
    scene.place_goal(0, (xy[0], xy[1], 0.5 * size), (0.0, 0.0, 0.0, 1.0))
    return env.render()


@pytest.mark.parametrize("simulator", SIMULATORS)
def test_a_goal_scene_shows_the_block_and_the_goal_marker_where_the_goal_is(simulator: str) -> None:
    env = gym.make("CausalTransferMass-v0", simulator=simulator, **SIZE)
    try:
        env.reset(seed=0)
        frame = env.render()
        assert frame.shape == (120, 160, 3) and frame.dtype == np.uint8
        assert _red(frame).sum() > 20, "the block is in view"
        left, right = _goal_moved_to(env, (-0.08, 0.0)), _goal_moved_to(env, (0.08, 0.0))
        # Only the marker moved: the pixels that changed are its two places, green in the frame
        # that shows it there (the robot's links have green parts too, which do not move).
        changed = np.abs(left.astype(int) - right.astype(int)).max(axis=-1) > 30
        at_left, at_right = changed & _green(left), changed & _green(right)
        assert at_left.sum() > 10 and at_right.sum() > 10, "the goal marker is drawn where the goal is"
        # The camera looks along -y: the goal at x = +0.08 m is further right in the frame.
        shift = ndimage.center_of_mass(at_right)[1] - ndimage.center_of_mass(at_left)[1]
        assert shift > 10
    finally:
        env.close()


@pytest.mark.parametrize("simulator", SIMULATORS)
def test_the_tower_scene_shows_two_blocks(simulator: str) -> None:
    env = gym.make("CausalStackingTower-v0", simulator=simulator, **SIZE)
    try:
        env.reset(seed=0)
        red = _red(env.render())
        labels, _ = ndimage.label(red)
        sizes = np.bincount(labels.ravel())[1:]
        assert (sizes > 10).sum() >= 2, "two blocks in view"
    finally:
        env.close()


@pytest.mark.parametrize("simulator", SIMULATORS)
def test_rendering_leaves_the_episode_unchanged(simulator: str) -> None:
    """A frame between steps changes nothing the env returns (Travel: the goal moves every step)."""
    actions = np.random.default_rng(0).uniform(-1, 1, (30, 9)).astype(np.float32)
    runs = []
    for render in (False, True):
        env = gym.make("CausalTravel-v0", simulator=simulator, **SIZE)
        try:
            obs, _ = env.reset(seed=3)
            out = [obs]
            for action in actions:
                out.append(env.step(action)[0])
                if render:
                    env.render()
            runs.append(np.stack(out))
        finally:
            env.close()
    np.testing.assert_array_equal(runs[0], runs[1])
