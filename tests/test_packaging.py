"""The distribution as a user gets it: a wheel built from the source tree, installed without ``-e``.

A package left out of ``pyproject.toml`` passes every other test (they import from the source tree
through the editable install) and breaks only a user's ``pip install``; this test builds the wheel,
checks it holds every package of the source tree, and runs the CLI from the installed copy alone.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from cc_agents import ExperimentTree, discover
from cc_envs import make_population

REPO = Path(__file__).resolve().parents[1]
NOT_SOURCE = {"tests", "build", "dist", "runs", "docs", "experiments", "benchmarks", "examples", "shared"}
"""Top-level folders that are not part of the distribution (and may not hold packages of it)."""


def _skipped(name: str) -> bool:
    return name.startswith(".") or name.endswith(".egg-info") or name in ("__pycache__", "venv")


def source_packages() -> set[str]:
    """Every package directory of the source tree (a folder with an ``__init__.py``), as a wheel path."""
    packages = set()
    for root, dirs, files in os.walk(REPO):
        here = Path(root)
        dirs[:] = [d for d in dirs if not _skipped(d) and not (here == REPO and d in NOT_SOURCE)]
        if "__init__.py" in files and here != REPO:
            packages.add(here.relative_to(REPO).as_posix())
    return packages


def _copy_source(dest: Path) -> Path:
    """A copy of the source tree without build outputs, so that the build writes nothing into the repo."""
    ignore = shutil.ignore_patterns(
        ".*", "*.egg-info", "__pycache__", "build", "dist", "runs", "venv", "MUJOCO_LOG.TXT"
    )
    shutil.copytree(REPO, dest, ignore=ignore)
    return dest


@pytest.mark.slow
def test_wheel_installs_and_runs_discovery(tmp_path):
    # Build (offline: no index, no build isolation; setuptools comes from the environment).
    src = _copy_source(tmp_path / "src")
    wheels = tmp_path / "wheels"
    pip = [sys.executable, "-m", "pip", "--disable-pip-version-check", "--no-input", "-q"]
    subprocess.run(
        [*pip, "wheel", str(src), "--no-deps", "--no-build-isolation", "--no-index", "-w", str(wheels)],
        check=True,
        cwd=tmp_path,
        timeout=600,
    )
    (wheel,) = wheels.glob("causal_curiosity-*.whl")

    # Every package of the source tree, with its modules, and the registry module.
    names = set(zipfile.ZipFile(wheel).namelist())
    packages = source_packages()
    assert {"cc_envs", "cc_agents"} <= packages
    missing = sorted(p for p in packages if f"{p}/__init__.py" not in names)
    assert not missing, f"packages left out of the wheel: {missing}"
    # Every module below a top-level package, also in a folder that lacks its __init__.py.
    for top in {p.split("/")[0] for p in packages}:
        modules = {m.relative_to(REPO).as_posix() for m in (REPO / top).rglob("*.py")}
        modules = {m for m in modules if "__pycache__" not in m}
        assert modules <= names, f"modules left out of the wheel: {sorted(modules - names)}"
    assert "registrations.py" in names
    # The console script a user runs, `causal-curiosity`, is the CLI run below.
    (entry_points,) = [n for n in names if n.endswith(".dist-info/entry_points.txt")]
    scripts = zipfile.ZipFile(wheel).read(entry_points).decode()
    assert "causal-curiosity = cc_agents.cli:main" in scripts

    # Install it as a user would (no -e) into a folder of its own.
    site = tmp_path / "site"
    install = [*pip, "install", "--no-deps", "--no-index", "--target", str(site), str(wheel)]
    subprocess.run(install, check=True, timeout=600)

    # Run the CLI from the installed copy, outside the repo; report where the packages came from.
    out = tmp_path / "out"
    argv = ["discover", "--env", "CausalMass-v0", "--iterations", "1", "--plans", "4"]
    argv += ["--out", str(out), "--quiet", "--no-video"]
    script = (
        "import json, runpy, sys\n"
        "import cc_agents, cc_envs, registrations\n"
        "print('ORIGINS ' + json.dumps([cc_envs.__file__, cc_agents.__file__, registrations.__file__]))\n"
        "sys.argv = ['cc_agents.cli', *json.loads(sys.argv[1])]\n"
        "runpy.run_module('cc_agents.cli', run_name='__main__', alter_sys=True)\n"  # python -m cc_agents.cli
    )
    env = {k: v for k, v in os.environ.items() if not k.startswith("PYTHON")}
    env["PYTHONPATH"] = str(site)
    result = subprocess.run(
        [sys.executable, "-c", script, json.dumps(argv)],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    (line,) = [s for s in result.stdout.splitlines() if s.startswith("ORIGINS ")]
    for origin in json.loads(line.removeprefix("ORIGINS ")):
        # The installed copy, not the repo through the editable install's finder.
        assert Path(origin).resolve().is_relative_to(site.resolve()), origin

    # The installed CLI's tree is the one the source tree's API gives with the same settings.
    population = make_population("CausalMass-v0")
    try:
        expected = discover(population, seed=0, iterations=1, num_plans=4, progress=False)
    finally:
        population.close()
    written = ExperimentTree.load(out / "tree.json")
    assert written.codes.tolist() == expected.codes.tolist()
    assert written.codes.shape == (5, 1) and set(written.codes[:, 0]) == {0, 1}
