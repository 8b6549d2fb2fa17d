"""Why the scripted lift holds less on MuJoCo: the lifts that pybullet makes and MuJoCo misses,
rerun on MuJoCo with contact settings that would stop friction from creeping.

MuJoCo's contacts are soft: a friction constraint is a stiff spring-damper, so a fingertip under a
steady tangential load can slip slowly where a rigid contact holds. If that were why MuJoCo lifts
lighter blocks than pybullet (``docs/robot_limits.md``), the noslip solver (``noslip_iterations``)
or a harder friction impedance (``impratio``) would bring the missed lifts back. The cases are
configurations (shape, size, fingertip friction, mass) that ``experiments/robot_limits.py`` found
lifted on pybullet and not on MuJoCo: slipping while lifting and dropping during the hold.

Run::

    python experiments/mujoco_lift_settings.py

Deterministic; about a minute on one core.
"""

from __future__ import annotations

import argparse

from cc_agents.controllers.rig import Rig, trifinger_base

CASES = (
    ("cube", 0.065, 1.0, 0.245),
    ("cube", 0.08, 0.5, 0.119),
    ("cube", 0.05, 1.0, 0.245),
    ("sphere", 0.05, 0.5, 0.387),
    ("sphere", 0.08, 1.0, 0.5),
    ("sphere", 0.065, 0.1, 0.05),
)
"""(shape, size m, fingertip friction, mass kg): lifted on pybullet, missed on MuJoCo before the
block masses' contact constants were recomputed (``mj_setConst``); the second and the last lift now."""
SETTINGS = {
    "as built": {},
    "noslip_iterations 10": {"noslip_iterations": 10},
    "impratio 100": {"impratio": 100.0},
}


def lift(shape: str, size: float, friction: float, mass: float, simulator: str, options: dict) -> str:
    """One scripted lift, with the MuJoCo ``options`` set on the model: its outcome as a cell."""
    rig = Rig(shape, size, friction, simulator=simulator)
    try:
        if options:
            opt = trifinger_base(rig.env).scene.model.opt
            for key, value in options.items():
                setattr(opt, key, value)
        outcome = rig.lift(mass)
    finally:
        rig.close()
    verdict = "lifted" if outcome.lifted else "missed"
    return f"{verdict} ({100 * outcome.highest:.1f} / {100 * outcome.after_hold:.1f} cm)"


def main(argv: list[str] | None = None) -> int:
    argparse.ArgumentParser(description=__doc__.split("\n\n")[0]).parse_args(argv)
    print("| MuJoCo option | " + " | ".join(f"{s} {z:g} m, f {f:g}, {m:g} kg" for s, z, f, m in CASES) + " |")
    print("|---" * (len(CASES) + 1) + "|")
    for name, options in SETTINGS.items():
        cells = []
        for case in CASES:
            cell = lift(*case, "mujoco", options)
            if not options:  # as built: pybullet's outcome beside it
                cell = f"pybullet: {lift(*case, 'pybullet', {})}; {cell}"
            cells.append(cell)
        print(f"| {name} | " + " | ".join(cells) + " |", flush=True)
    print("\ncells: outcome (highest / after the 1 s hold: block bottom above the table)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
