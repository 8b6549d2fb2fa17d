"""Progress bars of long searches (discovery, downstream planning): tqdm, a caller's factory, or none."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

ProgressFactory = Callable[[str, int], Any]
"""``(description, total) -> bar`` with ``update(n)``, ``set_postfix_str(s)`` and ``close()``."""


class _NoProgress:
    """The progress bar of ``progress=False``."""

    def update(self, n: int) -> None:
        pass

    def set_postfix_str(self, text: str) -> None:
        pass

    def close(self) -> None:
        pass


def progress_bar(progress: bool | ProgressFactory | None, description: str, total: int) -> Any:
    """A bar of ``total`` iterations: tqdm for True, ``progress(description, total)`` for a factory,
    a silent one for False or None."""
    if progress is False or progress is None:
        return _NoProgress()
    if callable(progress) and progress is not True:
        return progress(description, total)
    from tqdm.auto import tqdm

    return tqdm(total=total, desc=description, unit="iter", leave=True)
