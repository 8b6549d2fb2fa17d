"""Test-session set-up."""

from collections.abc import Iterator

import pytest

# glfw (imported by Gymnasium's MuJoCo rendering) rewrites its module globals at import, and that
# has failed with "dictionary changed size during iteration" when the first import happened inside
# a test with SB3's threads running: import it once here, before any test starts.
import cc_envs.locomotion.walkers  # noqa: F401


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
