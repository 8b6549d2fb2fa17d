"""Models compiled without MuJoCo's warning about their authors' deprecated ``settotalmass``.

Gymnasium's ``half_cheetah.xml`` and dm_control's ``cheetah.xml`` set the total mass with the compiler
attribute ``settotalmass``, which MuJoCo 3.3+ compiles as before but warns about on every compile
(to stderr and ``MUJOCO_LOG.TXT``, or through dm_control's logger). The files are not ours and the
masses they give are the intended ones, so the warning tells a user of these envs nothing they can act
on; every other MuJoCo warning passes to the handler that was installed.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager

import mujoco

SETTOTALMASS_WARNING = "compiler attribute 'settotalmass' is deprecated"


@contextmanager
def settotalmass_warning_dropped() -> Iterator[None]:
    """Within the block, MuJoCo's ``settotalmass`` deprecation warning is dropped; others pass."""
    previous: Callable[[str], None] | None = mujoco.get_mju_user_warning()

    def handler(message: str) -> None:
        if SETTOTALMASS_WARNING in message:
            return
        if previous is not None:
            previous(message)
        else:  # what MuJoCo's default handler shows
            print(f"WARNING: {message}", file=sys.stderr)

    mujoco.set_mju_user_warning(handler)
    try:
        yield
    finally:
        mujoco.set_mju_user_warning(previous)
