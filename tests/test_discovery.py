"""discover(), ExperimentTree persistence and the discover CLI, on real pybullet populations."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

from cc_agents import ExperimentTree, discover, factor_alignment
from cc_agents.cli import main
from cc_agents.discovery.tree import TREE_VERSION
from cc_envs import make_population

# The discovery logic (checkpoints, resumes, concurrency, split choices) is the simulator's to run,
# not to decide: these tests run it on MuJoCo's scene, five times cheaper than pybullet's.
ON_MUJOCO = {"simulator": "mujoco"}
SMALL = {"horizon": 3, "action_repeat": 40, "num_plans": 6, "iterations": 2}
MASSES = [{"mass": m} for m in (0.1, 0.2, 0.3, 0.4, 0.5)]


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@pytest.fixture(scope="module")
def small_tree() -> ExperimentTree:
    pop = make_population("CausalMass-v0", factors=MASSES, workers=1)
    tree = discover(pop, seed=3, progress=False, **SMALL)
    pop.close()
    return tree


def test_tree_structure(small_tree: ExperimentTree) -> None:
    root = small_tree.root
    assert small_tree.codes.shape == (5, 1) and set(small_tree.codes[:, 0]) <= {0, 1}
    assert root.is_split and set(small_tree.codes[:, 0]) == {0, 1}
    assert root.plan.shape == (3, 9) and root.action_repeat == 40
    assert root.features == ("block_position",)
    assert root.env_indices == [0, 1, 2, 3, 4]
    assert len(root.score_history) == 2
    assert small_tree.settings["num_plans"] == 6 and small_tree.env_id == "CausalMass-v0"
    assert root.model.centers.shape == (2, 120, 3)


def test_a_node_no_plan_splits_is_left_unsplit(tmp_path) -> None:
    """One step of 5 ms moves no block: every split is degenerate, so the root stays unsplit."""
    pop = make_population("CausalMass-v0", factors=MASSES[:4], workers=1)
    tree = discover(
        pop, levels=2, seed=0, progress=False, horizon=1, action_repeat=1, num_plans=4, iterations=1
    )
    pop.close()
    root = tree.root
    assert not root.is_split and root.bits is None and root.score == -np.inf
    assert len(root.score_history) == 1 and list(tree.nodes) == [""]
    np.testing.assert_array_equal(tree.codes, -np.ones((4, 2)))
    loaded = ExperimentTree.load(tree.save(tmp_path / "tree.json"))
    assert not loaded.root.is_split and loaded.root.score == -np.inf


def test_save_load_round_trip(small_tree: ExperimentTree, tmp_path) -> None:
    path = small_tree.save(tmp_path / "sub" / "tree.json")
    loaded = ExperimentTree.load(path)
    np.testing.assert_array_equal(loaded.codes, small_tree.codes)
    np.testing.assert_array_equal(loaded.root.plan, small_tree.root.plan)
    np.testing.assert_array_equal(loaded.root.model.centers, small_tree.root.model.centers)
    assert loaded.root.score == small_tree.root.score and loaded.factors == small_tree.factors
    assert [p.name for p in path.parent.iterdir()] == ["tree.json"], "no temporary files left behind"


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda text: text[: len(text) // 2], "cannot read"),
        (lambda text: text.replace(f'"version": {TREE_VERSION}', '"version": 99'), "version"),
        (lambda text: text.replace("causal-curiosity/experiment-tree", "other"), "not an experiment tree"),
        (lambda text: json.dumps({**json.loads(text), "nodes": []}), "root"),
        (lambda text: text.replace('"bits": [', '"bits": [7, '), "bits"),
    ],
)
def test_corrupt_tree_files_raise_clear_errors(small_tree: ExperimentTree, tmp_path, edit, message) -> None:
    path = small_tree.save(tmp_path / "tree.json")
    path.write_text(edit(path.read_text()))
    with pytest.raises(ValueError, match=message):
        ExperimentTree.load(path)


@pytest.mark.slow
def test_same_seed_same_tree_for_one_and_two_workers() -> None:
    trees = []
    for workers in (1, 2):
        pop = make_population("CausalMass-v0", factors=MASSES[:4], workers=workers)
        trees.append(discover(pop, seed=5, progress=False, **SMALL))
        pop.close()
    np.testing.assert_array_equal(trees[0].root.plan, trees[1].root.plan)
    np.testing.assert_array_equal(trees[0].codes, trees[1].codes)
    assert trees[0].root.score == trees[1].root.score


def test_discover_rejects_bad_input() -> None:
    pop = make_population("CausalMass-v0", factors=MASSES[:4], workers=1)
    with pytest.raises(ValueError, match="unknown discovery setting"):
        discover(pop, plans=3)
    with pytest.raises(ValueError, match="levels"):
        discover(pop, levels=0)
    from cc_envs.curiosity import CausalCuriosity

    with pytest.raises(ValueError, match="unknown feature"):
        discover(pop, curiosity=CausalCuriosity(features=("block_mass",)))
    with pytest.raises(ValueError, match="action_repeat"):
        discover(pop, progress=False, **{**SMALL, "action_repeat": 0})
    pop.close()


@pytest.fixture(scope="module")
def paper_run(tmp_path_factory) -> tuple:
    """The main job with its defaults (the paper's Mass experiment), through the CLI."""
    out = tmp_path_factory.mktemp("mass")
    import contextlib
    import io

    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        assert main(["discover", "--seed", "0", "--out", str(out), "--quiet"]) == 0
    return out, printed.getvalue()


@pytest.mark.slow
def test_paper_mass_experiment_splits_light_from_heavy(paper_run) -> None:
    out, printed = paper_run
    report = json.loads((out / "report.json").read_text())
    tree = ExperimentTree.load(out / "tree.json")
    bits = tree.codes[:, 0]
    assert factor_alignment(bits, tree.factors)["mass"] == 1.0
    assert report["nodes"][0]["alignment"]["mass"] == 1.0 and report["nodes"][0]["isolates"] == "mass"
    assert tree.settings["num_plans"] == 30 and tree.settings["iterations"] == 10
    assert tree.settings["horizon"] == 6 and tree.settings["action_repeat"] == 33
    assert report["disentanglement"]["per_level"] == {}, "a 5-env node is below the judged size of 8"
    import imageio.v3 as iio

    # The plots decode to their figure size (inches x 120 dpi) and are not blank.
    for name, shape in (("trajectories_root.png", (480, 840)), ("principal_components.png", (540, 720))):
        image = iio.imread(out / name)
        assert image.shape[:2] == shape and image.std() > 5, name
    assert iio.imread(out / "tree.png").ndim == 3
    # The GIFs hold the whole experiment: the start frame and every 3rd of its 198 steps, 320 x 240.
    for bit in (0, 1):
        frames = iio.imread(out / f"behaviour_root_bit{bit}.gif", index=None)
        assert frames.shape[:3] == (1 + 198 // 3, 240, 320)
        assert np.abs(frames[-1].astype(int) - frames[0].astype(int)).sum() > 0, "the robot moves"
    assert not [p.name for p in out.iterdir() if p.name.startswith(".")], "no temporary files left"
    signatures = {".png": (b"\x89PNG\r\n\x1a\n",), ".gif": (b"GIF87a", b"GIF89a"), ".json": (b"{",)}
    for path in out.iterdir():
        assert path.read_bytes().startswith(signatures[path.suffix]), f"{path.name} is a whole file"
        assert path.stat().st_mode & 0o777 == 0o666 & ~_umask(), "the umask decides, not tempfile's 0o600"
    from cc_agents.report import code_table

    assert code_table(tree) in printed and "mass=0.1" in printed


@pytest.mark.slow
def test_the_clustering_model_reproduces_the_bits(paper_run) -> None:
    tree = ExperimentTree.load(paper_run[0] / "tree.json")
    pop = make_population("CausalMass-v0", workers=1)
    traj = pop.rollout(tree.root.plan, tree.root.action_repeat)
    bits = tree.root.model.assign(traj.features("block_position")[0])
    np.testing.assert_array_equal(bits, tree.root.bits)
    pop.close()


def test_cli_reports_bad_input_cleanly(tmp_path, capsys) -> None:
    with pytest.raises(SystemExit) as info:
        main(["discover", "--factors", '[{"mass": 0.2}]', "--out", str(tmp_path), "--quiet"])
    assert info.value.code == 2 and "at least 2" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["discover", "--factors", "{not json", "--out", str(tmp_path)])
    assert not any(tmp_path.iterdir()), "nothing half-written"
    with pytest.raises(SystemExit):
        main(["discover", "--factors", str(tmp_path / "missing.json"), "--out", str(tmp_path)])
    assert "cannot read" in capsys.readouterr().err


def test_cli_factors_from_a_json_file(tmp_path) -> None:
    from cc_agents.cli import build_parser

    grid = [{"mass": 0.1, "size": 0.05}, {"mass": 0.4, "size": 0.09}]
    path = tmp_path / "grid.json"
    path.write_text(json.dumps(grid))
    args = build_parser().parse_args(["discover", "--factors", str(path)])
    assert args.factors == grid
    assert build_parser().parse_args(["discover", "--factors", json.dumps(grid)]).factors == grid


@pytest.mark.slow
def test_infer_returns_members_codes_and_the_matching_side_for_unseen_masses(paper_run) -> None:
    import gymnasium as gym

    from cc_agents import infer

    tree = ExperimentTree.load(paper_run[0] / "tree.json")
    for factors, code in zip(tree.factors, tree.codes):
        env = gym.make("cc_envs:CausalMass-v0", factors=factors)
        np.testing.assert_array_equal(infer(env, tree), code)
        env.close()
    light = tree.codes[0, 0]
    heavy = tree.codes[-1, 0]
    for mass, expected in ((0.12, light), (0.47, heavy)):
        env = gym.make("CausalMass-v0", factors={"mass": mass})
        assert infer(env, tree)[0] == expected
        env.close()


@pytest.mark.slow
def test_infer_refuses_an_env_that_does_not_match_the_tree(paper_run) -> None:
    import gymnasium as gym

    from cc_agents import infer

    tree = ExperimentTree.load(paper_run[0] / "tree.json")
    for make, message in [
        (lambda: gym.make("CausalSizeMass-v0"), "discovered on"),
        (lambda: gym.make("CausalMass-v0", frame_skip=2), "frame_skip"),
        (lambda: gym.make("CausalMass-v0", robot="pro"), "robot"),
    ]:
        env = make()
        with pytest.raises(ValueError, match=message):
            infer(env, tree)
        env.close()


@pytest.mark.slow
def test_batch_assignment_matches_the_tree(paper_run) -> None:
    from cc_agents import infer_population

    tree = ExperimentTree.load(paper_run[0] / "tree.json")
    pop = make_population("CausalMass-v0", workers=1)
    np.testing.assert_array_equal(infer_population(pop, tree), tree.codes)
    with pytest.raises(ValueError, match="root"):
        tree.assign({})
    pop.close()


@pytest.mark.slow
def test_cli_infer(paper_run, capsys) -> None:
    assert (
        main(
            [
                "infer",
                "--tree",
                str(paper_run[0] / "tree.json"),
                "--factors",
                '[{"mass": 0.1}, {"mass": 0.5}]',
            ]
        )
        == 0
    )
    lines = capsys.readouterr().out.strip().splitlines()
    tree = ExperimentTree.load(paper_run[0] / "tree.json")
    assert lines[1].split()[-1] == str(tree.codes[0, 0]) and lines[2].split()[-1] == str(tree.codes[-1, 0])


def test_two_level_tree_partitions_the_population() -> None:
    factors = [{"mass": m, "size": s} for m in (0.1, 0.5) for s in (0.05, 0.06, 0.09, 0.1)]
    pop = make_population("CausalSizeMass-v0", factors=factors, workers=1)
    tree = discover(pop, levels=2, seed=1, progress=False, **SMALL)
    pop.close()
    codes = tree.codes
    assert codes.shape == (8, 2) and set(codes[:, 0]) == {0, 1}
    for bit in (0, 1):
        child = tree.nodes[str(bit)]
        assert sorted(child.env_indices) == [i for i in range(8) if codes[i, 0] == bit]
        expected_split = len(child.env_indices) >= tree.settings["min_split_size"]
        assert child.is_split == expected_split
        assert (codes[child.env_indices, 1] >= 0).all() == expected_split
    # Algorithm 2 follows the branches: a fresh env with a member's factors gets its whole code.
    import gymnasium as gym

    from cc_agents import infer

    for factor, code in zip(factors, codes):
        env = gym.make("CausalSizeMass-v0", factors=factor)
        np.testing.assert_array_equal(infer(env, tree), code)
        env.close()


def test_disentanglement_summary() -> None:
    from cc_agents import disentanglement

    good = disentanglement({"": (60, "mass"), "0": (30, "shape"), "1": (30, "shape"), "00": (15, "size")})
    assert good["path_disentangled"] and good["level_consistent"]
    mixed = disentanglement({"": (60, "mass"), "0": (30, "shape"), "1": (30, "size")})
    assert mixed["path_disentangled"] and not mixed["level_consistent"]
    repeated = disentanglement({"": (60, "mass"), "0": (30, "mass"), "1": (30, "size")})
    assert not repeated["path_disentangled"]
    small_ignored = disentanglement({"": (60, "mass"), "0": (5, None), "1": (30, "size")})
    assert small_ignored["path_disentangled"] and small_ignored["per_level"] == {0: ["mass"], 1: ["size"]}


def test_tied_factors_count_as_whichever_the_path_allows() -> None:
    from cc_agents import disentanglement
    from cc_agents.metrics import tied_factors
    from cc_agents.report import node_label, tree_summary

    # Among a few sampled envs mass and size can vary together: one split reproduces both.
    assert tied_factors({"mass": 1.0, "size": 1.0, "shape": 0.5}) == ("mass", "size")
    assert tied_factors({"mass": 1.0, "size": 0.95}) == ("mass",)
    assert tied_factors({"mass": 0.89, "size": 0.89}) == ()
    tied = disentanglement({"": (20, "mass"), "0": (9, ("mass", "size")), "1": (11, "size")})
    assert tied["path_disentangled"] and tied["level_consistent"]
    assert tied["per_level"] == {0: ["mass"], 1: ["size", "size"]}
    # A tie never rescues a node that isolates nothing, nor a path where both readings repeat.
    assert not disentanglement({"": (20, "mass"), "0": (9, ()), "1": (11, "size")})["path_disentangled"]
    both = disentanglement({"": (20, ("mass", "size")), "0": (9, ("mass", "size")), "1": (11, "shape")})
    assert both["path_disentangled"] and both["per_level"][0] in (["mass"], ["size"])
    nodes = [
        {"path": "", "num_envs": 20, "alignment": {"mass": 1.0, "size": 0.65}},
        {"path": "0", "num_envs": 9, "alignment": {"mass": 1.0, "size": 1.0}},
        {"path": "1", "num_envs": 11, "alignment": {"mass": 0.82, "size": 1.0}},
    ]
    assert tree_summary(nodes)["level_consistent"]
    assert node_label(nodes[1]) == "mass = size (1.00, 9)"
    assert node_label({"path": "", "num_envs": 24, "alignment": {"mass": 0.83, "size": 0.67}}) == (
        "mixed, best mass (0.83, 24)"
    )


def _block_distances(labels: np.ndarray, near: float = 1.0, far: float = 10.0) -> np.ndarray:
    same = labels[:, None] == labels[None, :]
    d = np.where(same, near, far)
    np.fill_diagonal(d, 0.0)
    return d


def test_novelty_score_discounts_splits_the_ancestors_already_show() -> None:
    from cc_agents.discovery import novelty_score
    from cc_envs.curiosity import CausalCuriosity
    from cc_envs.curiosity.scores import silhouette_score

    labels = np.array([0, 0, 0, 1, 1, 1, 0, 1])
    other = np.array([0, 1, 0, 1, 0, 1, 1, 0])  # orthogonal: 2 of each label pair
    x = np.where(labels, 1.0, 0.0)[:, None, None] * np.ones((8, 5, 1))
    outcome = CausalCuriosity(min_cluster_fraction=0.0).evaluate(x)
    assert outcome.labels.tolist() == labels.tolist()
    own = silhouette_score(outcome.distances, outcome.labels, 2)
    # No ancestors or weight 0: the curiosity's own score.
    assert novelty_score(outcome, None, 1.0, 2) == outcome.score
    assert novelty_score(outcome, [_block_distances(labels)], 0.0, 2) == outcome.score
    # An ancestor that shows the same split takes its silhouette off; one that shows another does not.
    seen = silhouette_score(_block_distances(labels), labels, 1)
    same = [_block_distances(labels)]
    assert novelty_score(outcome, same, 1.0, 2, "silhouette") == pytest.approx(own - seen)
    assert silhouette_score(_block_distances(other), labels, 1) <= 0
    assert novelty_score(outcome, [_block_distances(other)], 1.0, 2, "silhouette") == pytest.approx(own)
    # The worst ancestor counts.
    both = [_block_distances(other), _block_distances(labels)]
    assert novelty_score(outcome, both, 0.5, 2, "silhouette") == pytest.approx(own - 0.5 * seen)


@pytest.mark.slow
def test_novelty_scores_children_against_the_root_experiment() -> None:
    from cc_agents.discovery import novelty_score
    from cc_envs.curiosity import CausalCuriosity

    factors = [{"mass": m, "size": s} for m in (0.1, 0.5) for s in (0.05, 0.06, 0.09, 0.1)]
    pop = make_population("CausalSizeMass-v0", factors=factors, workers=1)
    ancestors = {"novelty_reference": "ancestors", "novelty_measure": "silhouette"}
    tree = discover(pop, levels=2, seed=1, progress=False, novelty=1.0, **ancestors, **SMALL)
    assert tree.settings["novelty"] == 1.0
    curiosity = CausalCuriosity()
    root = tree.root
    split_children = [tree.nodes[str(bit)] for bit in (0, 1) if tree.nodes[str(bit)].is_split]
    assert split_children, "the test needs a child split to check its novelty score"
    for child in split_children:
        # The stored score is the novelty score recomputed from the two experiments' rollouts.
        parent = pop.rollout(root.plan, root.action_repeat, indices=child.env_indices)
        own = pop.rollout(child.plan, child.action_repeat, indices=child.env_indices)
        ancestor = curiosity.evaluate(parent.features(root.features)[0]).distances
        outcome = curiosity.evaluate(own.features(child.features)[0])
        size = curiosity.min_size(len(child.env_indices))
        expected = novelty_score(outcome, [ancestor], 1.0, size, "silhouette")
        assert child.score == pytest.approx(expected, rel=1e-12)
        assert child.score <= 1.0
    pop.close()
    with pytest.raises(ValueError, match="novelty"):
        discover(pop, levels=2, novelty=-1.0, progress=False)


def test_resuming_a_saved_tree_equals_discovering_from_scratch(tmp_path) -> None:
    factors = [{"mass": m, "size": s} for m in (0.1, 0.5) for s in (0.05, 0.06, 0.09, 0.1)]
    pop = make_population("CausalSizeMass-v0", factors=factors, workers=1, **ON_MUJOCO)
    full = discover(pop, levels=2, seed=1, progress=False, **SMALL)
    shallow = discover(pop, levels=1, seed=1, progress=False, **SMALL)
    shallow.save(tmp_path / "tree.json")
    resumed = discover(
        pop, levels=2, seed=1, progress=False, resume=ExperimentTree.load(tmp_path / "tree.json"), **SMALL
    )
    assert resumed.to_dict() == full.to_dict()
    with pytest.raises(ValueError, match="seed"):
        discover(pop, levels=2, seed=2, progress=False, resume=shallow, **SMALL)
    with pytest.raises(ValueError, match="settings"):
        discover(pop, levels=2, seed=1, progress=False, resume=shallow, **{**SMALL, "num_plans": 8})
    with pytest.raises(ValueError, match="2-level tree to 1 levels"):
        discover(pop, levels=1, seed=1, progress=False, resume=full, **SMALL)
    # A tree saved before a setting existed resumes with that setting's default.
    older = shallow.to_dict()
    del older["settings"]["balance_minority"]
    resumed = discover(pop, levels=2, seed=1, progress=False, resume=ExperimentTree.from_dict(older), **SMALL)
    assert resumed.to_dict() == full.to_dict()
    other = make_population("CausalSizeMass-v0", factors=factors[::-1], workers=1, **ON_MUJOCO)
    with pytest.raises(ValueError, match="factors"):
        discover(other, levels=2, seed=1, progress=False, resume=shallow, **SMALL)
    other.close()
    pop.close()


@pytest.mark.slow
def test_cli_resume_deepens_a_saved_tree(tmp_path, capsys) -> None:
    factors = json.dumps([{"mass": m, "size": s} for m in (0.1, 0.5) for s in (0.05, 0.1)])
    common = ["discover", "--env", "CausalSizeMass-v0", "--factors", factors, "--seed", "2", "--quiet"]
    common += ["--no-video", "--horizon", "2", "--action-repeat", "20", "--plans", "4", "--iterations", "1"]
    assert main([*common, "--out", str(tmp_path / "one")]) == 0
    resumed = [*common, "--levels", "2", "--resume", str(tmp_path / "one" / "tree.json")]
    assert main([*resumed, "--out", str(tmp_path / "two")]) == 0
    assert main([*common, "--levels", "2", "--out", str(tmp_path / "scratch")]) == 0
    deep, scratch = (ExperimentTree.load(tmp_path / d / "tree.json") for d in ("two", "scratch"))
    assert deep.levels == 2 and deep.to_dict() == scratch.to_dict()
    cem = {k: deep.settings[k] for k in ("horizon", "action_repeat", "num_plans", "iterations")}
    assert cem == {"horizon": 2, "action_repeat": 20, "num_plans": 4, "iterations": 1}
    assert deep.root.plan.shape == (2, 9) and len(deep.root.score_history) == 1
    capsys.readouterr()
    # The saved tree reaches discover: one of another seed is refused.
    with pytest.raises(SystemExit) as info:
        main([*resumed, "--seed", "3", "--out", str(tmp_path / "other")])
    assert info.value.code == 2 and "seed" in capsys.readouterr().err
    with pytest.raises(SystemExit) as info:
        main([*resumed[:-1], str(tmp_path / "missing.json"), "--out", str(tmp_path / "bad")])
    assert info.value.code == 2 and "missing.json" in capsys.readouterr().err


def test_neighbour_novelty_discounts_a_split_the_ancestor_determines_without_clustering() -> None:
    from cc_agents.discovery import novelty_score
    from cc_envs.curiosity import CausalCuriosity
    from cc_envs.curiosity.scores import silhouette_score

    # An ancestor showed three sizes (five envs each); the new experiment splits the middle size off.
    size = np.repeat([0.0, 1.0, 2.0], 5)
    ancestor = np.abs(size[:, None] - size[None, :])
    middle = (size == 1.0).astype(float)
    outcome = CausalCuriosity().evaluate(middle[:, None, None] * np.ones((15, 4, 1)))
    own = silhouette_score(outcome.distances, outcome.labels, 4)
    assert novelty_score(outcome, [ancestor], 1.0, 4, "neighbours") == pytest.approx(own - 1.0)
    assert novelty_score(outcome, [ancestor], 1.0, 4, "silhouette") > own - 0.3
    # A split across the sizes (a new factor) keeps its whole score.
    across = np.tile([0.0, 0.0, 1.0, 1.0, 1.0], 3)
    outcome = CausalCuriosity().evaluate(across[:, None, None] * np.ones((15, 4, 1)))
    own = silhouette_score(outcome.distances, outcome.labels, 4)
    assert novelty_score(outcome, [ancestor], 1.0, 4, "neighbours") == own
    assert novelty_score(outcome, [ancestor], 1.0, 4, "dependence") == own
    # The "dependence" measure also charges that split when its threshold moves with the size.
    moved = across.copy()
    moved[size == 2.0] = [0.0, 0.0, 0.0, 1.0, 1.0]
    outcome = CausalCuriosity().evaluate(moved[:, None, None] * np.ones((15, 4, 1)))
    own = silhouette_score(outcome.distances, outcome.labels, 4)
    assert novelty_score(outcome, [ancestor], 1.0, 4, "neighbours") == own
    assert novelty_score(outcome, [ancestor], 1.0, 4, "dependence") == pytest.approx(own - np.sqrt(1 / 28))
    # "groups" charges the moved threshold like the dependence where the reference ties the sizes.
    assert novelty_score(outcome, [ancestor], 1.0, 4, "groups") == pytest.approx(own - np.sqrt(1 / 28))
    with pytest.raises(ValueError, match="unknown novelty_measure 'knn'"):
        novelty_score(outcome, [ancestor], 1.0, 4, "knn")
    # A residue far below what the experiment shows (a cube and a sphere of one size settle 0.15 mm
    # apart at rest) is no reference information: with few envs per shape the nearest neighbours
    # would otherwise be the same shape, and the exact shape split would be charged in full.
    shape = np.tile([0.0, 1.0], 3)  # one size, three masses, two shapes
    residue = 2.4e-7 * np.abs(shape[:, None] - shape[None, :])
    outcome = CausalCuriosity().evaluate(shape[:, None, None] * np.ones((6, 4, 1)))
    own = silhouette_score(outcome.distances, outcome.labels, 2)
    assert novelty_score(outcome, [residue], 1.0, 2, "dependence") == own
    assert novelty_score(outcome, [residue * 1e5], 1.0, 2, "dependence") == pytest.approx(own - 1.0)
    pop = make_population("CausalMass-v0", factors=MASSES[:4], workers=1)
    with pytest.raises(ValueError, match="novelty_measure"):
        discover(pop, levels=2, novelty_measure="knn", progress=False)
    pop.close()


@pytest.mark.slow
def test_rest_novelty_compares_children_with_the_population_left_still() -> None:
    import gymnasium as gym

    from cc_agents.discovery import DiscoverySettings, novelty_score
    from cc_envs.curiosity import CausalCuriosity

    factors = [{"mass": m, "size": s} for m in (0.1, 0.5) for s in (0.05, 0.06, 0.09, 0.1)]
    pop = make_population("CausalSizeMass-v0", factors=factors, workers=1)
    env = gym.make("CausalSizeMass-v0")
    env.reset()
    np.testing.assert_array_equal(pop.rest_action, env.unwrapped.hold_action())
    env.close()
    defaults = DiscoverySettings()
    assert (defaults.novelty_reference, defaults.novelty_measure, defaults.balance) == (
        "rest_shown",
        "groups",
        1.0,
    )
    tree = discover(
        pop,
        levels=2,
        seed=1,
        progress=False,
        novelty_reference="rest",
        novelty_measure="dependence",
        balance=0.0,
        **SMALL,
    )
    assert (tree.settings["novelty_reference"], tree.settings["novelty_measure"]) == ("rest", "dependence")
    curiosity = CausalCuriosity()
    plan = np.broadcast_to(pop.rest_action, (1, SMALL["horizon"], 9))
    still = pop.rollout(plan, SMALL["action_repeat"]).features("block_position")[0]
    # Left still, the blocks stay where they were put (settling < 0.5 mm): the heights show size.
    np.testing.assert_allclose(still, np.broadcast_to(still[:, :1], still.shape), atol=5e-4)
    rest = curiosity.distances(still)
    split = [tree.nodes[b] for b in "01" if tree.nodes[b].is_split]
    assert split, "a child of 4 envs is split"
    for child in split:
        own = pop.rollout(child.plan, child.action_repeat, indices=child.env_indices)
        outcome = curiosity.evaluate(own.features(child.features)[0])
        reference = rest[np.ix_(child.env_indices, child.env_indices)]
        size = curiosity.min_size(len(child.env_indices))
        assert child.score == pytest.approx(novelty_score(outcome, [reference], 1.0, size, "dependence"))
    with pytest.raises(ValueError, match="novelty_reference"):
        discover(pop, levels=2, novelty_reference="parents", progress=False)
    pop.close()
    hopper = make_population("CausalHopper-v0", factors=[{"mass_scale": 0.5}, {"mass_scale": 1.5}])
    np.testing.assert_array_equal(hopper.rest_action, np.zeros(3, dtype=np.float32))
    hopper.close()


def test_settings_take_the_populations_experiment_defaults_and_flat_overrides() -> None:
    from cc_agents import DiscoverySettings
    from cc_envs.core import CEMSettings

    blocks = make_population("CausalMass-v0", factors=MASSES[:4], workers=1)
    hopper = make_population("CausalHopper-v0", factors=[{"mass_scale": 0.5}, {"mass_scale": 1.5}])
    try:
        for pop in (blocks, hopper):
            settings = DiscoverySettings.for_population(pop)
            assert settings.cem == pop.experiment_defaults
        assert (blocks.experiment_defaults.horizon, blocks.experiment_defaults.action_repeat) == (6, 33)
        assert hopper.experiment_defaults.num_plans == 10 and hopper.experiment_defaults.iterations == 1
        # Flat keywords override single CEM settings (None: not given), the rest is kept.
        settings = DiscoverySettings.for_population(blocks, num_plans=5, iterations=None, novelty=0.5)
        assert settings.cem == blocks.experiment_defaults.updated(num_plans=5)
        assert settings.novelty == 0.5
        # A whole CEMSettings replaces the env's, and flat keywords still override it.
        given = CEMSettings(horizon=2, action_repeat=4, num_plans=3)
        settings = DiscoverySettings.for_population(blocks, cem=given, iterations=2)
        assert settings.cem == given.updated(iterations=2)
        # The tree's settings: one flat JSON dict, the CEM's fields first; numbers as plain Python.
        flat = DiscoverySettings.for_population(blocks, horizon=np.int64(2), elite_fraction=1).to_dict()
        assert list(flat) == [*CEMSettings.field_names(), "min_split_size", "novelty"] + [
            "novelty_reference",
            "balance",
            "novelty_measure",
            "balance_minority",
            "split_choice",
            "consensus_margin",
            "rest_first",
            "crossing",
            "shared_experiments",
            "restarts",
        ]
        assert type(flat["horizon"]) is int and flat["elite_fraction"] == 1.0
        assert isinstance(flat["elite_fraction"], float) and json.loads(json.dumps(flat)) == flat
        for values, message in [
            ({"plans": 3}, "unknown discovery setting"),
            ({"horizon": 0}, "horizon"),
            ({"refit": "cma"}, "refit"),
            ({"min_split_size": 1}, "min_split_size"),
            ({"novelty": float("nan")}, "novelty"),
            ({"novelty": True}, "novelty"),
            ({"balance": -0.5}, "balance"),
            ({"balance_minority": 0.6}, "balance_minority"),
            ({"balance_minority": 0}, "balance_minority"),
            ({"cem": {"horizon": 2}}, "CEMSettings"),
        ]:
            with pytest.raises(ValueError, match=message):
                DiscoverySettings.for_population(blocks, **values)
        with pytest.raises(ValueError, match="not resolved"):
            DiscoverySettings().to_dict()
    finally:
        blocks.close()
        hopper.close()


def test_discover_takes_a_cem_settings_object_like_flat_keywords() -> None:
    from cc_envs.core import CEMSettings

    pop = make_population("CausalMass-v0", factors=MASSES[:4], workers=1)
    flat = discover(pop, seed=4, progress=False, horizon=2, action_repeat=60, num_plans=4, iterations=1)
    cem = CEMSettings(horizon=2, action_repeat=60, num_plans=4, iterations=1)
    whole = discover(pop, seed=4, progress=False, cem=cem)
    pop.close()
    assert whole.to_dict() == flat.to_dict()
    assert whole.settings["horizon"] == 2 and whole.root.plan.shape == (2, 9)
    assert whole.root.action_repeat == 60 and len(whole.root.score_history) == 1


def test_progress_factory_sees_every_iteration() -> None:
    events = []

    class Bar:
        def __init__(self, description: str, total: int) -> None:
            events.append(("open", description, total))

        def update(self, n: int) -> None:
            events.append(("update", n))

        def set_postfix_str(self, text: str) -> None:
            assert text.startswith("best ")

        def close(self) -> None:
            events.append(("close",))

    pop = make_population("CausalMass-v0", factors=MASSES[:4], workers=1)
    discover(pop, seed=0, progress=Bar, horizon=2, action_repeat=20, num_plans=4, iterations=2)
    pop.close()
    assert events == [("open", "experiment root (4 envs)", 2), ("update", 1), ("update", 1), ("close",)]


def test_every_cem_setting_has_a_cli_flag() -> None:
    from cc_agents.cli import build_parser
    from cc_envs.core import CEMSettings

    args = build_parser().parse_args(["discover"])
    assert all(getattr(args, name) is None for name in CEMSettings.field_names())
    flags = ["--horizon", "2", "--action-repeat", "3", "--plans", "4", "--elite-fraction", "0.5"]
    flags += ["--iterations", "5", "--refit", "gaussian", "--widening", "paper"]
    args = build_parser().parse_args(["discover", *flags])
    given = {name: getattr(args, name) for name in CEMSettings.field_names()}
    assert CEMSettings().updated(**given) == CEMSettings(2, 3, 4, 0.5, 5, "gaussian", "paper")


def test_every_discovery_setting_has_a_cli_flag() -> None:
    from dataclasses import fields

    from cc_agents.cli import build_parser
    from cc_agents.discovery import DiscoverySettings

    names = [f.name for f in fields(DiscoverySettings) if f.name not in ("cem", "min_split_size")]
    args = build_parser().parse_args(["discover"])
    assert all(getattr(args, name) is None for name in names)
    flags = ["--novelty", "0.5", "--novelty-reference", "rest_shown", "--novelty-measure", "neighbours"]
    flags += [
        "--balance",
        "0.25",
        "--balance-minority",
        "0.3",
        "--resolution",
        "0.002",
        "--score",
        "silhouette",
        "--split-choice",
        "consensus",
        "--consensus-margin",
        "0.05",
        "--crossing",
        "0.5",
        "--rest-first",
        "--shared-experiments",
        "--restarts",
        "2",
    ]
    args = build_parser().parse_args(["discover", *flags])
    given = {name: getattr(args, name) for name in names}
    assert given == {
        "novelty": 0.5,
        "novelty_reference": "rest_shown",
        "balance": 0.25,
        "novelty_measure": "neighbours",
        "balance_minority": 0.3,
        "split_choice": "consensus",
        "consensus_margin": 0.05,
        "crossing": 0.5,
        "rest_first": True,
        "shared_experiments": True,
        "restarts": 2,
    }
    assert (args.resolution, args.score) == (0.002, "silhouette")


def test_atomic_writer_writes_bytes_text_and_json_and_leaves_nothing_on_error(tmp_path) -> None:
    from cc_agents.io import write_atomic, write_json_atomic

    target = tmp_path / "new" / "folder" / "file.bin"
    assert write_atomic(target, b"\x00\x01") == target and target.read_bytes() == b"\x00\x01"
    write_atomic(target, "größe")
    assert target.read_bytes() == "größe".encode()
    assert target.stat().st_mode & 0o777 == 0o666 & ~_umask()
    data = write_json_atomic(tmp_path / "data.json", {"a": [1, 2.5, None]})
    assert json.loads(data.read_text()) == {"a": [1, 2.5, None]}
    with pytest.raises(TypeError, match="bytes or str"):
        write_atomic(target, {"a": 1})
    with pytest.raises(ValueError):
        write_json_atomic(data, {"a": float("nan")})
    assert json.loads(data.read_text()) == {"a": [1, 2.5, None]}, "the old file is kept"
    # The rename fails (the target is a folder): the error comes through, no temporary is left.
    (tmp_path / "folder.json").mkdir()
    with pytest.raises(OSError):
        write_json_atomic(tmp_path / "folder.json", [1])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["data.json", "folder.json", "new"]
    assert [p.name for p in target.parent.iterdir()] == ["file.bin"]


def test_save_atomic_puts_a_savers_file_in_place_or_leaves_the_old_one(tmp_path) -> None:
    from cc_agents.io import save_atomic

    target = tmp_path / "stats.pkl"
    names = []

    def save(name: str) -> None:  # a library saver: it opens the file name it is given
        names.append(name)
        Path(name).write_bytes(b"new")

    assert save_atomic(target, save) == target and target.read_bytes() == b"new"
    assert Path(names[0]).parent == tmp_path and Path(names[0]).name != target.name
    assert target.stat().st_mode & 0o777 == 0o666 & ~_umask()

    def fail(name: str) -> None:
        Path(name).write_bytes(b"half")
        raise RuntimeError("disk full")

    with pytest.raises(RuntimeError, match="disk full"):
        save_atomic(target, fail)
    assert target.read_bytes() == b"new" and [p.name for p in tmp_path.iterdir()] == ["stats.pkl"]


def test_replace_doc_block_rewrites_only_its_own_block_and_appends_a_missing_one(tmp_path) -> None:
    from cc_agents.io import replace_doc_block

    doc = tmp_path / "docs" / "results.md"
    replace_doc_block(doc, "results", "a", "| x |\n")  # a missing document is created
    assert doc.read_text() == "<!-- results:a -->\n| x |\n<!-- /results:a -->\n"
    doc.write_text(
        "# T\n\ntext\n<!-- results:a -->\nold\n<!-- /results:a -->\nafter\n"
        "<!-- transfer:a -->\nkeep\n<!-- /transfer:a -->\n"
    )
    replace_doc_block(doc, "results", "a", "new")  # with or without a final newline: the same
    replace_doc_block(doc, "results", "b", "added\n")
    assert doc.read_text() == (
        "# T\n\ntext\n<!-- results:a -->\nnew\n<!-- /results:a -->\nafter\n"
        "<!-- transfer:a -->\nkeep\n<!-- /transfer:a -->\n\n<!-- results:b -->\nadded\n<!-- /results:b -->\n"
    )
    assert [p.name for p in doc.parent.iterdir()] == ["results.md"], "no temporary file left"


def test_tree_json_helpers_and_codes_as_text() -> None:
    import math

    import cc_agents.discovery
    from cc_agents.discovery.tree import finite_or_none, format_code, json_ready_history

    with pytest.warns(DeprecationWarning, match="import it from cc_agents.discovery.tree"):
        assert cc_agents.discovery.format_code is format_code  # the old place, for one release

    assert format_code(np.array([0, 1, -1])) == "01-" and format_code(np.array([], dtype=int)) == ""
    assert finite_or_none(0.25) == 0.25 and finite_or_none(-math.inf) is None
    assert finite_or_none(math.nan) is None
    history = [{"iteration": 0, "best": -math.inf, "elite_mean": 0.5, "best_so_far": 0.5}]
    assert json_ready_history(history) == [
        {"iteration": 0, "best": None, "elite_mean": 0.5, "best_so_far": 0.5}
    ]
    assert json_ready_history(None) == []


def test_alignment_measures_and_isolated_factor() -> None:
    from cc_agents.metrics import category_alignment, isolated_factor, threshold_alignment

    bits = [0, 0, 1, 1]
    assert threshold_alignment([0.1, 0.2, 0.3, 0.4], bits) == 1.0
    assert threshold_alignment([0.4, 0.3, 0.2, 0.1], bits) == 1.0, "either side may be bit 1"
    assert threshold_alignment([0.1, 0.3, 0.2, 0.4], bits) == 0.75
    # A threshold leaving a single env on one side does not count with min_side_fraction 0.5.
    assert threshold_alignment([0.1, 0.2, 0.2, 0.2], [0, 1, 1, 1], min_side_fraction=0.5) == 0.0
    assert category_alignment(["cube", "cube", "sphere", "sphere"], bits) == 1.0
    assert category_alignment(["cube", "sphere", "cube", "sphere"], bits) == 0.5
    assert isolated_factor({"mass": 0.95, "size": 0.6}) == "mass"
    assert isolated_factor({"mass": 0.8, "size": 0.6}) is None and isolated_factor({}) is None


def test_report_tables_name_factors_codes_and_nodes(small_tree: ExperimentTree) -> None:
    from cc_agents.report import code_table, format_factors, node_report, node_table

    assert format_factors({"mass": 0.1, "shape": "cube", "n": 2}) == "mass=0.1, shape=cube, n=2"
    lines = code_table(small_tree).splitlines()
    assert lines[0].split() == ["env", "factors", "code"] and len(lines) == 6
    for line, code in zip(lines[1:], small_tree.codes):
        assert line.split()[-1] == str(code[0])
    rows = node_report(small_tree)
    assert [row["path"] for row in rows] == [""] and sum(rows[0]["cluster_sizes"]) == 5
    table = node_table(rows, {"path_disentangled": True, "level_consistent": False})
    assert table.splitlines()[0].split()[:4] == ["node", "envs", "sizes", "score"]
    assert "root" in table and "path-disentangled: True; level-consistent: False" in table


def test_balance_charge_spares_splits_up_to_the_minority() -> None:
    from cc_agents.discovery.novelty import balance_charge, imbalance
    from cc_envs.curiosity import CausalCuriosity

    quarter, third, even = np.array([1, 0, 0, 0] * 3), np.array([1, 0, 0] * 4), np.array([0, 1] * 6)
    assert balance_charge(quarter) == imbalance(quarter) == 0.25
    assert balance_charge(third) == pytest.approx(1 / 9) and balance_charge(even) == 0.0
    assert balance_charge(third, 1 / 3) == pytest.approx(0.0, abs=1e-12)
    assert balance_charge(quarter, 1 / 3) == pytest.approx(0.25 - 1 / 9)
    assert balance_charge(even, 1 / 3) == 0.0
    pop = make_population("CausalMass-v0", factors=MASSES + [{"mass": 0.15}], workers=1)
    curiosity = CausalCuriosity(score="silhouette")
    tree = discover(
        pop, seed=0, curiosity=curiosity, progress=False, balance=0.5, balance_minority=0.25, **SMALL
    )
    root = tree.root
    rerun = pop.rollout(root.plan, root.action_repeat).features(root.features)[0]
    outcome = curiosity.evaluate(rerun)
    assert tree.settings["balance_minority"] == 0.25
    assert root.score == pytest.approx(outcome.score - 0.5 * balance_charge(root.bits, 0.25))
    pop.close()


@pytest.mark.slow
def test_rest_shown_charges_the_rest_only_below_a_split_it_shows_and_balance_prefers_even_splits() -> None:
    from cc_agents.discovery import novelty_score
    from cc_agents.discovery.novelty import balance_charge
    from cc_envs.curiosity import CausalCuriosity
    from cc_envs.curiosity.scores import neighbourhood_dependence

    curiosity = CausalCuriosity(score="silhouette", resolution=1e-3)
    sized = [{"mass": m, "size": s, "shape": "cube"} for m in (0.1, 0.5) for s in (0.05, 0.06, 0.09, 0.1)]
    shaped = [{"mass": m, "size": 0.07, "shape": c} for m in (0.1, 0.2, 0.4, 0.5) for c in ("cube", "sphere")]
    shown = []
    for factors in (sized, shaped):
        pop = make_population("CausalShapeSizeMass-v0", factors=factors, workers=1)
        settings = {"novelty_reference": "rest_shown", "balance": 0.5, **SMALL}
        tree = discover(pop, levels=2, seed=3, curiosity=curiosity, progress=False, **settings)
        plan = np.broadcast_to(pop.rest_action, (1, SMALL["horizon"], 9))
        rest = curiosity.distances(pop.rollout(plan, SMALL["action_repeat"]).features("block_position")[0])

        def outcome_of(node, pop=pop):
            own = pop.rollout(node.plan, node.action_repeat, indices=node.env_indices)
            return curiosity.evaluate(own.features(node.features)[0])

        def penalty(labels):  # balance 0.5, every uneven split charged (closed forms: the test above)
            return 0.5 * balance_charge(labels)

        root = tree.nodes[""]
        root_outcome = outcome_of(root)
        assert root.score == pytest.approx(root_outcome.score - penalty(root.bits))
        resolution = 1e-5 * root_outcome.distances[np.triu_indices(8, 1)].mean()
        at_rest = np.where(rest <= resolution, 0.0, rest)
        shown.append(neighbourhood_dependence(at_rest, root.bits, curiosity.min_size(8)) >= 0.5)
        children = [tree.nodes[b] for b in "01" if tree.nodes[b].is_split]
        assert children, "the test needs a child split to check its score"
        for child in children:
            outcome = outcome_of(child)
            size = curiosity.min_size(len(child.env_indices))
            references = [rest[np.ix_(child.env_indices, child.env_indices)]] if shown[-1] else []
            expected = novelty_score(outcome, references, 1.0, size) - penalty(child.bits)
            assert child.score == pytest.approx(expected)
        pop.close()
    # The sizes show at rest and the root's split follows them; one size, nothing shows at rest.
    assert shown == [True, False]


def test_rest_shown_references_follow_whether_an_ancestor_split_is_what_the_rest_shows() -> None:
    from cc_agents.discovery import DiscoverySettings, ExperimentNode
    from cc_agents.discovery.loop import _references
    from cc_envs.curiosity import CausalCuriosity

    # Eight envs: the rest shows two sizes (envs 0-3 | 4-7); an experiment moves the odd envs.
    rest = np.zeros((8, 8))
    rest[:4, 4:] = rest[4:, :4] = 1.0
    experiment = np.ones((8, 8)) - np.eye(8)
    curiosity = CausalCuriosity()
    for bits, charged in (([0, 0, 0, 0, 1, 1, 1, 1], True), ([0, 1, 0, 1, 0, 1, 0, 1], False)):
        root = ExperimentNode(path="", env_indices=list(range(8)), bits=np.array(bits))
        child = ExperimentNode(path="0", env_indices=[i for i in range(8) if bits[i] == 0])
        nodes, distances = {"": root, "0": child}, {"": (root.env_indices, experiment)}
        members = np.ix_(child.env_indices, child.env_indices)
        for reference, expected in (("rest_shown", charged), ("rest", True)):
            config = DiscoverySettings(novelty_reference=reference)
            found = _references(child, config, curiosity, nodes, rest, distances)
            assert len(found) == int(expected)
            if expected:
                np.testing.assert_array_equal(found[0], rest[members])
        assert _references(root, config, curiosity, nodes, rest, distances) is None


class _Interrupt(Exception):
    pass


def _stop_after(iterations: int):
    """A progress factory that interrupts the run after ``iterations`` CEM iterations in all."""
    count = {"n": 0}

    class Bar:
        def update(self, n: int) -> None:
            count["n"] += n
            if n and count["n"] >= iterations:
                raise _Interrupt

        def set_postfix_str(self, text: str) -> None:
            pass

        def close(self) -> None:
            pass

    return lambda description, total: Bar()


@pytest.mark.slow
def test_a_checkpointed_discovery_stopped_anywhere_resumes_to_the_same_tree(tmp_path) -> None:
    factors = [{"mass": m, "size": s} for m in (0.1, 0.5) for s in (0.05, 0.08)] * 2
    pop = make_population("CausalSizeMass-v0", factors=factors, workers=1, **ON_MUJOCO)
    settings = {**SMALL, "iterations": 3}
    try:
        whole = discover(pop, levels=2, seed=1, progress=False, **settings).to_dict()
        for stop in (1, 3, 4, 7):  # inside the root, at its end, inside a child, inside the last
            checkpoint = tmp_path / f"stop{stop}.json"
            with pytest.raises(_Interrupt):
                discover(pop, levels=2, seed=1, progress=_stop_after(stop), checkpoint=checkpoint, **settings)
            saved = json.loads(checkpoint.read_text())
            assert saved["format"] == "cc-discovery-checkpoint"
            assert all(len(state["history"]) >= 1 for state in saved["running"])
            resumed = discover(pop, levels=2, seed=1, progress=False, checkpoint=checkpoint, **settings)
            assert resumed.to_dict() == whole
        # A checkpoint of another run is refused, naming what differs.
        with pytest.raises(ValueError, match="seed"):
            discover(pop, levels=2, seed=2, progress=False, checkpoint=checkpoint, **settings)
        with pytest.raises(ValueError, match="not both"):
            discover(pop, levels=2, seed=1, checkpoint=checkpoint, resume=ExperimentTree.from_dict(whole))
        (tmp_path / "junk.json").write_text("{}")
        with pytest.raises(ValueError, match="not a discovery checkpoint"):
            discover(pop, levels=2, seed=1, progress=False, checkpoint=tmp_path / "junk.json", **settings)
    finally:
        pop.close()


def test_the_nodes_of_a_level_run_at_once_and_give_the_serial_tree(tmp_path) -> None:
    from concurrent.futures import ThreadPoolExecutor

    factors = [{"mass": m, "size": s} for m in (0.1, 0.5) for s in (0.05, 0.08)] * 2
    settings = {**SMALL, "iterations": 2}
    serial = make_population("CausalSizeMass-v0", factors=factors, workers=1, **ON_MUJOCO)
    try:
        whole = discover(serial, levels=2, seed=1, progress=False, **settings).to_dict()
    finally:
        serial.close()
    events: list[tuple[str, str]] = []

    def recording(description: str, total: int):
        events.append(("open", description.split(" (")[0]))

        class Bar:
            def update(self, n: int) -> None:
                pass

            def set_postfix_str(self, text: str) -> None:
                pass

            def close(self) -> None:
                events.append(("close", description.split(" (")[0]))

        return Bar()

    with ThreadPoolExecutor(2) as pool:
        pop = make_population("CausalSizeMass-v0", factors=factors, executor=pool, **ON_MUJOCO)
        try:
            assert discover(pop, levels=2, seed=1, progress=recording, **settings).to_dict() == whole
            # Both children of the root were searched at once: each opened before the other closed.
            assert set(events[2:]) == {(e, f"experiment {p}") for e in ("open", "close") for p in "01"}
            assert events[2][0] == events[3][0] == "open"
            # Interrupted with both running, then resumed: the same tree.
            for stop in (3, 4):
                checkpoint = tmp_path / f"concurrent{stop}.json"
                interrupting = _stop_after(stop)
                with pytest.raises(_Interrupt):
                    discover(pop, levels=2, seed=1, progress=interrupting, checkpoint=checkpoint, **settings)
                saved = json.loads(checkpoint.read_text())
                assert {state["path"] for state in saved["running"]} <= {"0", "1"}
                assert all(len(state["history"]) >= 1 for state in saved["running"])
                resumed = discover(pop, levels=2, seed=1, progress=False, checkpoint=checkpoint, **settings)
                assert resumed.to_dict() == whole
        finally:
            pop.close()


@pytest.mark.slow
def test_consensus_takes_the_split_the_good_plans_agree_on_and_resumes_to_the_same_tree(tmp_path) -> None:
    from cc_agents.discovery.consensus import adjusted_rand, consensus_choice

    labels = np.array(
        [[0, 0, 1, 1, 1, 1], [0, 0, 0, 1, 1, 1], [1, 1, 1, 0, 0, 0], [0, 0, 0, 1, 1, 1], [0, 1, 0, 1, 0, 1]]
    )
    ari = adjusted_rand(labels)
    assert np.allclose(np.diag(ari), 1) and ari[1, 2] == ari[1, 3] == 1.0  # a relabelled split is the same
    assert np.isclose(ari[0, 1], 0.324, atol=1e-3) and ari[1, 4] < 0
    scores = np.array([0.95, 0.9, 0.88, 0.86, 0.5])
    assert consensus_choice(scores, labels, 0.1) == 1  # three good plans agree; the best one stands alone
    assert consensus_choice(scores, labels, 0.0) == 0  # no margin: the best plan
    factors = [{"mass": m, "size": s} for m in (0.1, 0.5) for s in (0.05, 0.08)] * 2
    settings = {**SMALL, "iterations": 2, "split_choice": "consensus", "consensus_margin": 0.2}
    pop = make_population("CausalSizeMass-v0", factors=factors, workers=1, **ON_MUJOCO)
    try:
        with pytest.raises(ValueError, match="consensus_margin"):
            discover(pop, consensus_margin=-1.0)
        with pytest.raises(ValueError, match="split_choice"):
            discover(pop, split_choice="vote")
        whole = discover(pop, levels=2, seed=1, progress=False, **settings)
        root = whole.nodes[""]
        assert whole.settings["split_choice"] == "consensus"
        best = max(h["best_so_far"] for h in root.score_history)
        assert best - 0.2 <= root.score <= best
        for stop in (1, 3):
            checkpoint = tmp_path / f"consensus{stop}.json"
            with pytest.raises(_Interrupt):
                discover(pop, levels=2, seed=1, progress=_stop_after(stop), checkpoint=checkpoint, **settings)
            running = json.loads(checkpoint.read_text())["running"]
            assert all(len(state["extra"]["scored"]["scores"]) >= 1 for state in running)
            resumed = discover(pop, levels=2, seed=1, progress=False, checkpoint=checkpoint, **settings)
            assert resumed.to_dict() == whole.to_dict()
    finally:
        pop.close()


def test_support_takes_the_split_independent_experiments_show_and_resumes_to_the_same_tree(tmp_path) -> None:
    from cc_agents.discovery.consensus import support_choice

    labels = np.array([[0, 0, 1, 1, 1, 1], [0, 0, 0, 1, 1, 1], [0, 1, 0, 1, 0, 1]])
    scores = np.array([0.95, 0.9, 0.5])
    voters = np.array([[1, 1, 1, 0, 0, 0], [0, 0, 0, 1, 1, 1], [0, 0, 1, 1, 1, 1], [0, 1, 0, 1, 0, 1]])
    assert support_choice(scores, labels, np.array([0.6, 0.5, 0.2, 0.9]), voters, 0.1) == 1
    # A voter's weight is its score: the best plan's split wins when its voter counts most ...
    assert support_choice(scores, labels, np.array([0.1, 0.1, 0.9, 0.0]), voters, 0.1) == 0
    # ... and a voter with a score <= 0 has no say; no voter with a say, no margin: the best plan.
    assert support_choice(scores, labels, np.array([-1.0, 0.0, 0.0, 0.0]), voters, 0.1) == 0
    assert support_choice(scores, labels, np.array([0.6, 0.5, 0.2, 0.9]), voters, 0.0) == 0
    # The candidates are those within the margin: the third split, however supported, is not one.
    assert support_choice(scores, labels, np.array([0.0, 0.0, 0.0, 1.0]), voters, 0.1) == 0
    with pytest.raises(ValueError, match="one score per voter"):
        support_choice(scores, labels, np.array([0.5]), voters, 0.1)
    factors = [{"mass": m, "size": s} for m in (0.1, 0.5) for s in (0.05, 0.08)] * 2
    settings = {**SMALL, "iterations": 2, "split_choice": "support", "consensus_margin": 0.2}
    pop = make_population("CausalSizeMass-v0", factors=factors, workers=1, **ON_MUJOCO)
    try:
        whole = discover(pop, levels=2, seed=1, progress=False, **settings)
        root = whole.nodes[""]
        assert whole.settings["split_choice"] == "support"
        best = max(h["best_so_far"] for h in root.score_history)
        assert best - 0.2 <= root.score <= best
        checkpoint = tmp_path / "support.json"
        with pytest.raises(_Interrupt):
            discover(pop, levels=2, seed=1, progress=_stop_after(1), checkpoint=checkpoint, **settings)
        running = json.loads(checkpoint.read_text())["running"]
        kept = [state["extra"]["scored"] for state in running]
        assert all(len(k["iterations"]) == len(k["scores"]) >= 1 for k in kept)
        assert all(set(k["iterations"]) == {0} for k in kept)  # stopped after the first iteration
        resumed = discover(pop, levels=2, seed=1, progress=False, checkpoint=checkpoint, **settings)
        assert resumed.to_dict() == whole.to_dict()
    finally:
        pop.close()


def test_crossing_charges_a_split_along_a_combination_of_factors_not_one_along_a_factor() -> None:
    from cc_agents.discovery.consensus import crossing, crossing_charge

    even = np.array([[0] * 10 + [1] * 10])
    others = np.array(
        [
            [0] * 10 + [1] * 10,  # the same split
            [1] * 10 + [0] * 10,  # the same, relabelled
            [0] * 14 + [1] * 6,  # nested: a higher threshold on the same factor
            [0, 1] * 10,  # independent
            [0] * 8 + [1] * 2 + [0] * 2 + [1] * 8,  # agrees on 16 of 20 envs
            [0] * 5 + [1] * 5 + [0] * 2 + [1] * 8,  # agrees on 13 of 20 envs
            [1] * 20,  # one side empty
        ]
    )
    # phi 0.6 and the smallest cell 2 of an expected 5; phi 3 / sqrt(91), a cell 2 of 3.5; the
    # correlation counts beyond the mean |phi| of independent splits of 20 envs.
    chance = np.sqrt(2 / (np.pi * 19))
    beyond = [(phi - chance) / (1 - chance) for phi in (0.6, 3 / np.sqrt(91))]
    expected = [0, 0, 0, 0, 4 * beyond[0] * 0.4, 4 * beyond[1] * (2 / 3.5), 0]
    assert np.allclose(crossing(even, others)[0], expected)
    # phi 0.2, about chance among 20 envs, is charged little; among 200 envs, phi 0.2 is not chance.
    slight = [0] * 6 + [1] * 4 + [0] * 4 + [1] * 6
    assert 0 < crossing(even, np.array([slight]))[0, 0] < 0.1
    assert crossing(np.repeat(even, 10, axis=1), np.repeat([slight], 10, axis=1))[0, 0] > 0.4
    with pytest.raises(ValueError, match="same envs"):
        crossing(even, others[:, :10])
    # Among two factors drawn independently for 40 envs, thresholds on either factor cross a
    # threshold on one factor little (nested, or independent up to chance) and one on their sum
    # much, on nearly every draw.
    rng = np.random.default_rng(0)
    charges = []
    for _ in range(50):
        mass, size = rng.uniform(size=(2, 40))
        voters = np.array([x > q for x in (mass, size) for q in (0.3, 0.5, 0.7)], dtype=int)
        one = (mass > np.median(mass)).astype(int)
        both = (mass + size > np.median(mass + size)).astype(int)
        charges.append(crossing_charge(np.array([one, both]), voters, np.ones(len(voters))))
    charges = np.array(charges)
    assert np.mean(charges[:, 1] > charges[:, 0]) >= 0.9
    assert charges[:, 1].mean() > 2 * charges[:, 0].mean()
    # Voters weigh by their scores clipped at 0; without a positive one, nothing is charged.
    assert np.allclose(crossing_charge(even, others, np.array([0, 0, 0, 0, 2.0, 0, -1])), expected[4])
    assert np.array_equal(crossing_charge(even, others, np.zeros(len(others))), [0.0])
    with pytest.raises(ValueError, match="one score per voter"):
        crossing_charge(even, others, np.ones(3))


@pytest.mark.slow
def test_the_crossing_charge_is_checkpointed_and_resumes_to_the_same_tree(tmp_path) -> None:
    from cc_agents.discovery.consensus import crossing_charge

    # Shape x size x mass, 8 envs: at seed 2 some of the root's first plans split a combination of
    # factors (light spheres) that the other first plans' splits cross, so the charge is not 0.
    factors = [
        {"mass": m, "size": s, "shape": shape}
        for m in (0.1, 0.5)
        for s in (0.05, 0.08)
        for shape in ("cube", "sphere")
    ]
    settings = {**SMALL, "iterations": 2, "crossing": 0.5}
    pop = make_population("CausalShapeSizeMass-v0", factors=factors, workers=1)
    try:
        with pytest.raises(ValueError, match="crossing"):
            discover(pop, crossing=-0.5)
        whole = discover(pop, levels=2, seed=2, progress=False, **settings)
        plain = discover(pop, levels=1, seed=2, progress=False, **{**settings, "crossing": 0.0})
        assert whole.settings["crossing"] == 0.5
        checkpoint = tmp_path / "crossing.json"
        with pytest.raises(_Interrupt):
            discover(pop, levels=2, seed=2, progress=_stop_after(1), checkpoint=checkpoint, **settings)
        running = json.loads(checkpoint.read_text())["running"]
        assert [state["path"] for state in running] == [""]
        # The voters are the root's first plans with their uncharged scores (the same seed: the
        # plans the run without the charge scored first), and each first plan loses 0.5 x its charge.
        voters = running[0]["extra"]["voters"]
        labels, scores = np.array(voters["labels"]), np.array(voters["scores"])
        assert len(scores) == SMALL["num_plans"] and scores.max() == pytest.approx(
            plain.nodes[""].score_history[0]["best"]
        )
        charge = crossing_charge(labels, labels, scores)
        assert charge.max() > 0.1
        first = whole.nodes[""].score_history[0]["best"]
        assert first == pytest.approx((scores - 0.5 * charge).max())
        assert first < scores.max() - 0.01
        resumed = discover(pop, levels=2, seed=2, progress=False, checkpoint=checkpoint, **settings)
        assert resumed.to_dict() == whole.to_dict()
        # Under shared_experiments the root, searching alone, is charged as before; the level's
        # plan is not: its best is the envs-weighted mean of the nodes' uncharged scores.
        shared = discover(pop, levels=2, seed=2, progress=False, **settings, shared_experiments=True)
        assert shared.nodes[""].score_history == whole.nodes[""].score_history
        level = [shared.nodes[p] for p in ("0", "1")]
        assert all(c.is_split for c in level) and np.array_equal(level[0].plan, level[1].plan)
        sizes = np.array([len(c.env_indices) for c in level])
        mean = float(np.array([c.score for c in level]) @ sizes / sizes.sum())
        assert mean == pytest.approx(level[0].score_history[-1]["best_so_far"])
    finally:
        pop.close()


@pytest.mark.slow
def test_rest_first_splits_by_what_the_rest_shows_without_a_search_then_searches_below(tmp_path) -> None:
    import gymnasium as gym

    from cc_agents import infer
    from cc_agents.downstream.planners import discovery_timesteps

    factors = [{"mass": m, "size": s} for m in (0.1, 0.5) for s in (0.05, 0.065, 0.08)] * 2
    settings = {**SMALL, "iterations": 2, "rest_first": True}
    pop = make_population("CausalSizeMass-v0", factors=factors, workers=1)
    try:
        with pytest.raises(ValueError, match="rest_first"):
            discover(pop, rest_first="yes")
        before = pop.simulated_steps
        tree = discover(pop, levels=2, seed=1, progress=False, **settings)
        assert discovery_timesteps(tree) == pop.simulated_steps - before
        root = tree.nodes[""]
        # The root holds the rest action (no search) and splits by the resting heights: by size.
        assert root.score_history == []
        assert np.array_equal(root.plan, np.broadcast_to(pop.rest_action, root.plan.shape))
        sizes = np.array([f["size"] for f in factors])
        assert factor_alignment(root.bits, factors)["size"] == 1.0
        assert len({tuple(sizes[root.bits == b]) for b in (0, 1)}) == 2
        # Below a split the rest shows, the nodes search experiments (and the rest is charged).
        children = [tree.nodes[p] for p in ("0", "1")]
        assert all(len(c.score_history) == settings["iterations"] for c in children)
        # The tree infers like any other: the rest plan codes an env by its size.
        for f, code in list(zip(factors, tree.codes))[:3]:
            env = gym.make("CausalSizeMass-v0", factors=f)
            assert infer(env, tree)[0] == code[0]
            env.close()
        checkpoint = tmp_path / "rest_first.json"
        with pytest.raises(_Interrupt):
            discover(pop, levels=2, seed=1, progress=_stop_after(1), checkpoint=checkpoint, **settings)
        resumed = discover(pop, levels=2, seed=1, progress=False, checkpoint=checkpoint, **settings)
        assert resumed.to_dict() == tree.to_dict()
    finally:
        pop.close()
    # Where the rest shows nothing (one size: every mass rests alike), the root searches as before.
    pop = make_population("CausalMass-v0", factors=MASSES[:4], workers=1)
    try:
        tree = discover(pop, levels=1, seed=1, progress=False, **settings)
        assert len(tree.nodes[""].score_history) == settings["iterations"]
    finally:
        pop.close()


def test_groups_beyond_chance_charges_what_the_rest_shows_only_beyond_random_splits() -> None:
    from types import SimpleNamespace

    from cc_agents.discovery.novelty import chance_silhouette, novelty_score
    from cc_envs.curiosity.scores import silhouette_score

    rng = np.random.default_rng(3)
    sizes = np.sort(rng.uniform(0.05, 0.10, 17))  # what the rest shows: sampled sizes
    rest = np.abs(sizes[:, None] - sizes[None, :])
    by_size = (np.arange(17) >= 9).astype(int)
    # Five envs that happen to be among the biggest: the rest's silhouette sees them somewhat.
    chance_five = np.zeros(17, dtype=int)
    chance_five[[9, 11, 13, 14, 16]] = 1
    q = chance_silhouette(rest, chance_five)
    assert q == chance_silhouette(rest, 1 - chance_five)  # deterministic, by split size only
    assert 0 < silhouette_score(rest, chance_five, 1) < 0.3

    # An experiment that splits either exactly (its own silhouette 1).
    def outcome(labels: np.ndarray) -> SimpleNamespace:
        d = (labels[:, None] != labels[None, :]).astype(float)
        return SimpleNamespace(labels=labels, distances=d, score=1.0)

    def charge(labels: np.ndarray, measure: str) -> float:
        return 1.0 - novelty_score(outcome(labels), [rest], 1.0, 4, measure)

    # The size split stays charged; the chance one is charged far less, and less than by "groups".
    assert charge(by_size, "groups_beyond_chance") > 0.4
    assert charge(by_size, "groups_beyond_chance") > 4 * charge(chance_five, "groups_beyond_chance")
    assert charge(chance_five, "groups_beyond_chance") < charge(chance_five, "groups") / 2
    assert charge(chance_five, "groups_beyond_chance") == pytest.approx(
        max(silhouette_score(rest, chance_five, 1) - q, 0) / (1 - q)
    )
    with pytest.raises(ValueError, match="groups_beyond_chance"):
        novelty_score(outcome(by_size), [rest], 1.0, 4, "by_chance")


@pytest.mark.slow
def test_shared_experiments_split_a_level_by_one_plan_and_resume_to_the_same_tree(tmp_path) -> None:
    from cc_agents.discovery import DiscoverySettings
    from cc_agents.downstream.planners import discovery_timesteps
    from cc_envs.curiosity import CausalCuriosity

    settings = {**SMALL, "iterations": 2, "shared_experiments": True}
    with pytest.raises(ValueError, match="shared_experiments"):
        DiscoverySettings(shared_experiments=True, split_choice="consensus")
    with pytest.raises(ValueError, match="shared_experiments"):
        DiscoverySettings(shared_experiments=1)
    factors = [{"mass": m, "size": s} for m in (0.1, 0.5) for s in (0.05, 0.08)] * 2
    pop = make_population("CausalSizeMass-v0", factors=factors, workers=1, **ON_MUJOCO)
    try:
        before = pop.simulated_steps
        tree = discover(pop, levels=2, seed=1, progress=False, **settings)
        assert discovery_timesteps(tree) == pop.simulated_steps - before
        root, children = tree.nodes[""], [tree.nodes[p] for p in ("0", "1")]
        assert len(root.score_history) == settings["iterations"]
        assert all(c.is_split for c in children)
        # One experiment for the level: both nodes hold the same plan and the same search, and each
        # node's bits are its own split under that plan.
        assert np.array_equal(children[0].plan, children[1].plan)
        assert children[0].score_history == children[1].score_history
        assert len(children[0].score_history) == settings["iterations"]
        for child in children:
            x = pop.rollout_features(
                child.plan, child.features, child.action_repeat, indices=child.env_indices
            )
            assert np.array_equal(CausalCuriosity().evaluate(x[0]).labels, child.bits)
        # The level's search maximised the envs-weighted mean of the nodes' scores.
        sizes = np.array([len(c.env_indices) for c in children])
        mean = float(np.array([c.score for c in children]) @ sizes / sizes.sum())
        assert mean == pytest.approx(children[0].score_history[-1]["best_so_far"])
        # Interrupted inside the level's search, a run resumes to the same tree.
        checkpoint = tmp_path / "shared.json"
        with pytest.raises(_Interrupt):
            discover(pop, levels=2, seed=1, progress=_stop_after(3), checkpoint=checkpoint, **settings)
        saved = json.loads(checkpoint.read_text())
        assert [state["path"] for state in saved["running"]] == ["level 1"]
        resumed = discover(pop, levels=2, seed=1, progress=False, checkpoint=checkpoint, **settings)
        assert resumed.to_dict() == tree.to_dict()
        assert json.loads(checkpoint.read_text())["running"] == []
    finally:
        pop.close()
    # A node that the level's plan cannot split (its envs are alike) searches on its own after it.
    factors = [{"mass": 0.1, "size": 0.05}] * 4 + [{"mass": m, "size": 0.08} for m in (0.3, 0.3, 0.5, 0.5)]
    pop = make_population("CausalSizeMass-v0", factors=factors, workers=1)
    try:
        before = pop.simulated_steps
        tree = discover(pop, levels=2, seed=1, progress=False, **settings)
        assert discovery_timesteps(tree) == pop.simulated_steps - before
        alike = next(n for n in tree.nodes.values() if n.level == 1 and set(n.env_indices) == {0, 1, 2, 3})
        other = next(n for n in tree.nodes.values() if n.level == 1 and n is not alike)
        assert other.is_split and len(other.score_history) == settings["iterations"]
        assert not alike.is_split and alike.score == -np.inf
        assert len(alike.score_history) == 2 * settings["iterations"]  # the level's search, then its own
        assert alike.score_history[: settings["iterations"]] == other.score_history
    finally:
        pop.close()


@pytest.mark.slow
def test_restarts_search_each_experiment_again_and_keep_the_best_plan(tmp_path) -> None:
    from cc_agents.discovery import DiscoverySettings
    from cc_agents.downstream.planners import discovery_timesteps

    with pytest.raises(ValueError, match="restarts"):
        DiscoverySettings(restarts=0)
    factors = [{"mass": m, "size": s} for m in (0.1, 0.5) for s in (0.05, 0.08)] * 2
    pop = make_population("CausalSizeMass-v0", factors=factors, workers=1, **ON_MUJOCO)
    n = SMALL["iterations"]
    try:
        # A node's own search (the root), then a level's shared search.
        for shared, levels in ((False, 1), (True, 2)):
            settings = {**SMALL, "shared_experiments": shared}
            once = discover(pop, levels=levels, seed=3, progress=False, **settings)
            before = pop.simulated_steps
            twice = discover(pop, levels=levels, seed=3, progress=False, **settings, restarts=2)
            assert discovery_timesteps(twice) == pop.simulated_steps - before
            searched = [node for node in twice.nodes.values() if node.score_history]
            assert len(searched) == (1 if levels == 1 else 3)
            assert all(len(node.score_history) in (2 * n, 4 * n) for node in searched)
            # The first search is the one restarts=1 runs; the node keeps the best plan of both.
            root, root_once = twice.nodes[""], once.nodes[""]
            assert root.score_history[:n] == root_once.score_history
            assert root.score == pytest.approx(max(h["best"] for h in root.score_history))
            assert root.score >= root_once.score
        # Interrupted in the level's second search, a run resumes to the same tree.
        again = {**settings, "restarts": 2, "checkpoint": tmp_path / "restarts.json"}
        with pytest.raises(_Interrupt):
            discover(pop, levels=2, seed=3, progress=_stop_after(2 * n + n + 1), **again)
        assert [s["path"] for s in json.loads((tmp_path / "restarts.json").read_text())["running"]] == [
            "level 1"
        ]
        resumed = discover(pop, levels=2, seed=3, progress=False, **again)
        assert resumed.to_dict() == twice.to_dict()
    finally:
        pop.close()
