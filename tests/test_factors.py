"""Factor and FactorSpace: validation errors, seeded sampling, grids, defaults."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from cc_envs.factors import Factor, FactorSpace


@pytest.fixture()
def space() -> FactorSpace:
    return FactorSpace(
        [
            Factor("mass", low=0.1, high=0.5, unit="kg"),
            Factor("size", low=0.05, high=0.10, unit="m", default=0.06),
            Factor("shape", choices=("cube", "sphere")),
        ]
    )


def test_defaults_and_order(space: FactorSpace) -> None:
    assert space.names == ("mass", "size", "shape")
    assert space.default == {"mass": pytest.approx(0.3), "size": 0.06, "shape": "cube"}
    assert list(space.validate({"shape": "sphere", "size": 0.07, "mass": 0.2})) == ["mass", "size", "shape"]


def test_validate_returns_exact_plain_values(space: FactorSpace) -> None:
    out = space.validate({"mass": np.float32(0.25), "size": 0.1, "shape": np.str_("sphere")})
    assert out == {"mass": float(np.float32(0.25)), "size": 0.1, "shape": "sphere"}
    assert type(out["mass"]) is float and type(out["shape"]) is str
    assert space.validate({"mass": 1 / 3, "size": 0.05, "shape": "cube"})["mass"] == 1 / 3
    assert space.validate({"mass": np.array(0.2), "size": 0.05, "shape": "cube"})["mass"] == 0.2


@pytest.mark.parametrize(
    ("values", "names"),
    [
        ({"mass": 0.2, "size": 0.06, "shape": "cube", "colour": 1.0}, ["colour", "mass [0.1, 0.5] kg"]),
        ({"mass": 0.2, "shape": "cube"}, ["missing", "size", "[0.05, 0.1] m"]),
        ({"mass": "heavy", "size": 0.06, "shape": "cube"}, ["mass", "real number", "[0.1, 0.5] kg"]),
        ({"mass": True, "size": 0.06, "shape": "cube"}, ["mass"]),
        ({"mass": [0.2], "size": 0.06, "shape": "cube"}, ["mass"]),
        ({"mass": float("nan"), "size": 0.06, "shape": "cube"}, ["mass", "finite"]),
        ({"mass": float("inf"), "size": 0.06, "shape": "cube"}, ["mass", "finite"]),
        ({"mass": -0.2, "size": 0.06, "shape": "cube"}, ["mass", "[0.1, 0.5] kg", "-0.2"]),
        ({"mass": 0.2, "size": 0.2, "shape": "cube"}, ["size", "[0.05, 0.1] m"]),
        ({"mass": 0.2, "size": 0.06, "shape": "cone"}, ["shape", "'cube', 'sphere'", "cone"]),
        ({"mass": 0.2, "size": 0.06, "shape": 1}, ["shape", "str"]),
    ],
)
def test_validate_errors_name_the_factor_and_range(
    space: FactorSpace, values: dict, names: list[str]
) -> None:
    with pytest.raises(ValueError) as info:
        space.validate(values)
    for name in names:
        assert name in str(info.value)


def test_partial_validation_only_checks_given(space: FactorSpace) -> None:
    assert space.validate({"size": 0.08}, partial=True) == {"size": 0.08}
    with pytest.raises(ValueError, match="size"):
        space.validate({"size": 0.5}, partial=True)


@given(st.floats(allow_nan=True, allow_infinity=True))
def test_any_float_is_accepted_iff_in_range(value: float) -> None:
    factor = Factor("mass", low=0.1, high=0.5, unit="kg")
    if math.isfinite(value) and 0.1 <= value <= 0.5:
        assert factor.validate(value) == value
    else:
        with pytest.raises(ValueError, match="'mass'"):
            factor.validate(value)


def test_sample_is_seeded_in_range_and_ignores_global_state(
    space: FactorSpace, monkeypatch: pytest.MonkeyPatch
) -> None:
    def global_rng(*args: object, **kwargs: object) -> None:
        raise AssertionError("sampling used NumPy's global RNG")

    names = ("random", "rand", "randn", "randint", "uniform", "normal", "choice", "shuffle", "permutation")
    for name in names:
        monkeypatch.setattr(np.random, name, global_rng)
    a = space.sample(200, np.random.default_rng(7))
    b = space.sample(200, 7)
    assert a == b
    assert a != space.sample(200, 8)
    masses = np.array([v["mass"] for v in a])
    assert masses.min() >= 0.1 and masses.max() <= 0.5 and masses.std() > 0.05
    assert {v["shape"] for v in a} == {"cube", "sphere"}
    assert all(space.validate(v) == v for v in a)


def test_grid_full_factorial_first_factor_slowest(space: FactorSpace) -> None:
    grid = space.grid({"mass": 5, "size": [0.05, 0.1], "shape": 2})
    assert len(grid) == 5 * 2 * 2
    assert [g["mass"] for g in grid[:4]] == [0.1] * 4
    assert [g["mass"] for g in grid[::4]] == [0.1, 0.2, 0.3, 0.4, 0.5]
    assert grid[:4] == [
        {"mass": 0.1, "size": 0.05, "shape": "cube"},
        {"mass": 0.1, "size": 0.05, "shape": "sphere"},
        {"mass": 0.1, "size": 0.1, "shape": "cube"},
        {"mass": 0.1, "size": 0.1, "shape": "sphere"},
    ]
    held = space.grid({"mass": 3})
    assert [g["size"] for g in held] == [0.06] * 3 and [g["shape"] for g in held] == ["cube"] * 3
    assert len(space.grid(4)) == 4 * 4 * 2


def test_grid_rejects_bad_input(space: FactorSpace) -> None:
    with pytest.raises(ValueError, match="colour"):
        space.grid({"colour": 3})
    with pytest.raises(ValueError, match="mass"):
        space.grid({"mass": [0.05]})
    with pytest.raises(ValueError, match="mass"):
        space.grid({"mass": []})


def test_factor_construction_errors() -> None:
    with pytest.raises(ValueError, match="low <= high"):
        Factor("mass", low=1.0, high=0.5)
    with pytest.raises(ValueError, match="either"):
        Factor("shape", low=0.0, high=1.0, choices=("cube",))
    with pytest.raises(ValueError, match="default"):
        Factor("mass", low=0.1, high=0.5, default=0.9)
    with pytest.raises(ValueError, match="duplicate"):
        FactorSpace([Factor("m", low=0, high=1), Factor("m", low=0, high=1)])


def test_restrictions_stay_inside_validity(space: FactorSpace) -> None:
    narrow = space["mass"].with_bounds(0.2, 0.3)
    assert (narrow.low, narrow.high, narrow.default) == (0.2, 0.3, 0.3)
    with pytest.raises(ValueError, match="mass"):
        space["mass"].with_bounds(0.0, 0.3)
    assert space["shape"].with_choices(["sphere"]).default == "sphere"
    assert space.subspace(["shape", "mass"]).names == ("shape", "mass")
