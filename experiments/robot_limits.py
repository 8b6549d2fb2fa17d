"""What the TriFinger can lift and push, measured with scripted probes (issue 12, item 3).

For every block shape, size and fingertip friction the script finds, by a coarse-then-fine mass
search, the heaviest block that a scripted controller

* lifts: block bottom >= 5 cm above the table at the start and at the end of a 1 s hold, the
  squeezing fingertips still on it (a two-finger pinch with a guard finger on cubes, three
  fingers on spheres);
* pushes: block centre moved >= 10 cm horizontally by a straight push of the fingertips;

and records, for reference masses, the highest lift and the farthest push reached. It writes a
markdown report (``docs/robot_limits.md`` by default) that explains the probes and draws the
conclusions from the tables.

Controller (both probes): joint-torque actions computed every physics step (250 Hz), a Cartesian
force ``F`` per fingertip applied as ``tau = g(q) + J^T F`` (``g`` balances the finger's own
weight exactly), with the env's safety damping pre-compensated; the 0.36 N m limit stays. Lifting,
the squeezing fingers share the force that carries the block along its reference, track their
raised grasp points and squeeze with one common force inside every finger's feasible window
(friction cone and torque box). Pushing, each tip tracks a line and pushes along it with all the
torque the tracking leaves.

The controller (:class:`cc_agents.controllers.Rig`) and the mass searches
(:func:`cc_agents.controllers.measure_limits`) are library code; this script runs them and renders
the report, its conclusions included.

Run::

    python experiments/robot_limits.py [--quick] [--out docs/robot_limits.md]

One core, no randomness: the same command gives the same file.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from pathlib import Path

from cc_agents.controllers.limits import (
    FINE_STEPS,
    LADDER,
    REFERENCE_MASSES,
    Limits,
    default_scene,
    measure_limits,
    soft_contact_probe,
    succeeded,
)
from cc_agents.controllers.rig import LiftOutcome, PushOutcome
from cc_agents.io import write_atomic
from cc_envs.manipulation.scene import simulators

FRICTIONS = (0.1, 0.5, 1.0)
SIZES = (0.01, 0.03, 0.05, 0.065, 0.08, 0.10)
SHAPES = ("cube", "sphere")
QUICK = {"sizes": (0.065,), "shapes": ("cube", "sphere"), "frictions": (0.1, 1.0), "fine": 1}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="one size, two frictions, one fine step")
    parser.add_argument("--out", default="docs/robot_limits.md", help="markdown file to write")
    parser.add_argument(
        "--simulators",
        nargs="+",
        choices=simulators(),
        default=list(simulators()),
        help="the scenes to probe; the first is the report's main column (default: both)",
    )
    args = parser.parse_args(argv)
    sizes = QUICK["sizes"] if args.quick else SIZES
    shapes = QUICK["shapes"] if args.quick else SHAPES
    frictions = QUICK["frictions"] if args.quick else FRICTIONS
    fine = QUICK["fine"] if args.quick else FINE_STEPS
    t_start = time.perf_counter()

    chosen = list(dict.fromkeys(args.simulators))  # in the order given, each once

    def log(
        kind: str, shape: str, size: float, f: float, m: float, outcome: LiftOutcome | PushOutcome
    ) -> None:
        detail = (
            f"highest {100 * outcome.highest:.1f} cm, after hold {100 * outcome.after_hold:.1f} cm"
            if kind == "lift"
            else f"moved {100 * outcome.distance:.1f} cm"
        )
        print(
            f"[{time.perf_counter() - t_start:7.1f} s] {simulator} {kind} {shape} {size:g} m, "
            f"fingertip friction {f:g}: {m:g} kg {'OK  ' if succeeded(outcome) else 'fail'} ({detail})",
            flush=True,
        )

    runs: dict[str, Limits] = {}
    for simulator in chosen:
        runs[simulator] = measure_limits(shapes, sizes, frictions, fine=fine, log=log, simulator=simulator)
    measured = runs[chosen[0]]
    soft = soft_contact_probe()
    default_friction, scene = default_scene()
    wall = time.perf_counter() - t_start
    command = "python experiments/robot_limits.py" + (" --quick" if args.quick else "")
    if chosen != list(simulators()):
        command += " --simulators " + " ".join(chosen)
    if args.out != "docs/robot_limits.md":
        command += f" --out {args.out}"
    text = render(
        measured=measured,
        others={k: v for k, v in runs.items() if k != chosen[0]},
        main_simulator=chosen[0],
        scene=scene,
        soft=soft,
        default_friction=default_friction,
        wall=wall,
        command=command,
    )
    write_atomic(Path(args.out), text)
    trials = sum(r.trials for r in runs.values())
    print(f"wrote {args.out} ({trials} trials, {wall:.0f} s)")
    return 0


# -- the report ---------------------------------------------------------------------------------
def _cm(x: float) -> str:
    return f"{100 * x:.1f}"


def _fmt_mass(m: float | None) -> str:
    return "none" if m is None else f"{m:g}"


def _table(rows: list[list[str]], head: list[str]) -> list[str]:
    return ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)] + [
        "| " + " | ".join(r) + " |" for r in rows
    ]


def _where(configs: list[tuple[str, float]]) -> str:
    return ", ".join(f"{s} {z:g} m" for s, z in configs)


def render(
    *,
    measured: Limits,
    others: dict[str, Limits] | None = None,
    main_simulator: str = "pybullet",
    scene: dict[str, tuple[float, float, float]],
    soft: dict[str, tuple[float, float]],
    default_friction: float,
    wall: float,
    command: str,
) -> str:
    """The whole report: explanation, settings, tables and the conclusions drawn from them.

    ``measured``: :func:`~cc_agents.controllers.measure_limits`; ``scene``, ``default_friction``:
    :func:`~cc_agents.controllers.default_scene`; ``soft``:
    :func:`~cc_agents.controllers.soft_contact_probe`; ``wall``: seconds it all took; ``command``:
    the command line that generated the report. ``others``: the same probes on other simulators
    (name -> limits), shown beside ``measured`` (on ``main_simulator``) in every results cell.
    """
    others = others or {}
    sims = [main_simulator, *others]
    runs = {main_simulator: measured, **others}

    def cells(value: Callable[[Limits], str]) -> str:
        return " / ".join(value(runs[sim]) for sim in sims)

    limits, irregular, reference = measured.heaviest, measured.irregular, measured.reference
    shapes, sizes, frictions = measured.shapes, measured.sizes, measured.frictions
    patched, trials = measured.patched, measured.trials
    fr = " / ".join(f"{f:g}" for f in frictions)
    out = [
        "# What the robot can do, measured",
        "",
        "Scripted probes of the TriFinger (Edu) in the block envs (`CausalShapeSizeMass-v0`): for each block",
        f"shape, size and fingertip friction ({fr}), the heaviest block the robot lifts and the heaviest",
        "it pushes, and for reference masses how high it lifts and how far it pushes. Generated by",
        f"`{command}` ({trials + sum(o.trials for o in others.values())} trials, {wall / 60:.1f} min of"
        " wall time in one process; deterministic)."
        + (f" Every results cell gives {' / '.join(sims)}: the same probes on each scene." if others else ""),
        "",
        "## Scene and settings",
        "",
        "- Physics at 250 Hz; joint torques limited to 0.36 N m, with the env's safety damping",
        "  (`SAFETY_KD` x joint velocity subtracted after a first clip, then clipped again). The probes",
        "  act in `joint_torques` mode (the same limits as CausalWorld's PD loop in `joint_positions`",
        "  mode, which cannot exceed them either).",
        "- Table friction 0.5, block friction 1; Bullet multiplies the coefficients of the two bodies,",
        "  so the block slides on the table at 0.5 and a fingertip grips the block at the fingertip",
        f"  friction itself. The env's default fingertip friction is {default_friction:g}.",
        "- Finger contacts as the simulator has them in the default env (read back with",
        "  `getDynamicsInfo`); the lower links carry the fingertip friction, which every probe checked:",
        "",
    ]
    rows = [
        [name, f"{v[0]:g}", f"{v[1]:g}", f"{v[2]:g}"]
        for name, v in sorted(scene.items())
        if name.endswith("_0")
    ]
    out += _table(
        rows,
        ["link (finger 0; 120 and 240 alike)", "lateral friction", "contact stiffness", "contact damping"],
    )
    out += [
        "",
        "  Stiffness and damping -1 mean Bullet's rigid contact. CausalWorld's soft finger contacts",
        "  (stiffness 0.1, damping 0.05, friction 0.1) never reached the fingers: in pybullet a",
        "  changeDynamics call on a link that also passes `maxJointVelocity` or the linear/angular",
        "  damping lands on the base link instead (the holder has them). Measured here, set on the",
        "  lower links they would make the fingers nearly pass through blocks: a tip pressing 1.5 N on",
        f"  a 6.5 cm block's top transmits {soft['soft'][0]:.3f} N and sinks {_cm(soft['soft'][1])} cm"
        f" into it (rigid, as built: {soft['env'][0]:.2f} N, {_cm(soft['env'][1])} cm).",
    ]
    if patched:
        out += [
            "- The env did not give the lower finger links the requested fingertip friction; the probes set",
            "  it themselves (`lateralFriction` only).",
        ]
    out += [
        "",
        "## Probes",
        "",
        "Controller (both probes): every physics step, each fingertip gets a Cartesian force `F`, applied",
        "as `tau = g(q) + J^T F` (`g`: the finger's own gravity, exact), with the env's safety damping",
        "pre-compensated (the torque limit stays). Forces are fitted into the torque box per finger.",
        "",
        "- **Lift**: approach from above, descend beside the block, close gently. Cube: a pinch of the",
        "  two opposite x faces at mid-height (fingers 0 and 120), the third finger resting on the -y face",
        "  as a guard against rotation about the pinch axis. Sphere: three fingers on their own sides, as",
        "  low as the tips go but at most where `tan(elevation) <= mu / 2` below the equator (the",
        "  contact then carries part of the weight; lower, the squeeze squirts the ball up). The",
        "  squeezing fingers share the force that carries the block along its reference (weight plus a",
        "  15 rad/s critically damped tracking, times the mass), track their own raised grasp points,",
        "  and squeeze with one common force chosen inside every finger's feasible window (friction",
        "  cone and torque box; tracking is cut back before the squeeze is). Lift 6.5 cm in 1 s, wait",
        "  0.24 s, hold 1 s. **Lifted**: block bottom (lowest point) >= 5 cm at the start and at the end",
        "  of the hold, every squeezing tip still on the block.",
        "- **Push** along a cube face normal (+x, -x, +y, -y, tried in the order -x, +x, +y, -y until",
        "  one succeeds; each finger pushes hardest in its own directions): the two fingers whose bases",
        "  are nearest the rear side put their tips side by side behind the block; on cubes of 4 cm and",
        "  more the third finger is stacked above them (the stack centred on mid-height, where a finger",
        "  pushes harder than near the table; a push below the top cannot tip a cube over). Spheres",
        "  are pushed a quarter of the way below the centre; blocks narrower than two tips get one",
        "  finger. The tips follow a line at 8 cm/s for 14.5 cm; along the line each pushes with all",
        "  the torque that the tracking of the line leaves. **Pushed**: block centre moved >= 10 cm",
        "  horizontally (a try stops when the tips have stalled 0.3 s, 3 cm behind their target).",
        "- **Search**: binary search over the masses "
        + ", ".join(f"{m:g}" for m in LADDER)
        + " kg, then geometric",
        f"  bisection between the last success and the first failure ({FINE_STEPS} steps in the full run);",
        "  success is assumed to be monotone in mass, which the reference-mass columns let one check.",
        '  The limit given is the heaviest success of all masses tried; "none": every mass failed.',
        "",
        "## Results",
        "",
    ]
    head = ["shape", "size (m)"] + [f"fingertip friction {f:g}" for f in frictions]
    for kind, title in (
        ("lift", "Heaviest block lifted 5 cm and held 1 s (kg)"),
        ("push", "Heaviest block pushed 10 cm (kg)"),
    ):
        rows = [
            [shape, f"{size:g}"]
            + [
                cells(
                    lambda r, key=(kind, shape, size, f): _fmt_mass(r.heaviest[key])
                    + (" *" if key in r.irregular else "")
                )
                for f in frictions
            ]
            for shape in shapes
            for size in sizes
        ]
        out += [f"### {title}", ""] + _table(rows, head) + [""]
    if irregular or any(o.irregular for o in others.values()):
        out += [
            "\\* not monotone: a lighter mass failed (see the reference masses below). The number is",
            "the heaviest mass that succeeded of all masses tried.",
            "",
        ]
    for kind, title, attr in (
        ("lift", "Highest lift reached (block bottom above the table, cm; the target is 6.5)", "highest"),
        ("push", "Farthest push (block centre displacement, cm; the trial ends at 10.5)", "distance"),
    ):
        cols = [(f, m) for f in frictions for m in REFERENCE_MASSES]
        rows = [
            [shape, f"{size:g}"]
            + [
                cells(lambda r, key=(kind, shape, size, f, m), a=attr: _cm(getattr(r.reference[key], a)))
                for f, m in cols
            ]
            for shape in shapes
            for size in sizes
        ]
        out += (
            [f"### {title}", ""]
            + _table(rows, ["shape", "size (m)"] + [f"f {f:g}, {m:g} kg" for f, m in cols])
            + [""]
        )
    for sim, other in others.items():
        out += _comparison(measured, other, main_simulator, sim)
    out += [
        "## What limits the robot",
        "",
        "- A fingertip near the table pushes horizontally with only about 1.1-1.8 N (from the Jacobian",
        "  at the grasp and push poses: the upper joint's 0.36 N m acts over the 0.2-0.3 m between it",
        "  and the tip; higher tips push harder), but lifts with 4-7 N. Squeezing is horizontal, so a",
        "  grasp that holds by friction carries at most about (number of squeezing fingers) x",
        "  fingertip friction x 1.5 N: a two-finger cube pinch about 0.03 kg at 0.1, 0.15 kg at 0.5,",
        "  0.3 kg at 1 -- the measured cube limits sit at or below these.",
        "- Spheres are held a little below the equator, so the contact normal itself carries part of",
        "  the weight; that is why spheres lift several times heavier than cubes.",
        "- Pushing a cube needs 0.5 x m g (its friction on the table): 3.7 N for 0.75 kg, more than",
        "  two fingers give; the three-finger stack and the choice of direction make it possible on",
        "  larger cubes. Spheres roll (no rolling friction), except a small sphere at high fingertip",
        "  friction, which the tips jam.",
        "",
        "## Conclusions",
        "",
    ]
    for f in frictions:
        m, where = measured.best("lift", f)
        per_shape = []
        for shape in shapes:
            ms, w = measured.best("lift", f, shape)
            per_shape.append(f"{shape}s {_fmt_mass(ms)} kg" + (f" ({_where(w)})" if w else ""))
        if m is None:
            out.append(
                f"- **Lift, fingertip friction {f:g}**: nothing can be lifted (0.01 kg fails for every block)"
                "."
            )
        else:
            out.append(f"- **Lift, fingertip friction {f:g}**: up to {m:g} kg; " + "; ".join(per_shape) + ".")
    for m in (0.7, 0.75):
        if m not in REFERENCE_MASSES:
            continue
        parts = []
        for f in frictions:
            cubes = [z for z in sizes if "cube" in shapes and reference[("push", "cube", z, f, m)].pushed]
            parts.append(
                f"fingertip friction {f:g}: "
                + (", ".join(f"{z:g}" for z in cubes) + " m" if cubes else "none")
            )
        failed = [
            (z, f)
            for z in sizes
            for f in frictions
            if "sphere" in shapes and not reference[("push", "sphere", z, f, m)].pushed
        ]
        spheres = (
            "every sphere rolls 10 cm"
            if not failed
            else "spheres roll 10 cm except "
            + ", ".join(f"{z:g} m at fingertip friction {f:g}" for z, f in failed)
        )
        out.append(
            f"- **Push {m:g} kg**: cubes pushed 10 cm — " + "; ".join(parts) + f". {spheres.capitalize()}."
        )
    for f in frictions:
        heavy = [
            (limits[("push", "cube", z, f)], z)
            for z in sizes
            if "cube" in shapes
            and limits[("push", "cube", z, f)] is not None
            and limits[("push", "cube", z, f)] > 0.5
        ]
        if heavy:
            top = max(h for h, _ in heavy)
            out.append(
                f"- **Heaviest cube above 0.5 kg pushed, fingertip friction {f:g}**: {top:g} kg "
                f"({', '.join(f'{z:g} m' for h, z in heavy if h == top)})."
            )
        else:
            out.append(
                f"- **Heaviest cube above 0.5 kg pushed, fingertip friction {f:g}**: none (no cube above"
                " 0.5 kg)."
            )
    if 0.01 in sizes:
        bits = []
        for shape in shapes:
            lifts = ", ".join(_fmt_mass(limits[("lift", shape, 0.01, f)]) for f in frictions)
            pushes = ", ".join(_fmt_mass(limits[("push", shape, 0.01, f)]) for f in frictions)
            bits.append(f"{shape}: lift {lifts} kg, push {pushes} kg (fingertip friction {fr})")
        out.append(
            "- **0.01 m blocks** (lower than the tip, whose radius is 1.05 cm, reaches): "
            + "; ".join(bits)
            + "."
        )
    out += [
        "",
        "Spheres roll (the block has no rolling friction), so pushing a sphere says little about the",
        "robot's force; the cube pushes do.",
        "",
    ]
    return "\n".join(out)


def _comparison(main: Limits, other: Limits, main_name: str, other_name: str) -> list[str]:
    """Where ``other``'s limits fall short of, equal or exceed ``main``'s, configuration by configuration."""
    out = [
        f"### {other_name} against {main_name}",
        "",
        "Where they differ and what it is not (friction creep) is in `docs/environments.md`.",
        "",
    ]
    for kind, verb in (("lift", "lifts"), ("push", "pushes")):
        keys = [(kind, s, z, f) for s in main.shapes for z in main.sizes for f in main.frictions]

        def kg(m: float | None) -> float:
            return -1.0 if m is None else m

        less = [k for k in keys if kg(other.heaviest[k]) < kg(main.heaviest[k])]
        more = [k for k in keys if kg(other.heaviest[k]) > kg(main.heaviest[k])]
        same = len(keys) - len(less) - len(more)
        line = (
            f"- {other_name} {verb} as heavy a block as {main_name} in {same} of {len(keys)} configurations, "
            f"heavier in {len(more)}, lighter in {len(less)}"
        )
        if less:
            line += ": " + "; ".join(
                f"{s} {z:g} m at {f:g} "
                f"({_fmt_mass(other.heaviest[k])} against {_fmt_mass(main.heaviest[k])} kg)"
                for k in less
                for _, s, z, f in [k]
            )
        out.append(line + ".")
    return out + [""]


if __name__ == "__main__":
    sys.exit(main())
