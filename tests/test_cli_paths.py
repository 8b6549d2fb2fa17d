"""The command line as a user calls it: a 3-level tree with a curiosity preset and features, deepening
a saved tree into another folder, ``infer`` without ``--factors``, and a checkpoint's resume."""

from __future__ import annotations

import json
from pathlib import Path

import gymnasium as gym
import pytest

import cc_envs  # noqa: F401
from cc_agents.cli import main
from cc_agents.discovery import ExperimentTree
from cc_agents.discovery.tree import format_code
from cc_agents.inference import infer

FACTORS = [{"mass": m, "size": s} for m in (0.1, 0.5) for s in (0.05, 0.08)] * 2
"""Eight SizeMass envs: two masses by two sizes, each twice."""
TINY = ["--plans", "4", "--iterations", "2", "--horizon", "3", "--action-repeat", "20", "--seed", "1"]


def _discover(out: Path, levels: int, *extra: str) -> int:
    argv = ["discover", "--env", "CausalSizeMass-v0", "--factors", json.dumps(FACTORS), *TINY]
    argv += ["--levels", str(levels), "--no-video", "--quiet", "--out", str(out), *extra]
    return main(argv)


CURIOSITY = ["--preset", "paper", "--features", "block_position:z"]


def test_a_three_level_tree_with_a_preset_and_features_deepens_and_codes_default_envs(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert _discover(tmp_path / "three", 3, *CURIOSITY) == 0
    table = capsys.readouterr().out
    tree = ExperimentTree.load(tmp_path / "three" / "tree.json")
    # The preset's fields, with the feature flag over them, are what the tree was discovered with.
    assert tree.curiosity["score"] == "paper" and tree.curiosity["resolution"] == 0.0
    assert tree.curiosity["features"] == ["block_position:z"]
    assert tree.levels == 3 and tree.codes.shape == (8, 3)
    # The third level was searched: its four nodes each hold one factor set twice (two identical
    # envs, which no experiment tells apart), so they stay unsplit and code -1 there.
    third = [node for path, node in tree.nodes.items() if len(path) == 2]
    assert len(third) == 4 and not any(node.is_split for node in third)
    for node in third:
        assert len(node.env_indices) == 2 and FACTORS[node.env_indices[0]] == FACTORS[node.env_indices[1]]
    assert set(tree.codes[:, 2]) == {-1}
    # The printed table: each env's factors and its code in the tree, in population order.
    lines = table.splitlines()
    assert lines[0].split() == ["env", "factors", "code"]
    assert [line.split()[-1] for line in lines[1:9]] == [format_code(code) for code in tree.codes]
    # Deepening a 2-level tree into another folder gives the 3-level run's tree exactly.
    assert _discover(tmp_path / "two", 2, *CURIOSITY) == 0
    saved = str(tmp_path / "two" / "tree.json")
    assert _discover(tmp_path / "deeper", 3, *CURIOSITY, "--resume", saved) == 0
    deeper = json.loads((tmp_path / "deeper" / "tree.json").read_text())
    assert deeper == json.loads((tmp_path / "three" / "tree.json").read_text())
    # infer without --factors codes the env's defaults: the tree's code of a fresh default env.
    capsys.readouterr()
    assert main(["infer", "--tree", str(tmp_path / "three" / "tree.json")]) == 0
    header, line = capsys.readouterr().out.strip().splitlines()
    env = gym.make("CausalSizeMass-v0")
    try:
        expected = format_code(infer(env, tree))
    finally:
        env.close()
    assert header.split() == ["factors", "code"]
    assert line.split()[-1] == expected and len(expected) == 3
    assert "mass=" in line and "size=" in line


@pytest.mark.slow
def test_an_interrupted_run_resumes_only_into_its_own_folder(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    from cc_agents.discovery.loop import Discovery

    assert _discover(tmp_path / "whole", 2) == 0
    expected = json.loads((tmp_path / "whole" / "tree.json").read_text())
    original = Discovery.search_level

    def interrupted_below_the_root(self, level, nodes):  # Ctrl-C once the root is checkpointed
        if level > 0:
            raise KeyboardInterrupt
        return original(self, level, nodes)

    monkeypatch.setattr(Discovery, "search_level", interrupted_below_the_root)
    cut = tmp_path / "cut"
    assert _discover(cut, 2) == 130
    assert f"--resume {cut / 'checkpoint.json'}" in capsys.readouterr().err
    monkeypatch.setattr(Discovery, "search_level", original)
    # Into another folder: a clear error, nothing written there.
    with pytest.raises(SystemExit) as exit_info:
        _discover(tmp_path / "elsewhere", 2, "--resume", str(cut / "checkpoint.json"))
    assert exit_info.value.code == 2
    assert "a checkpoint resumes into its own folder" in capsys.readouterr().err
    assert not (tmp_path / "elsewhere" / "tree.json").exists()
    # A fresh run into the interrupted folder is refused too; the resume there finishes the tree.
    with pytest.raises(SystemExit):
        _discover(cut, 2)
    assert "holds the checkpoint of an earlier run" in capsys.readouterr().err
    assert _discover(cut, 2, "--resume", str(cut / "checkpoint.json")) == 0
    assert json.loads((cut / "tree.json").read_text()) == expected
