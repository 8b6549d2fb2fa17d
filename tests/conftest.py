"""Test-session set-up."""

from collections.abc import Callable, Iterator
from typing import TypeVar

import pytest

# glfw (imported by Gymnasium's MuJoCo rendering) rewrites its module globals at import, and that
# has failed with "dictionary changed size during iteration" when the first import happened inside
# a test with SB3's threads running: import it once here, before any test starts.
import cc_envs.locomotion.walkers  # noqa: F401

T = TypeVar("T")


@pytest.fixture(scope="module")
def one_torch_thread() -> Iterator[None]:
    """One torch thread for a module's PPO runs (the fastest on CPU for these small networks), the
    previous setting restored afterwards: no thread setting leaks between modules."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption(
        "--reverse", action="store_true", help="run the collected tests in reverse order (order dependence)"
    )


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    if config.getoption("--reverse"):
        items.reverse()


def _pybullet_clients() -> set[int]:
    import pybullet as pb

    return {i for i in range(256) if pb.isConnected(physicsClientId=i)}


@pytest.fixture(autouse=True)
def envs_are_closed() -> Iterator[None]:
    """Every test closes the pybullet scenes it opens (an env's ``close``, a population's):
    a physics client left connected after a test fails it."""
    before = _pybullet_clients()
    yield
    left = _pybullet_clients() - before
    assert not left, f"the test left {len(left)} pybullet client(s) connected: an env or population unclosed"


@pytest.fixture
def closing() -> Iterator[Callable[[T], T]]:
    """``closing(x)`` returns ``x`` and closes it when the test ends, passed or failed: for the envs,
    copies and populations a test makes where a ``try``/``finally`` would bury what it checks."""
    opened: list = []

    def register(thing: T) -> T:
        opened.append(thing)
        return thing

    yield register
    for thing in reversed(opened):
        thing.close()
