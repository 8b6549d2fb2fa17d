"""What the TriFinger can lift and push: mass searches with the scripted probes of :class:`Rig`.

For every block shape, size and fingertip friction, :func:`measure_limits` finds, by a
coarse-then-fine mass search (:func:`heaviest`), the heaviest block that :meth:`Rig.lift` lifts and
that :meth:`Rig.push` pushes, and runs the reference masses too. :func:`soft_contact_probe` and
:func:`default_scene` measure the scene settings the report states. ``experiments/robot_limits.py``
renders all of it as ``docs/robot_limits.md``. Everything here is deterministic.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TypeVar

import gymnasium as gym
import numpy as np
import pybullet as pb

from cc_agents.controllers.forces import fit_torque
from cc_agents.controllers.rig import ENV_ID, TIP_RADIUS, LiftOutcome, PushOutcome, Rig, trifinger_base
from cc_envs.manipulation.pybullet_scene import PybulletScene
from cc_envs.manipulation.scene import DEFAULT_SIMULATOR

Outcome = LiftOutcome | PushOutcome
PROBES = ("lift", "push")
"""The probes, by name: :meth:`Rig.lift` and :meth:`Rig.push`."""
LADDER = (0.01, 0.02, 0.05, 0.1, 0.2, 0.3, 0.5, 0.75, 1.0, 1.5, 2.0)
"""Coarse masses (kg) of the search; the block factor space allows 0.01-2.0 kg."""
FINE_STEPS = 3
"""Geometric bisection steps between the last coarse success and the first coarse failure."""
REFERENCE_MASSES = (0.1, 0.5, 0.7, 0.75)
"""Masses (kg) every configuration is tried at, whatever the search ran."""

TrialLog = Callable[[str, str, float, float, float, Outcome], None]
"""``log(probe, shape, size, friction, mass, outcome)``, called after every trial."""

_O = TypeVar("_O")
"""The outcome type of a trial (:func:`heaviest`)."""


def succeeded(outcome: object) -> bool:
    """Whether a trial's outcome is a success: its ``lifted`` or else its ``pushed`` attribute."""
    return bool(getattr(outcome, "lifted", getattr(outcome, "pushed", False)))


def heaviest(
    trial: Callable[[float], _O],
    ladder: Sequence[float] = LADDER,
    fine: int = FINE_STEPS,
    log: Callable[[float, _O], None] | None = None,
) -> tuple[float | None, dict[float, _O]]:
    """Heaviest mass for which ``trial(mass)`` :func:`succeeded`, assuming success is monotone.

    Binary search over the coarse ``ladder``, then ``fine`` geometric bisection steps between the
    last success and the first failure (masses rounded to 1 g).

    Parameters
    ----------
    trial
        ``trial(mass) -> outcome`` (a :class:`LiftOutcome`, a :class:`PushOutcome`, or anything
        with a ``lifted`` or ``pushed`` attribute).
    ladder
        Coarse masses (kg), increasing.
    fine
        Bisection steps after the coarse search.
    log
        ``log(mass, outcome)``, called after every trial.

    Returns
    -------
    tuple
        ``(mass or None, {mass: outcome})``: the heaviest success of the search (None if the
        lightest mass failed) and every trial run, by mass.
    """
    results: dict[float, _O] = {}

    def run(m: float) -> bool:
        m = round(float(m), 4)
        if m not in results:
            results[m] = trial(m)
            if log:
                log(m, results[m])
        return succeeded(results[m])

    lo, hi = -1, len(ladder)
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if run(ladder[mid]):
            lo = mid
        else:
            hi = mid
    if lo < 0:
        return None, results
    best = ladder[lo]
    if hi < len(ladder):
        a, b = ladder[lo], ladder[hi]
        for _ in range(fine):
            m = round(float(np.sqrt(a * b)), 3)
            if m <= a or m >= b:
                break
            if run(m):
                a = best = m
            else:
                b = m
    return best, results


@dataclass
class Limits:
    """The limits :func:`measure_limits` found, keyed by probe, shape, size and fingertip friction.

    Attributes
    ----------
    shapes, sizes, frictions
        The configurations measured, in the order measured.
    heaviest
        ``(probe, shape, size, friction)`` -> the heaviest mass (kg) that succeeded of all masses
        tried (search and references), or None if every one failed.
    reference
        ``(probe, shape, size, friction, mass)`` -> the outcome at each of the reference masses.
    irregular
        The ``(probe, shape, size, friction)`` where success was not monotone: a mass lighter than
        the limit failed.
    patched
        Whether some probe had to set the fingertip friction itself.
    trials
        Trials run in all.
    """

    shapes: tuple[str, ...]
    sizes: tuple[float, ...]
    frictions: tuple[float, ...]
    heaviest: dict[tuple[str, str, float, float], float | None]
    reference: dict[tuple[str, str, float, float, float], Outcome]
    irregular: set[tuple[str, str, float, float]]
    patched: bool
    trials: int

    def best(
        self, probe: str, friction: float, shape: str | None = None
    ) -> tuple[float | None, list[tuple[str, float]]]:
        """The heaviest limit of ``probe`` at ``friction`` over all blocks (or those of ``shape``).

        Returns
        -------
        tuple
            ``(mass, [(shape, size), ...])``: the mass and every block that reached it (in the order
            measured), or ``(None, [])`` where nothing succeeded.
        """
        found = [
            (m, s, z)
            for s in self.shapes
            for z in self.sizes
            if (m := self.heaviest[(probe, s, z, friction)]) is not None and (shape is None or s == shape)
        ]
        if not found:
            return None, []
        top = max(m for m, _, _ in found)
        return top, [(s, z) for m, s, z in found if m == top]


def measure_limits(
    shapes: Sequence[str],
    sizes: Sequence[float],
    frictions: Sequence[float],
    *,
    ladder: Sequence[float] = LADDER,
    fine: int = FINE_STEPS,
    reference_masses: Sequence[float] = REFERENCE_MASSES,
    log: TrialLog | None = None,
    simulator: str = DEFAULT_SIMULATOR,
) -> Limits:
    """Search the heaviest block lifted and pushed for every shape x size x fingertip friction.

    Per configuration one :class:`Rig`; per probe (:data:`PROBES`) the search of :func:`heaviest`
    with ``fine`` bisection steps, then the ``reference_masses`` the search did not try. The limit
    is the heaviest success of all masses tried; a lighter mass that failed marks the configuration
    as irregular.

    Parameters
    ----------
    shapes, sizes, frictions
        The blocks (``"cube"``, ``"sphere"``; edge or diameter in m) and fingertip frictions.
    ladder, fine
        The coarse masses (kg, increasing) and the bisection steps of each search.
    reference_masses
        Masses (kg) every configuration is tried at.
    log
        ``log(probe, shape, size, friction, mass, outcome)`` after every trial, in the order run.
    simulator
        The scene's simulator (``"pybullet"``, ``"mujoco"``): the same probes on either.

    Returns
    -------
    Limits
    """
    heaviest_mass: dict[tuple[str, str, float, float], float | None] = {}
    reference: dict[tuple[str, str, float, float, float], Outcome] = {}
    irregular: set[tuple[str, str, float, float]] = set()
    patched = False
    trials = 0
    for shape in shapes:
        for size in sizes:
            for f in frictions:
                rig = Rig(shape, size, f, simulator=simulator)
                try:
                    probes: tuple[Callable[[float], Outcome], ...] = (rig.lift, rig.push)
                    for probe, trial in zip(PROBES, probes):

                        def note(
                            m: float,
                            outcome: Outcome,
                            key: tuple[str, str, float, float] = (probe, shape, size, f),
                        ) -> None:
                            nonlocal trials
                            trials += 1
                            if log is not None:
                                log(*key, m, outcome)

                        _, results = heaviest(trial, ladder, fine, log=note)
                        for m in reference_masses:
                            if m not in results:
                                results[m] = trial(m)
                                note(m, results[m])
                            reference[(probe, shape, size, f, m)] = results[m]
                        ok = [m for m, o in results.items() if succeeded(o)]
                        best = max(ok) if ok else None
                        heaviest_mass[(probe, shape, size, f)] = best
                        if best is not None and any(
                            m < best and not succeeded(o) for m, o in results.items()
                        ):
                            irregular.add((probe, shape, size, f))
                    patched |= rig.patched
                finally:
                    rig.close()
    return Limits(
        tuple(shapes), tuple(sizes), tuple(frictions), heaviest_mass, reference, irregular, patched, trials
    )


# -- scene settings -----------------------------------------------------------------------------
def pybullet_scene(env: gym.Env, user: str) -> PybulletScene:
    """The env's pybullet scene, for the diagnostics of pybullet's own contact settings."""
    scene = trifinger_base(env).scene
    if not isinstance(scene, PybulletScene):
        raise ValueError(f"{user} inspects pybullet's contact settings; this env runs on {scene.simulator!r}")
    return scene


def finger_dynamics(env: gym.Env) -> dict[str, tuple[float, float, float]]:
    """Lateral friction, contact stiffness and contact damping of every finger link with a collision
    shape, as the simulator has them (by joint name; -1 stiffness and damping: rigid contact)."""
    scene = pybullet_scene(env, "finger_dynamics")
    robot, client = scene.robot, scene.client
    out: dict[str, tuple[float, float, float]] = {}
    for link in range(pb.getNumJoints(robot.body, physicsClientId=client)):
        if pb.getCollisionShapeData(robot.body, link, physicsClientId=client):
            info = pb.getDynamicsInfo(robot.body, link, physicsClientId=client)
            name = pb.getJointInfo(robot.body, link, physicsClientId=client)[12].decode()
            out[name] = (info[1], info[9], info[8])  # friction, stiffness, damping
    return out


def default_scene() -> tuple[float, dict[str, tuple[float, float, float]]]:
    """The default ``CausalShapeSizeMass-v0`` after a reset: its fingertip friction and its
    :func:`finger_dynamics`."""
    env = gym.make(ENV_ID)
    try:
        env.reset()
        return trifinger_base(env).fingertip_friction, finger_dynamics(env)
    finally:
        env.close()


def soft_contact_probe() -> dict[str, tuple[float, float]]:
    """What a fingertip pressing 1.5 N down on a block's top face transmits, rigid vs soft contacts.

    A 6.5 cm cube of 0.1 kg at fingertip friction 0.5; finger 0 presses on the top face for 1 s.

    Returns
    -------
    dict
        ``"env"`` (the env as built) and ``"soft"`` (CausalWorld's finger contact parameters,
        ``contactStiffness=0.1`` and ``contactDamping=0.05``, set on the lower finger links) ->
        ``(normal force on the block in N, depth of the tip below the top face in m)``.
    """
    out = {}
    for case in ("env", "soft"):
        rig = Rig("cube", 0.065, 0.5)
        try:
            rig.reset(0.1)
            scene = pybullet_scene(rig.env, "soft_contact_probe")
            if case == "soft":
                for link in scene.robot.lower_links:
                    pb.changeDynamics(
                        scene.robot.body,
                        link,
                        contactStiffness=0.1,
                        contactDamping=0.05,
                        physicsClientId=scene.client,
                    )
            top = rig.size
            above = rig.tips0.copy()
            above[0] = [0.0, 0.0, top + TIP_RADIUS + 0.01]
            rig.move(above, 120)
            for _ in range(250):
                _, _, tips, vel, jacs, g = rig.state()
                tau = np.empty(9)
                for i in range(3):
                    f = 150.0 * (above[i] - tips[i]) - 4.0 * vel[i]
                    if i == 0:
                        f = np.array([f[0], f[1], -1.5])
                    tau[3 * i : 3 * i + 3] = fit_torque(g[3 * i : 3 * i + 3], jacs[i], f)
                rig.apply(tau)
            block = scene.blocks[rig.block]
            contacts = pb.getContactPoints(scene.robot.body, block, physicsClientId=scene.client)
            normal = sum(cp[9] for cp in contacts)
            depth = top - (rig.state().tips[0, 2] - TIP_RADIUS)
            out[case] = (float(normal), float(depth))
        finally:
            rig.close()
    return out
