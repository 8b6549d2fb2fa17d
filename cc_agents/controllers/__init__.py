"""Scripted controllers of the TriFinger (pybullet): force-controlled grasps, lifts, pushes, stacks.

- :mod:`~cc_agents.controllers.forces`: fitting fingertip forces into a finger's torque box and
  friction cone (:func:`fit_torque`, :func:`allocate`, :func:`squeeze_window`, ...).
- :mod:`~cc_agents.controllers.rig`: :class:`Rig`, one block env and the scripted lift and push
  (:meth:`Rig.lift` -> :class:`LiftOutcome`, :meth:`Rig.push` -> :class:`PushOutcome`).
- :mod:`~cc_agents.controllers.limits`: what the robot can lift and push, by mass searches
  (:func:`measure_limits` -> :class:`Limits`; ``experiments/robot_limits.py`` renders the report).
- :mod:`~cc_agents.controllers.stacking`: :class:`TowerRig`, the reference controller of
  ``CausalStackingTower-v0``, and :func:`choose_block`, the picks of the block to lift.

Example::

    from cc_agents.controllers import Rig

    rig = Rig("cube", 0.065, 0.5)
    print(rig.lift(0.1).lifted, rig.push(0.1).distance)
    rig.close()
"""

from cc_agents.controllers.forces import (
    TORQUE_BUDGET,
    allocate,
    cone_range,
    fit_torque,
    largest_share,
    squeeze_window,
    torque_range,
)
from cc_agents.controllers.limits import (
    Limits,
    default_scene,
    finger_dynamics,
    heaviest,
    measure_limits,
    soft_contact_probe,
    succeeded,
)
from cc_agents.controllers.rig import (
    FingerState,
    LiftOutcome,
    PushOutcome,
    Rig,
    ensure_fingertip_friction,
    smoothstep,
)
from cc_agents.controllers.stacking import PICKS, TowerRig, choose_block, root_side

__all__ = [
    "PICKS",
    "TORQUE_BUDGET",
    "FingerState",
    "LiftOutcome",
    "Limits",
    "PushOutcome",
    "Rig",
    "TowerRig",
    "allocate",
    "choose_block",
    "cone_range",
    "default_scene",
    "ensure_fingertip_friction",
    "finger_dynamics",
    "fit_torque",
    "heaviest",
    "largest_share",
    "measure_limits",
    "root_side",
    "smoothstep",
    "soft_contact_probe",
    "squeeze_window",
    "succeeded",
    "torque_range",
]
