"""Named causal factors: validity ranges, categorical choices, seeded sampling and grids.

A :class:`Factor` is one hidden physical parameter of an environment (a block's mass in kg, its
shape). A :class:`FactorSpace` is an ordered collection of factors; it validates user input, samples
populations with a :class:`numpy.random.Generator`, and builds full-factorial grids.

Values are plain Python types: ``float`` for continuous factors, ``str`` for categorical ones, so
that factor dicts serialise to JSON unchanged.
"""

from __future__ import annotations

import itertools
import math
import numbers
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, replace

import numpy as np

FactorValue = float | str
"""A factor value: a ``float`` (continuous factor) or a ``str`` (categorical factor)."""


@dataclass(frozen=True)
class Factor:
    """One causal factor.

    A continuous factor has ``low <= high`` (inclusive bounds, in ``unit``); a categorical factor
    has ``choices`` (plain strings such as ``"cube"``). Exactly one of the two kinds must be given.

    Parameters
    ----------
    name
        Identifier used as the key in factor dicts.
    low, high
        Inclusive bounds of a continuous factor.
    unit
        SI unit of a continuous factor (``"kg"``, ``"m"``, ``""`` for dimensionless).
    choices
        Allowed categories of a categorical factor.
    default
        The value an environment uses when the factor is not set. Defaults to the midpoint of
        ``[low, high]`` or the first choice.
    description
        One line for documentation and error messages.
    """

    name: str
    low: float | None = None
    high: float | None = None
    unit: str = ""
    choices: tuple[str, ...] | None = None
    default: FactorValue | None = None
    description: str = ""

    def __post_init__(self) -> None:
        if not self.name or not isinstance(self.name, str):
            raise ValueError(f"factor name must be a non-empty string, got {self.name!r}")
        if self.choices is not None:
            if self.low is not None or self.high is not None:
                raise ValueError(f"factor {self.name!r}: give either low/high or choices, not both")
            choices = tuple(self.choices)
            if not choices or not all(isinstance(c, str) for c in choices):
                raise ValueError(f"factor {self.name!r}: choices must be a non-empty tuple of str")
            if len(set(choices)) != len(choices):
                raise ValueError(f"factor {self.name!r}: choices must be unique, got {choices}")
            object.__setattr__(self, "choices", choices)
            default = choices[0] if self.default is None else self.default
        else:
            if self.low is None or self.high is None:
                raise ValueError(f"factor {self.name!r}: a continuous factor needs low and high")
            low, high = float(self.low), float(self.high)
            if not (math.isfinite(low) and math.isfinite(high)) or low > high:
                raise ValueError(
                    f"factor {self.name!r}: need finite low <= high, got [{self.low}, {self.high}]"
                )
            object.__setattr__(self, "low", low)
            object.__setattr__(self, "high", high)
            default = 0.5 * (low + high) if self.default is None else self.default
        try:
            object.__setattr__(self, "default", self.validate(default))
        except ValueError as error:
            raise ValueError(f"invalid default: {error}") from None

    @property
    def is_categorical(self) -> bool:
        """Whether the factor takes one of ``choices`` rather than a number."""
        return self.choices is not None

    @property
    def bounds(self) -> tuple[float, float]:
        """``(low, high)`` of a continuous factor; ``ValueError`` for a categorical one."""
        if self.low is None or self.high is None:
            raise ValueError(f"factor {self.name!r} is categorical and has no bounds")
        return self.low, self.high

    def _default(self) -> FactorValue:
        """``default``, which ``__post_init__`` has set (never None after it)."""
        if self.default is None:
            raise ValueError(f"factor {self.name!r} has no default")
        return self.default

    def describe_range(self) -> str:
        """The allowed values, as used in error messages (e.g. ``"[0.01, 2.0] kg"``)."""
        if self.choices is not None:
            return "one of " + ", ".join(repr(c) for c in self.choices)
        unit = f" {self.unit}" if self.unit else ""
        return f"[{self.low:g}, {self.high:g}]{unit}"

    def validate(self, value: object) -> FactorValue:
        """Return ``value`` as a plain ``float``/``str`` or raise ``ValueError`` naming the factor.

        Raises
        ------
        ValueError
            For a wrong type (a string for a continuous factor, a bool, an array), NaN or an
            infinite value, a value outside ``[low, high]``, or an unknown category.
        """
        if isinstance(value, np.ndarray) and value.ndim == 0:
            value = value.item()
        if self.choices is not None:
            if isinstance(value, np.str_):
                value = str(value)
            if not isinstance(value, str):
                raise ValueError(
                    f"factor {self.name!r} is categorical and needs a str, "
                    f"{self.describe_range()}; got {value!r} ({type(value).__name__})"
                )
            if value not in self.choices:
                raise ValueError(f"factor {self.name!r} must be {self.describe_range()}; got {value!r}")
            return value
        if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
            raise ValueError(
                f"factor {self.name!r} needs a real number in {self.describe_range()}; "
                f"got {value!r} ({type(value).__name__})"
            )
        number = float(value)
        if not math.isfinite(number):
            raise ValueError(f"factor {self.name!r} must be finite, in {self.describe_range()}; got {number}")
        low, high = self.bounds
        if not (low <= number <= high):
            raise ValueError(f"factor {self.name!r} must be in {self.describe_range()}; got {number:g}")
        return number

    def with_bounds(self, low: float, high: float) -> Factor:
        """A copy restricted to ``[low, high]``, which must lie inside this factor's bounds."""
        if self.is_categorical:
            raise ValueError(f"factor {self.name!r} is categorical and has no bounds")
        low, high = float(self.validate(low)), float(self.validate(high))
        default = min(max(float(self._default()), low), high)
        return replace(self, low=low, high=high, default=default)

    def with_choices(self, choices: Sequence[FactorValue]) -> Factor:
        """A copy restricted to ``choices``, each of which must be one of this factor's choices
        (``ValueError`` otherwise)."""
        if not self.is_categorical:
            raise ValueError(f"factor {self.name!r} is continuous and has no choices")
        valid = tuple(str(self.validate(c)) for c in choices)
        default = self.default if self.default in valid else valid[0]
        return replace(self, choices=valid, default=default)

    def linspace(self, num: int) -> list[FactorValue]:
        """``num`` evenly spaced values from ``low`` to ``high`` (all choices if categorical)."""
        if self.choices is not None:
            return list(self.choices)
        if num < 1:
            raise ValueError(f"factor {self.name!r}: need at least 1 grid point, got {num}")
        if num == 1:
            return [self._default()]
        # Rounding to 12 significant digits keeps grid values such as 0.3 exact in JSON and logs.
        return [float(f"{v:.12g}") for v in np.linspace(*self.bounds, num)]


class FactorSpace:
    """An ordered collection of :class:`Factor` objects.

    Parameters
    ----------
    factors
        The factors, in the order used by :meth:`grid`, :meth:`sample` and every returned dict.
    """

    def __init__(self, factors: Sequence[Factor]) -> None:
        factors = tuple(factors)
        if not all(isinstance(f, Factor) for f in factors):
            raise TypeError("FactorSpace takes a sequence of Factor objects")
        names = [f.name for f in factors]
        if len(set(names)) != len(names):
            raise ValueError(f"duplicate factor names in {names}")
        self._factors: dict[str, Factor] = {f.name: f for f in factors}

    # -- container protocol -------------------------------------------------------------------
    @property
    def names(self) -> tuple[str, ...]:
        """Factor names, in order."""
        return tuple(self._factors)

    def __getitem__(self, name: str) -> Factor:
        try:
            return self._factors[name]
        except KeyError:
            raise KeyError(f"unknown factor {name!r}; known factors: {list(self.names)}") from None

    def __contains__(self, name: object) -> bool:
        return name in self._factors

    def __iter__(self) -> Iterator[Factor]:
        return iter(self._factors.values())

    def __len__(self) -> int:
        return len(self._factors)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, FactorSpace) and tuple(self) == tuple(other)

    def __repr__(self) -> str:
        parts = ", ".join(f"{f.name}={f.describe_range()}" for f in self)
        return f"FactorSpace({parts})"

    # -- values ---------------------------------------------------------------------------------
    @property
    def default(self) -> dict[str, FactorValue]:
        """The default value of every factor."""
        return {f.name: f._default() for f in self}

    def validate(self, values: Mapping[str, object], partial: bool = False) -> dict[str, FactorValue]:
        """Check a factor dict and return it with plain values, in factor order.

        Parameters
        ----------
        values
            Factor name -> value.
        partial
            If True, names may be missing (for an intervention on some factors); the result then
            holds only the given names.

        Raises
        ------
        ValueError
            Naming the factor and its allowed range, for an unknown name, a missing name (unless
            ``partial``), a wrong type, NaN or an out-of-range value.
        """
        if not isinstance(values, Mapping):
            raise ValueError(f"factor values must be a mapping of name -> value, got {type(values).__name__}")
        unknown = [k for k in values if k not in self._factors]
        if unknown:
            allowed = "; ".join(f"{f.name} {f.describe_range()}" for f in self)
            raise ValueError(f"unknown factor(s) {unknown}; this space has: {allowed}")
        if not partial:
            missing = [f for f in self if f.name not in values]
            if missing:
                described = "; ".join(f"{f.name} {f.describe_range()}" for f in missing)
                raise ValueError(f"missing factor(s): {described}")
        return {f.name: f.validate(values[f.name]) for f in self if f.name in values}

    def sample(self, n: int, rng: np.random.Generator | int | None = None) -> list[dict[str, FactorValue]]:
        """Draw ``n`` factor dicts: continuous factors uniform in ``[low, high]``, categories uniform.

        Parameters
        ----------
        n
            Number of dicts.
        rng
            A Generator, or a seed for :func:`numpy.random.default_rng`. The global NumPy state is
            never used.
        """
        if not isinstance(n, numbers.Integral) or n < 0:
            raise ValueError(f"sample size must be a non-negative int, got {n!r}")
        rng = np.random.default_rng(rng)
        columns: dict[str, list[FactorValue]] = {}
        for f in self:
            if f.is_categorical:
                columns[f.name] = [f.choices[i] for i in rng.integers(len(f.choices), size=n)]
            else:
                columns[f.name] = [float(v) for v in rng.uniform(f.low, f.high, size=n)]
        return [{name: columns[name][i] for name in self.names} for i in range(n)]

    def grid(
        self, points: int | Mapping[str, int | Sequence[FactorValue]] = 5
    ) -> list[dict[str, FactorValue]]:
        """A full-factorial grid; the first factor varies slowest.

        Parameters
        ----------
        points
            An int: that many evenly spaced values for every continuous factor (all choices for
            categorical ones). A mapping: per factor, a number of points or an explicit list of
            values; factors left out are held at their default.
        """
        if isinstance(points, Mapping):
            unknown = [k for k in points if k not in self._factors]
            if unknown:
                raise ValueError(f"unknown factor(s) {unknown} in grid; known factors: {list(self.names)}")
        axes: list[list[FactorValue]] = []
        for f in self:
            spec = points.get(f.name) if isinstance(points, Mapping) else points
            if isinstance(points, Mapping) and f.name not in points:
                axes.append([f._default()])
            elif isinstance(spec, numbers.Integral) and not isinstance(spec, bool):
                axes.append(f.linspace(int(spec)))
            elif isinstance(spec, Sequence) and not isinstance(spec, str):
                if len(spec) == 0:
                    raise ValueError(f"factor {f.name!r}: grid values must not be empty")
                axes.append([f.validate(v) for v in spec])
            else:
                raise ValueError(f"factor {f.name!r}: grid points must be an int or a list, got {spec!r}")
        return [dict(zip(self.names, combo)) for combo in itertools.product(*axes)]

    def subspace(self, names: Sequence[str]) -> FactorSpace:
        """The factors named ``names``, in that order."""
        return FactorSpace([self[name] for name in names])
