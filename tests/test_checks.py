"""The shared input checks, and the settings that use them agreeing on what an integer is."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import cc_envs  # noqa: F401  (registers the IDs)
from cc_agents.transfer import PPOSettings
from cc_envs.checks import check_int, check_number
from cc_envs.core import CEMSettings


def test_check_int_takes_python_and_numpy_integers_and_refuses_bools() -> None:
    assert check_int("n", 3, 1) == 3 and type(check_int("n", np.int64(3), 1)) is int
    assert check_int("n", -5) == -5
    for bad in (True, False, 2.0, "3", None, np.float64(2.0)):
        with pytest.raises(ValueError, match=r"^n must be an int >= 1, got "):
            check_int("n", bad, 1)
    with pytest.raises(ValueError, match=r"^n must be an int >= 2, got 1$"):
        check_int("n", 1, 2)
    with pytest.raises(ValueError, match=r"^n must be an int, got 'x'$"):
        check_int("n", "x")


def test_check_number_refuses_non_finite_out_of_range_and_bools() -> None:
    assert check_number("w", 2) == 2.0 and check_number("w", np.float32(0.5), 0, 1) == 0.5
    for bad in (math.nan, math.inf, True, "1", None):
        with pytest.raises(ValueError, match=r"^w must be a finite number"):
            check_number("w", bad)
    with pytest.raises(ValueError, match=r"in \[0, 1\], got 1\.5"):
        check_number("w", 1.5, 0, 1)
    with pytest.raises(ValueError, match=r">= 0, got -1"):
        check_number("w", -1, low=0)


def test_settings_agree_on_what_an_integer_is() -> None:
    """Each of these once took its own check: ``frame_skip=True`` passed as 1, NumPy integers were
    refused by some settings; now every integer setting takes both kinds of int and no bool."""
    with pytest.raises(ValueError, match="frame_skip must be an int >= 1, got True"):
        gym.make("CausalMass-v0", frame_skip=True)
    env = gym.make("CausalMass-v0", frame_skip=np.int64(2))
    assert env.unwrapped.frame_skip == 2
    env.close()
    assert CEMSettings(horizon=np.int64(4)).horizon == 4
    with pytest.raises(ValueError, match="horizon must be an int >= 1, got True"):
        CEMSettings(horizon=True)
    settings = PPOSettings(n_steps=np.int64(64), n_minibatches=np.int64(2))
    assert type(settings.n_steps) is int and settings.n_steps == 64  # config.json holds it
    with pytest.raises(ValueError, match="PPOSettings.n_epochs must be an int >= 1, got True"):
        PPOSettings(n_epochs=True)
