"""Named views of observation arrays: the features the causal-curiosity reward compares.

A feature spec is a string or a sequence of strings; each string is

- an observation part named in the env's ``observation_slices`` (``"block_position"``);
- a part restricted to one coordinate, ``"block_position:z"`` (``x``, ``y``, ``z``, ``w`` or an index);
- a derived feature the env class declares in ``derived_features`` (``"block_pose"``,
  ``"block_displacement"``); a derived feature may use time, which is axis -2 of the
  observations (..., T, obs_dim).

Several strings are concatenated along the last axis, in order.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence

import numpy as np

DerivedFeature = Callable[[np.ndarray, Mapping[str, slice]], np.ndarray]
"""``f(observations (..., obs_dim), observation_slices) -> (..., F)``."""

_COORDINATES = {"x": 0, "y": 1, "z": 2, "w": 3}


def feature_names(spec: str | Sequence[str]) -> tuple[str, ...]:
    """A feature spec as a tuple of strings."""
    if isinstance(spec, str):
        return (spec,)
    names = tuple(spec)
    if not names or not all(isinstance(n, str) for n in names):
        raise ValueError(f"features must be a non-empty str or sequence of str, got {spec!r}")
    return names


def select_features(
    observations: np.ndarray,
    spec: str | Sequence[str],
    observation_slices: Mapping[str, slice],
    derived: Mapping[str, DerivedFeature] | None = None,
) -> np.ndarray:
    """Extract the features named by ``spec`` from ``observations`` (..., obs_dim) -> (..., F).

    Raises
    ------
    ValueError
        For an unknown part or derived feature (listing the known ones) or a bad coordinate.
    """
    derived = derived or {}
    columns = []
    for name in feature_names(spec):
        part, _, coordinate = name.partition(":")
        if part in derived and not coordinate:
            columns.append(np.asarray(derived[part](observations, observation_slices)))
            continue
        if part not in observation_slices:
            known = sorted(observation_slices) + sorted(derived)
            raise ValueError(f"unknown feature {name!r}; known features: {known}")
        block = observations[..., observation_slices[part]]
        if coordinate:
            index = _COORDINATES.get(coordinate)
            if index is None and coordinate.isdigit():
                index = int(coordinate)
            if index is None or index >= block.shape[-1]:
                raise ValueError(
                    f"feature {name!r}: coordinate {coordinate!r} not in {part!r} of size {block.shape[-1]} "
                    "(use x, y, z, w or an index)"
                )
            block = block[..., index : index + 1]
        columns.append(block)
    return columns[0] if len(columns) == 1 else np.concatenate(columns, axis=-1)


def validate_features(
    spec: str | Sequence[str],
    observation_slices: Mapping[str, slice],
    derived: Mapping[str, DerivedFeature] | None = None,
) -> tuple[str, ...]:
    """Check a feature spec against an env's observation layout; returns the names as a tuple."""
    names = feature_names(spec)
    width = max(s.stop for s in observation_slices.values())
    select_features(np.zeros((1, 2, width)), names, observation_slices, derived)
    return names
