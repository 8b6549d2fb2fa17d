"""The episode length that the ``gym.make`` call building an env is about to apply.

Gymnasium applies ``max_episode_steps`` as a ``TimeLimit`` wrapper *around* the env and never tells
the env, while a TriFinger env's observation counts the time left down over its episode (CausalWorld's
layout). Gymnasium's hook for wrappers outside the time limit, a spec's ``additional_wrappers``, makes
``gym.make_vec(ID, vectorization_mode="vector_entry_point")`` refuse the ID, so it cannot carry the
length either. The env therefore reads it from the ``make`` call that is constructing it: ``make``'s
own ``max_episode_steps`` argument, else the spec's. Every route to an env goes through that call
(``gym.make``, ``make_vec`` in every mode, populations, the rollout engine's workers), and an env built
directly or replayed by pickling finds none and keeps its constructor argument.
"""

from __future__ import annotations

import sys
from types import FrameType

from gymnasium.envs import registration

_SEARCH_DEPTH = 8
"""Frames above the caller searched for ``make`` (subclass ``__init__`` chains add a few)."""


def length_from_make() -> int | None:
    """The ``max_episode_steps`` of the ``TimeLimit`` that the ``gym.make`` call constructing the
    caller will apply (its argument, else the registered one); the registered length where the call
    disables the limit (``max_episode_steps=-1``); None when no ``make`` call is constructing it."""
    frame: FrameType | None = sys._getframe(1)
    for _ in range(_SEARCH_DEPTH):
        frame = frame.f_back if frame is not None else None
        if frame is None:
            return None
        if frame.f_code is registration.make.__code__:
            requested = frame.f_locals.get("max_episode_steps")
            if isinstance(requested, int) and requested > 0:
                return requested
            registered = getattr(frame.f_locals.get("env_spec"), "max_episode_steps", None)
            return registered if isinstance(registered, int) and registered > 0 else None
    return None
