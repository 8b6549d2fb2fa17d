"""Every benchmark's ``--quick`` mode runs and reports finite, positive figures.

Nothing else runs ``benchmarks/``, so without these tests a benchmark breaks unseen (a private
attribute renamed, a call that moved). Each test runs one script as a user would, in a subprocess
with ``--quick --out``, then checks its JSON (the top-level keys, and every ratio, speed-up or rate a
finite float > 0) and the summary lines of its stdout. Quick figures mean nothing; only their
presence and sanity are checked.
"""

from __future__ import annotations

import json
import math
import re
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

# Runs every benchmark's quick mode in a sub-process: slow.
pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parents[1]
# A quick mode runs in seconds to tens of seconds; this only stops a hung one (a worker that never
# answers) from hanging the suite.
TIMEOUT_S = 300
NUM = r"-?\d[\d,]*(?:\.\d+)?"  # a printed number: "nan" or "inf" do not match


@dataclass(frozen=True)
class Expected:
    """What one benchmark's quick run must produce.

    ``positive`` and ``finite`` are paths into the JSON: dot-separated keys, ``*`` for every item
    of a list or every value of a dict. Each path must reach at least one value.
    """

    keys: frozenset[str]
    """The top-level keys of the JSON, exactly."""
    positive: tuple[str, ...]
    """Ratios, speed-ups, rates and times: finite floats > 0."""
    finite: tuple[str, ...] = ()
    """Figures that may have any sign (overhead fractions, scores): finite floats."""
    counts: tuple[str, ...] = ()
    """Counts that must be positive ints."""
    printed: tuple[str, ...] = ()
    """Regular expressions (multiline) that the stdout must match: the ratio and summary lines."""
    slow: bool = False
    """Whether the quick mode takes over ~20 s on a busy 2-core machine (tslearn's numba compilation,
    which tslearn does not cache; a local Ray runtime and Dask cluster; torch and SB3 start-up)."""


BENCHMARKS: dict[str, Expected] = {
    "bench_block_env": Expected(
        keys=frozenset(
            {
                "env_id",
                "repeats",
                "episodes",
                "steps_per_repeat",
                "seconds_per_step",
                "median_steps_per_second",
                "python_overhead_vs",
                "python_overhead_spread_vs",
                "quick",
            }
        ),
        positive=(
            *(f"seconds_per_step.{loop}.*" for loop in ("physics", "raw_pd", "env", "gym_make")),
            *(f"median_steps_per_second.{loop}" for loop in ("physics", "raw_pd", "env", "gym_make")),
        ),
        # 1 - t_baseline / t_env: below 0 when a noisy core makes the baseline the slower one.
        finite=(
            "python_overhead_vs.physics",
            "python_overhead_vs.raw_pd",
            "python_overhead_spread_vs.physics.*",
            "python_overhead_spread_vs.raw_pd.*",
        ),
        counts=("repeats", "episodes", "steps_per_repeat"),
        printed=(
            rf"^env\.unwrapped\.step +{NUM} +{NUM}$",
            rf"^env Python overhead vs physics *: +{NUM} % of the step \(spread {NUM}-{NUM} %\)$",
            rf"^env Python overhead vs raw_pd *: +{NUM} % of the step \(spread {NUM}-{NUM} %\)$",
        ),
    ),
    "bench_cluster": Expected(
        keys=frozenset(
            {
                "steps",
                "workers",
                "engines",
                "serial_s",
                "bytes_out",
                "bytes_back",
                "bytes_back_whole_observations",
                "quick",
            }
        ),
        positive=(
            *(
                f"engines.{engine}.{field}"
                for engine in ("process pool", "ray", "dask", "process pool, whole observations")
                for field in ("ratio", "steps_per_s", "seconds.*")
            ),
            "serial_s",
        ),
        counts=("steps", "workers", "bytes_out", "bytes_back", "bytes_back_whole_observations"),
        printed=(
            *(rf"^{engine} +{NUM} +{NUM}-{NUM} +{NUM}$" for engine in ("process pool", "ray", "dask")),
            rf"^serial part \(curiosity scores in the driver\): {NUM} s of {NUM} s \({NUM}%\)$",
            rf"^ +64 workers: iteration about {NUM} s \({NUM}x this machine's\)$",
        ),
        slow=True,
    ),
    "bench_curiosity_score": Expected(
        keys=frozenset({"env_id", "shape", "rows", "quick"}),
        positive=("rows.*.ratio", "rows.*.ours_s", "rows.*.paper_code_s"),
        finite=("rows.*.block_moved_m", "rows.*.our_score", "rows.*.paper_code_score"),
        counts=("shape.*",),
        printed=(rf"median ratio {NUM}x \(spread {NUM}-{NUM}x\) over \d+ plans",),
        slow=True,
    ),
    "bench_discovery_level": Expected(
        keys=frozenset({"env_id", "seed", "total_s", "seconds", "calls", "plans", "quick"}),
        # Every stage must be timed: a pipeline call that stops going through the wrapped function
        # shows up here as a stage of 0 s and 0 calls.
        positive=(
            "total_s",
            *(f"seconds.{stage}" for stage in ("simulation", "distances", "clustering", "scoring")),
        ),
        finite=("seconds.planner and overhead",),
        counts=(
            "plans",
            *(f"calls.{stage}" for stage in ("simulation", "distances", "clustering", "scoring")),
        ),
        printed=(rf"^simulation +{NUM} +{NUM}%$", rf"^scoring per plan: {NUM} ms; score "),
    ),
    "bench_mujoco_population": Expected(
        keys=frozenset(
            {
                "env_id",
                "threads",
                "physics_steps",
                "samples_physics_steps_per_s",
                "batched_vs_plain",
                "batched_vs_raw_times_threads",
                "quick",
            }
        ),
        positive=(
            *(f"samples_physics_steps_per_s.{loop}.*" for loop in ("plain", "batched", "raw")),
            "batched_vs_plain.*",
            "batched_vs_raw_times_threads.*",
        ),
        counts=("threads", "physics_steps"),
        printed=(
            rf"^batched / plain loop: {NUM}x \(spread {NUM}-{NUM}\)$",
            rf"^batched / \(raw x threads\): {NUM} \(spread {NUM}-{NUM}\)$",
        ),
    ),
    "bench_population": Expected(
        keys=frozenset({"env_id", "workers", "steps", "samples", "speedup", "per_worker_vs_raw", "quick"}),
        positive=(
            *(f"samples.{loop}.*" for loop in ("plain", "population", "raw")),
            "speedup.*",
            "per_worker_vs_raw.*",
        ),
        counts=("workers", "steps"),
        printed=(
            rf"^population / plain loop: {NUM}x \(spread {NUM}-{NUM}\)$",
            rf"^per-worker rate / raw rate: {NUM} \(spread {NUM}-{NUM}\)$",
        ),
    ),
    "bench_rollout_engine": Expected(
        keys=frozenset({"env_id", "workers", "env_steps", "samples", "ratios", "quick"}),
        positive=tuple(
            f"{field}.{backend}.*"
            for field in ("samples", "ratios")
            for backend in ("default", "thread pool", "process pool")
        ),
        counts=("workers", "env_steps"),
        printed=tuple(
            rf"^{backend} +{NUM} +{NUM}-{NUM} +{NUM}$"
            for backend in ("default", "thread pool", "process pool")
        ),
    ),
    "bench_simulators": Expected(
        keys=frozenset({"repeats", "quick", "physics", "contacts", "iteration", "vector", "ppo"}),
        positive=(
            "physics.ratio",
            "contacts.us_per_step.*.median",
            *(
                f"physics.steps_per_s.{sim}.{f}"
                for sim in ("pybullet", "mujoco")
                for f in ("median", "spread.*")
            ),
            "iteration.ratio",
            "iteration.rollout_ratio",
            *(
                f"iteration.simulators.{sim}.{f}"
                for sim in ("pybullet", "mujoco")
                for f in ("rollout_s.median", "scoring_s.median", "total_s.median", "scoring_share")
            ),
            "vector.ratio",
            *(f"vector.steps_per_s.{sim}.median" for sim in ("pybullet", "mujoco")),
            "ppo.ratio",
            *(
                f"ppo.simulators.{sim}.{f}"
                for sim in ("pybullet", "mujoco")
                for f in ("steps_per_s.median", "update_share")
            ),
        ),
        counts=("repeats", "iteration.steps", "iteration.workers", "ppo.steps"),
        printed=(
            rf"^  mujoco / pybullet: {NUM}x$",
            rf"^  pybullet / mujoco wall: {NUM}x \(rollouts alone {NUM}x\)$",
            rf"^  mujoco +batched +{NUM} +{NUM} +{NUM} +{NUM}%$",
            rf"^  every contact of the scene +{NUM} µs  \(100%\)$",
        ),
        slow=True,
    ),
    "bench_softdtw": Expected(
        keys=frozenset(
            {
                "gamma",
                "repeats",
                "seed",
                "first_call_s",
                "numba",
                "numba_threads",
                "threading_layer",
                "tslearn",
                "cpu_count",
                "machine",
                "rows",
                "quick",
            }
        ),
        positive=(
            "first_call_s",
            *(
                f"rows.*.{field}"
                for field in (
                    "dp_cells",
                    "tslearn_njobs_none_s",
                    "tslearn_njobs_2_s",
                    "ours_s",
                    "speedup_vs_njobs_none",
                    "speedup_vs_njobs_2",
                    "cells_per_s_tslearn_njobs_none",
                    "cells_per_s_tslearn_njobs_2",
                    "cells_per_s_ours",
                )
            ),
        ),
        finite=("rows.*.exp_domain_share", "rows.*.max_rel_diff_vs_tslearn"),
        counts=("repeats", "rows.*.shape.*"),
        printed=tuple(
            rf"^ +\d+x\d+x\d+ +{kind} +exp +\d+% +{NUM} +{NUM} +{NUM} +{NUM} +{NUM} +{NUM} +{NUM} +{NUM}"
            for kind in ("walk", "block")
        ),
    ),
    "bench_transfer": Expected(
        keys=frozenset({"plain", "ours", "ratio", "pairs", "code_s", "steps", "quick"}),
        positive=("plain", "ours", "ratio", "pairs.*.*", "code_s"),
        counts=("steps",),
        printed=(
            rf"^run 0: plain SB3 {NUM} steps/s, ours {NUM} steps/s, ratio {NUM}$",
            rf"^speed-up \(median of paired ratios\): {NUM}x$",
            rf"^coding one env \(CausalCode\.code_of, new factors\): {NUM} ms$",
        ),
        slow=True,
    ),
}


def _values(data: Any, path: str) -> list[Any]:
    """The values at ``path`` (dot-separated keys, ``*`` for every item); a missing key fails."""
    found = [data]
    for key in path.split("."):
        step = []
        for node in found:
            if key == "*":
                assert isinstance(node, (list, dict)), f"{path}: {key!r} needs a list or dict, got {node!r}"
                step.extend(node.values() if isinstance(node, dict) else node)
            else:
                assert isinstance(node, dict) and key in node, f"{path}: no key {key!r} in {node!r}"
                step.append(node[key])
        found = step
    assert found, f"{path}: reaches no value"
    return found


def _is_float(value: Any) -> bool:
    return isinstance(value, float) and math.isfinite(value)


def _run(name: str, out: Path) -> str:
    """Run the benchmark's quick mode; returns its stdout."""
    command = [sys.executable, str(REPO / "benchmarks" / f"{name}.py"), "--quick", "--out", str(out)]
    result = subprocess.run(command, cwd=REPO, capture_output=True, text=True, timeout=TIMEOUT_S)
    assert result.returncode == 0, (
        f"{name} --quick exited {result.returncode}\n--- stdout\n{result.stdout}\n--- stderr\n{result.stderr}"
    )
    return result.stdout


def _check_json(data: dict[str, Any], expected: Expected) -> None:
    missing, extra = expected.keys - set(data), set(data) - expected.keys
    assert not missing and not extra, f"top-level keys: missing {sorted(missing)}, extra {sorted(extra)}"
    assert data["quick"] is True
    for path in expected.positive:
        for value in _values(data, path):
            assert _is_float(value) and value > 0, f"{path}: {value!r} is not a finite float > 0"
    for path in expected.finite:
        for value in _values(data, path):
            assert _is_float(value), f"{path}: {value!r} is not a finite float"
    for path in expected.counts:
        for value in _values(data, path):
            assert type(value) is int and value > 0, f"{path}: {value!r} is not an int > 0"


def _check_stdout(stdout: str, expected: Expected) -> None:
    for pattern in expected.printed:
        assert re.search(pattern, stdout, re.MULTILINE), f"no stdout line matches {pattern!r}:\n{stdout}"
    assert not re.search(r"\b(nan|inf)\b", stdout, re.IGNORECASE), f"stdout holds a NaN or inf:\n{stdout}"


@pytest.mark.parametrize(
    "name",
    [pytest.param(name, marks=[pytest.mark.slow] if e.slow else []) for name, e in BENCHMARKS.items()],
)
def test_quick_mode_reports_finite_positive_figures(name: str, tmp_path: Path) -> None:
    expected = BENCHMARKS[name]
    out = tmp_path / "x.json"
    stdout = _run(name, out)
    _check_json(json.loads(out.read_text()), expected)
    _check_stdout(stdout, expected)


def test_every_benchmark_is_covered() -> None:
    # A new benchmark without an entry here would rot unseen again.
    scripts = {path.stem for path in (REPO / "benchmarks").glob("bench_*.py")}
    assert scripts == set(BENCHMARKS)
