"""One transfer run: train one agent on one setup with one seed, evaluate it zero-shot, save everything.

:func:`train_agent` writes into its output folder:

- ``config.json``: the run's settings, every default filled in (a resumed run must match it);
- ``tree.json``: the causally-curious agent's tree (discovered on the setup's experiment env over
  the training factors with the run's seed, unless one is given);
- ``model.zip``: the trained SB3 model (``PPO``, ``SAC`` or ``TQC`` by ``algo``; :func:`load_model`);
- ``curve.csv`` and ``curve.png``: every training episode (steps, return, length, success,
  factors) and the smoothed learning curve;
- ``zero_shot.json``: the evaluations on the test sets during and after training
  (:class:`~cc_agents.callbacks.ZeroShotEvalCallback`); ``factor_stats.json``: training episodes
  by factor set;
- ``result.json``: the summary (final zero-shot return and success per test set and factor set,
  the random policy's return on the training factors and on the zero-shot episodes, the learning
  curve in :data:`CURVE_BINS` spans, the codes, the wall time and steps/s);
- ``policy.gif``: an episode of the trained policy on the first test factor set;
- with ``adapt_from``: the same, for the source run's model fine-tuned on the test factors;
- ``logs/``: SB3's logger (``progress.csv``; TensorBoard events where ``tensorboard`` is installed),
  a new ``logs_resumed_<k>/`` for every resume.

While training, ``checkpoint.zip``, ``state.json`` and (with reward normalisation)
``vecnormalize.pkl`` are saved every ``checkpoint_freq`` steps and when the run is interrupted
(Ctrl-C, or any error); ``resume=True`` continues from them to the configured budget. A resumed run
is not bitwise the uninterrupted one (its sub-envs restart their episodes), but it counts every step
once.
"""

from __future__ import annotations

import csv
import io
import json
import os
import time
from concurrent.futures import Executor
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from cc_agents.context import SCHEDULES, factor_key
from cc_agents.discovery import ExperimentTree, discover
from cc_agents.io import save_atomic, write_atomic, write_json_atomic
from cc_agents.transfer.agents import (
    TRANSFER_CODES,
    check_agent,
    code_substitutes,
    make_agent_env,
    make_training_vec_env,
    training_sets,
)
from cc_agents.transfer.learners import OFF_POLICY, OffPolicySettings, check_algo, learner_class
from cc_agents.transfer.ppo import PPOSettings, ppo_preset
from cc_agents.transfer.setups import FactorSet, TransferSetup, get_setup
from cc_envs.checks import check_int

if TYPE_CHECKING:  # SB3 and torch load only when a run trains (the rl extra)
    from cc_agents.callbacks import FactorStatsCallback, ZeroShotEvalCallback

EVAL_SEED = 10_000
"""Reset seed of every zero-shot evaluation's first episode per factor set (then +1, +2, ...)."""
RANDOM_EPISODES = 20
"""Episodes of the random policy whose mean return ``result.json`` reports (``random_return``)."""
FILES = ("config.json", "model.zip", "curve.csv", "curve.png", "zero_shot.json", "result.json")
"""What a finished run's folder always holds (plus ``tree.json`` for the causal agent)."""
VECNORMALIZE_FILE = "vecnormalize.pkl"
"""A checkpoint's reward-normalisation statistics (``VecNormalize.save``)."""
REPLAY_BUFFER_FILE = "replay_buffer.pkl"
"""An off-policy run's checkpointed replay buffer (``save_replay_buffer``)."""
LEGACY_VECNORMALIZE_FILE = "reward_norm.pkl"
"""The same statistics as checkpoints written before :data:`VECNORMALIZE_FILE` name them (still read)."""


@dataclass(frozen=True)
class TransferConfig:
    """The settings of one run; None fields take the setup's defaults (:meth:`resolve`)."""

    setup: str
    """A name of :data:`~cc_agents.transfer.setups.SETUPS`."""
    agent: str
    """One of :data:`~cc_agents.transfer.agents.AGENTS`."""
    seed: int = 0
    """Seeds PPO, the sub-envs' resets and the tree's discovery."""
    timesteps: int | None = None
    ppo: PPOSettings | None = None
    """PPO's settings (default: the setup's preset); for ``algo="ppo"`` only."""
    algo: str = "ppo"
    """The learner (:data:`~cc_agents.transfer.learners.ALGOS`): ``ppo``, ``sac`` or ``tqc``."""
    off_policy: OffPolicySettings | None = None
    """SAC's or TQC's settings (default: :class:`OffPolicySettings`' own); for those only."""
    schedule: str = "round_robin"
    eval_freq: int | None = None
    """Zero-shot evaluation every this many steps (default: a tenth of the budget)."""
    eval_episodes: int | None = None
    checkpoint_freq: int = 20_000
    tree: str | None = None
    """A saved tree for the causal agent (default: discover one)."""
    video: bool = True
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    """``gym.make`` kwargs over the setup's, e.g. ``{"reward": "shaped"}`` on the TriFinger tasks."""
    code: str = "binary"
    """The causal agent's z: ``binary`` (the paper's bits), ``graded``, ``both`` or the ``shuffled``
    control (:data:`~cc_agents.transfer.agents.TRANSFER_CODES`)."""
    goal_curriculum: tuple[float, float, int] | None = None
    """``(start, end, steps)``: train on goals within ``start`` m of the block's start, growing to
    ``end`` m over ``steps`` env steps (:class:`~cc_agents.callbacks.GoalDistanceCurriculum`; the
    TriFinger goal tasks only); evaluations keep the task's own goals."""
    eval_training: bool = False
    """Also evaluate on the training factor sets (the set :data:`TRAINING_SET` of ``zero_shot.json``,
    recorded like the test sets): the training success that tells whether the task was learnt."""
    adapt_from: str | None = None
    """A finished run folder of the same setup and agent: fine-tune its model on every test factor
    set (the Specialist's training sets) instead of training from scratch -- the paper's adaptation
    curves. The causal agent keeps the source run's tree."""

    def resolve(self) -> TransferConfig:
        """Every default filled in, every value checked (``ValueError`` naming the bad one)."""
        setup = get_setup(self.setup)
        check_agent(self.agent)
        if self.schedule not in SCHEDULES:
            raise ValueError(f"unknown schedule {self.schedule!r}; choose one of {SCHEDULES}")
        timesteps = setup.timesteps if self.timesteps is None else self.timesteps
        timesteps = check_int("timesteps", timesteps, 1)
        check_int("checkpoint_freq", self.checkpoint_freq, 1)
        if self.tree is not None and self.agent != "causal":
            raise ValueError(f"--tree is for the causal agent, not {self.agent!r}")
        if self.code not in TRANSFER_CODES:
            raise ValueError(f"unknown code {self.code!r}; choose one of {TRANSFER_CODES}")
        if self.code != "binary" and self.agent != "causal":
            raise ValueError(f"--code is for the causal agent, not {self.agent!r}")
        if self.adapt_from is not None and self.tree is not None:
            raise ValueError("an adaptation run takes the tree of the run it adapts (adapt_from), not --tree")
        curriculum = None
        if self.goal_curriculum is not None:
            from cc_agents.callbacks import check_goal_curriculum  # SB3: a curriculum trains with it

            if len(self.goal_curriculum) != 3:
                raise ValueError(f"goal_curriculum is (start, end, steps), got {self.goal_curriculum!r}")
            curriculum = check_goal_curriculum(*self.goal_curriculum)
        off_policy = check_algo(self.algo) in OFF_POLICY
        if off_policy and self.ppo is not None:
            raise ValueError(f"PPO settings (--preset, --ppo) are for algo 'ppo', not {self.algo!r}")
        if not off_policy and self.off_policy is not None:
            raise ValueError(f"off-policy settings (--off-policy) are for {OFF_POLICY}, not 'ppo'")
        return TransferConfig(
            setup=self.setup,
            agent=self.agent,
            seed=int(self.seed),
            timesteps=timesteps,
            ppo=None if off_policy else self.ppo or ppo_preset(setup.ppo_preset),
            algo=self.algo,
            off_policy=(self.off_policy or OffPolicySettings()) if off_policy else None,
            schedule=self.schedule,
            eval_freq=self.eval_freq or max(1, timesteps // 10),
            eval_episodes=self.eval_episodes or setup.eval_episodes,
            checkpoint_freq=self.checkpoint_freq,
            tree=self.tree,
            video=self.video,
            env_kwargs=dict(self.env_kwargs),
            code=self.code,
            adapt_from=self.adapt_from,
            goal_curriculum=curriculum,
            eval_training=bool(self.eval_training),
        )

    def to_dict(self) -> dict[str, Any]:
        out = asdict(self)
        out["ppo"] = None if self.ppo is None else self.ppo.to_dict()
        out["off_policy"] = None if self.off_policy is None else self.off_policy.to_dict()
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TransferConfig:
        data = dict(data)
        if data.get("ppo") is not None:
            data["ppo"] = PPOSettings.from_dict(data["ppo"])
        if data.get("off_policy") is not None:
            data["off_policy"] = OffPolicySettings.from_dict(data["off_policy"])
        if data.get("goal_curriculum") is not None:
            data["goal_curriculum"] = tuple(data["goal_curriculum"])
        return cls(**data)


TRAINING_SET = "training"
"""The name of the training factor sets among the evaluated sets (``TransferConfig.eval_training``)."""


def evaluation_sets(setup: TransferSetup, training: bool = False) -> dict[str, tuple[FactorSet, ...]]:
    """The sets a run evaluates: the setup's test sets, after :data:`TRAINING_SET` (its training
    factor sets) where ``training``."""
    if TRAINING_SET in setup.test:
        raise ValueError(f"setup {setup.name!r} names a test set {TRAINING_SET!r}")
    return {**({TRAINING_SET: setup.train} if training else {}), **setup.test}


def setup_tree(
    setup: TransferSetup, seed: int, progress: bool = True, executor: Executor | None = None
) -> ExperimentTree:
    """Discover the setup's tree: its experiment env over the training factors, ``setup.levels`` deep,
    with the default curiosity and settings, on the setup's simulator (``env_kwargs``), its rollouts
    on ``executor`` where given (the same tree). (With the paper's score the 10 training masses of
    TransferMass split non-monotonically, 0,0,1,1,0,0,1,1,1,1.)"""
    from cc_envs import make_population

    # The tree is discovered on the task's simulator: its codes describe that simulator's physics.
    simulator = {k: v for k, v in setup.env_kwargs.items() if k == "simulator"}
    population = make_population(
        setup.experiment_env_id, factors=[dict(f) for f in setup.train], executor=executor, **simulator
    )
    try:
        return discover(
            population,
            levels=setup.levels,
            seed=seed,
            progress=progress,
        )
    finally:
        population.close()


def random_returns(setup: TransferSetup, episodes: list[tuple[FactorSet, int]], seed: int) -> list[float]:
    """Returns of uniformly random actions (drawn from ``seed``), one per ``(factors, reset seed)``."""
    env = make_agent_env(setup, "generalist")
    env.action_space.seed(seed)
    try:
        totals = []
        for factors, reset_seed in episodes:
            env.reset(seed=reset_seed, options={"factors": dict(factors)})
            total, done = 0.0, False
            while not done:
                _, reward, terminated, truncated, _ = env.step(env.action_space.sample())
                total, done = total + float(reward), terminated or truncated
            totals.append(total)
    finally:
        env.close()
    return totals


def random_baselines(setup: TransferSetup, agent: str, eval_episodes: int, seed: int) -> dict[str, Any]:
    """The random policy's mean return on ``agent``'s training factors (:data:`RANDOM_EPISODES`
    episodes, set e mod n with reset seed ``seed + e``) and on every test set, on exactly the
    zero-shot evaluation's episodes (the same factors and reset seeds)."""
    sets = training_sets(setup, agent)
    train = [(sets[e % len(sets)], seed + e) for e in range(RANDOM_EPISODES)]
    out: dict[str, Any] = {"train": float(np.mean(random_returns(setup, train, seed)))}
    for name, test in setup.test.items():
        episodes = [(f, EVAL_SEED + e) for f in test for e in range(eval_episodes)]
        out[name] = float(np.mean(random_returns(setup, episodes, seed)))
    return out


def _random_fields(baselines: dict[str, Any]) -> dict[str, Any]:
    return {"random_return": baselines.pop("train"), "random_zero_shot": baselines}


def _adaptation_source(config: TransferConfig) -> Path:
    """The finished run an adaptation starts from, checked to be of the same setup and agent."""
    source = Path(str(config.adapt_from))
    if not (source / "model.zip").is_file():
        raise FileNotFoundError(f"no model to adapt at {source / 'model.zip'}")
    trained = TransferConfig.from_dict(json.loads((source / "config.json").read_text()))
    if (trained.setup, trained.agent) != (config.setup, config.agent):
        raise ValueError(
            f"{source} holds a {trained.agent} run on {trained.setup}; cannot adapt it as {config.agent} "
            f"on {config.setup}"
        )
    return source


def load_model(out: str | os.PathLike, name: str = "model.zip") -> Any:
    """The model saved in a run folder, by the learner its ``config.json`` names (PPO for runs
    written before the choice existed); ``FileNotFoundError`` naming the path if there is none."""
    path = Path(out) / name
    if not path.is_file():
        raise FileNotFoundError(f"no model at {path}: train one with `causal-curiosity transfer --out {out}`")
    config = Path(out) / "config.json"
    algo = json.loads(config.read_text()).get("algo", "ppo") if config.is_file() else "ppo"
    return learner_class(algo).load(path, device="cpu")


def _log_formats() -> list[str]:
    """SB3 logger outputs: CSV, and TensorBoard where it is installed."""
    try:
        import tensorboard  # noqa: F401
    except ImportError:
        return ["csv"]
    return ["csv", "tensorboard"]


def _log_folder(out: Path, resume: bool) -> Path:
    """``logs/``, and for every resume a new ``logs_resumed_<k>/`` (SB3's CSV writer truncates)."""
    if not resume:
        return out / "logs"
    k = 1
    while (out / f"logs_resumed_{k}").exists():
        k += 1
    return out / f"logs_resumed_{k}"


def _save_model(model: Any, path: Path) -> None:
    buffer = io.BytesIO()
    model.save(buffer)
    write_atomic(path, buffer.getvalue())


def _curve_rows(episodes: dict[str, list[dict[str, Any]]]) -> list[dict[str, Any]]:
    rows = [{**e, "factors": key} for key, runs in episodes.items() for e in runs]
    return sorted(rows, key=lambda r: r["timesteps"])


def _write_curve(out: Path, episodes: dict[str, list[dict[str, Any]]], title: str) -> list[dict[str, Any]]:
    from cc_agents.plots import plot_learning_curves

    rows = _curve_rows(episodes)
    text = io.StringIO()
    writer = csv.DictWriter(text, ["timesteps", "return", "length", "success", "factors"])
    writer.writeheader()
    writer.writerows(rows)
    write_atomic(out / "curve.csv", text.getvalue())
    steps = np.array([r["timesteps"] for r in rows])
    returns = np.array([r["return"] for r in rows])
    plot_learning_curves({"training": (steps, returns)}, out / "curve.png", title=title)
    return rows


CURVE_BINS = 50
"""``result.json``'s ``curve``: the training returns averaged in this many equal spans of steps."""


def binned_curve(rows: list[dict[str, Any]], total: int, bins: int = CURVE_BINS) -> dict[str, list[float]]:
    """Mean return of the episodes that ended in each of ``bins`` equal spans of the training steps
    (``steps``: each span's end; spans without an episode are left out)."""
    edges = np.linspace(0, max(total, 1), bins + 1)
    steps = np.array([r["timesteps"] for r in rows], float)
    returns = np.array([r["return"] for r in rows], float)
    which = np.clip(np.searchsorted(edges, steps, side="left") - 1, 0, bins - 1)
    out: dict[str, list[float]] = {"steps": [], "returns": []}
    for b in range(bins):
        mask = which == b
        if mask.any():
            out["steps"].append(float(edges[b + 1]))
            out["returns"].append(float(returns[mask].mean()))
    return out


def _mean_reported(values: list[Any]) -> float | None:
    """Mean of the values the env reported (not None), None if it reported none."""
    reported = [float(v) for v in values if v is not None]
    return float(np.mean(reported)) if reported else None


def summarise(evaluation: dict[str, Any]) -> dict[str, Any]:
    """Per test set of one zero-shot evaluation: mean return, success rate, mean final goal
    distance (m; None where the env reports none), and the same per factor set, with its factors
    and, where the setup keeps them, the episodes' outcomes (``outcome_keys``)."""

    def summary(rows: list[dict[str, Any]]) -> dict[str, Any]:
        return {
            "mean_return": float(np.mean([r for row in rows for r in row["returns"]])),
            "success_rate": _mean_reported([s for row in rows for s in row["successes"]]),
            "goal_distance": _mean_reported([d for row in rows for d in row.get("goal_distances", [])]),
        }

    return {
        name: {
            **summary(rows),
            "per_factors": {factor_key(row["factors"]): _per_factors(row, summary) for row in rows},
        }
        for name, rows in evaluation["sets"].items()
    }


def _per_factors(row: dict[str, Any], summary: Any) -> dict[str, Any]:
    out = summary([row])
    if "outcomes" in row:
        out |= {"factors": row["factors"], "outcomes": row["outcomes"]}
    return out


def train_agent(
    config: TransferConfig,
    out: str | os.PathLike,
    resume: bool = False,
    progress: bool = True,
    executor: Executor | None = None,
) -> dict[str, Any]:
    """Train, evaluate and save one run (see the module doc); returns ``result.json``'s content.

    ``executor`` (a :class:`concurrent.futures.Executor`: Ray, Dask, a process pool) runs the
    causal agent's discovery rollouts and the zero-shot evaluations' episodes; the results are the
    same as without it. Training itself stays on this machine's sub-env processes.

    Raises
    ------
    ValueError
        For bad settings, an out folder that holds another run (without ``resume``), or a resume
        whose settings differ from the saved ones.
    FileNotFoundError
        For ``resume`` without a checkpoint, or a ``tree`` path that does not exist.
    KeyboardInterrupt
        Re-raised after saving the checkpoint when the run is interrupted.
    """
    return TransferRun(config, out, resume=resume, progress=progress, executor=executor).run()


class TransferRun:
    """One run of :func:`train_agent`, its state on ``self`` as SB3 keeps a learner's.

    :meth:`run` checks the out folder (:meth:`claim_folder`), gets the causal agent's tree
    (:meth:`get_tree`), builds the training and evaluation envs (:meth:`make_envs`), the model and
    its callbacks (:meth:`make_model`, :meth:`make_callbacks`), trains (:meth:`learn`, which saves
    a checkpoint on any interruption) and finishes (curve, final evaluation, ``result.json``,
    video). Checkpoints use SB3's own serialisation (``save``/``load``, ``save_replay_buffer``,
    ``VecNormalize.save``/``load``), written atomically.
    """

    CHECKPOINT_FILES = (
        "checkpoint.zip",
        "state.json",
        VECNORMALIZE_FILE,
        LEGACY_VECNORMALIZE_FILE,
        REPLAY_BUFFER_FILE,
    )
    """What a running (or interrupted) run keeps beside the finished run's files, removed at its end."""

    def __init__(
        self,
        config: TransferConfig,
        out: str | os.PathLike,
        resume: bool = False,
        progress: bool = True,
        executor: Executor | None = None,
    ) -> None:
        self.config = config.resolve()
        base = get_setup(self.config.setup)
        self.setup = replace(base, env_kwargs={**base.env_kwargs, **self.config.env_kwargs})
        self.out, self.resume, self.progress, self.executor = Path(out), resume, progress, executor
        assert self.config.timesteps is not None  # resolved
        learning = self.config.off_policy if self.config.algo in OFF_POLICY else self.config.ppo
        assert learning is not None  # resolved
        self.learning: PPOSettings | OffPolicySettings = learning
        """The learner's settings (n_envs, gamma, normalize_reward and its SB3 kwargs)."""
        self.source = None if self.config.adapt_from is None else _adaptation_source(self.config)
        self.coding: dict[str, Any] = {
            "code": self.config.code,
            "substitutes": code_substitutes(self.setup, self.config.code, self.config.seed),
        }
        self.tree: ExperimentTree | None = None
        self.venv: Any = None
        self.eval_env: Any = None
        self.model: Any = None
        self.state: dict[str, Any] = {"episodes": {}, "evaluations": [], "wall_s": 0.0}
        self._start = 0.0

    # -- the steps -------------------------------------------------------------------------------
    def run(self) -> dict[str, Any]:
        """Every step of the run; returns ``result.json``'s content."""
        import torch

        self.claim_folder()
        self.tree = self.get_tree()
        torch.set_num_threads(1)
        self.make_envs()
        try:
            self.make_model()
            callbacks = self.make_callbacks()
            self.learn(callbacks)
            wall = self.state["wall_s"] + time.perf_counter() - self._start
            _save_model(self.model, self.out / "model.zip")
            result = _finish(
                self.config,
                self.setup,
                self.out,
                self.model,
                self._stats,
                self._zero_shot,
                self.eval_env,
                self.tree,
                wall,
                self.coding,
            )
        finally:
            self.venv.close()
            self.eval_env.close()
        for name in self.CHECKPOINT_FILES:
            (self.out / name).unlink(missing_ok=True)
        return result

    def claim_folder(self) -> None:
        """Check that the out folder holds nothing (or, resuming, this run) and write ``config.json``."""
        saved_config = self.out / "config.json"
        if self.resume:
            if not (self.out / "checkpoint.zip").is_file():
                raise FileNotFoundError(f"nothing to resume in {self.out}: no checkpoint.zip")
            saved = TransferConfig.from_dict(json.loads(saved_config.read_text()))
            if saved != self.config:
                raise ValueError(
                    f"{self.out} holds a run with other settings ({saved.to_dict()}); cannot resume it"
                )
        elif saved_config.exists():
            raise ValueError(
                f"{self.out} already holds a run: pass resume=True (--resume) or another out folder"
            )
        write_json_atomic(saved_config, self.config.to_dict())

    def get_tree(self) -> ExperimentTree | None:
        """The causal agent's tree (None for the others): the run's own when resuming, the source
        run's when adapting, the given one, or one discovered with the run's seed; saved in the run."""
        config = self.config
        if config.agent != "causal":
            return None
        if self.resume:
            return ExperimentTree.load(self.out / "tree.json")
        if self.source is not None:
            tree = ExperimentTree.load(self.source / "tree.json")
        elif config.tree is not None:
            if not Path(config.tree).is_file():
                raise FileNotFoundError(f"no tree at {config.tree}")
            tree = ExperimentTree.load(config.tree)
        else:
            tree = setup_tree(self.setup, config.seed, progress=self.progress, executor=self.executor)
        tree.save(self.out / "tree.json")
        return tree

    def make_envs(self) -> None:
        """The training sub-envs (reward-normalised where the preset says, with the statistics of the
        checkpoint when resuming) and the zero-shot evaluation env."""
        config, ppo = self.config, self.learning
        sets = self.setup.specialist_train if self.source is not None else None
        venv = make_training_vec_env(
            self.setup,
            config.agent,
            self.tree,
            ppo.n_envs,
            config.seed,
            config.schedule,
            sets,
            **self.coding,
        )
        if ppo.normalize_reward:
            from stable_baselines3.common.vec_env import VecNormalize

            saved = self._saved_vecnormalize() if self.resume else None
            if saved is not None:
                venv = VecNormalize.load(str(saved), venv)
            else:
                venv = VecNormalize(venv, norm_obs=False, norm_reward=True, gamma=ppo.gamma)
        self.venv = venv
        self.eval_env = make_agent_env(self.setup, config.agent, self.tree, **self.coding)

    def make_model(self) -> None:
        """The learner from the checkpoint (resuming; an off-policy one with its replay buffer),
        from the source run's model (adapting) or new."""
        from stable_baselines3.common.logger import configure

        config = self.config
        learner = learner_class(config.algo)
        if self.resume:
            self.model = learner.load(self.out / "checkpoint.zip", env=self.venv, device="cpu")
            if config.algo in OFF_POLICY:
                self.model.load_replay_buffer(self.out / REPLAY_BUFFER_FILE)
            self.state = json.loads((self.out / "state.json").read_text())
        elif self.source is not None:
            self.model = learner.load(self.source / "model.zip", env=self.venv, device="cpu")
            self.model.set_random_seed(config.seed)
        else:
            learning = self.learning
            if isinstance(learning, OffPolicySettings):
                kwargs = learning.sb3_kwargs(config.algo)
            else:
                kwargs = learning.sb3_kwargs()
            self.model = learner("MlpPolicy", self.venv, seed=config.seed, device="cpu", verbose=0, **kwargs)
        self.model.set_logger(configure(str(_log_folder(self.out, self.resume)), _log_formats()))

    def make_callbacks(self) -> list[Any]:
        """The per-factor statistics, the zero-shot evaluation (both carrying a resumed run's
        records), the periodic checkpoint, the goal-distance curriculum where configured and, with
        ``progress``, the progress bar, in that order."""
        from cc_agents.callbacks import (
            FactorStatsCallback,
            GoalDistanceCurriculum,
            PeriodicCheckpoint,
            ReturnProgressBar,
            ZeroShotEvalCallback,
        )

        config = self.config
        assert config.eval_freq is not None and config.eval_episodes is not None and config.timesteps
        stats = FactorStatsCallback(log_path=self.out)
        stats.episodes = self.state["episodes"]
        zero_shot = ZeroShotEvalCallback(
            self.eval_env,
            evaluation_sets(self.setup, config.eval_training),
            eval_every_timesteps=config.eval_freq,
            n_episodes=config.eval_episodes,
            seed=EVAL_SEED,
            log_path=self.out,
            info_keys=self.setup.outcome_keys,
            executor=self.executor,
        )
        zero_shot.evaluations = self.state["evaluations"]
        self._stats, self._zero_shot = stats, zero_shot
        callbacks: list[Any] = [
            stats,
            zero_shot,
            PeriodicCheckpoint(config.checkpoint_freq, self.save_checkpoint),
        ]
        if config.goal_curriculum is not None:
            callbacks.append(GoalDistanceCurriculum(*config.goal_curriculum))
        if self.progress:
            callbacks.append(
                ReturnProgressBar(config.timesteps, description=f"{config.agent} {config.setup}")
            )
        return callbacks

    def learn(self, callbacks: list[Any]) -> None:
        """Train to the budget; on any interruption save a checkpoint first, then re-raise."""
        assert self.config.timesteps is not None
        self._start = time.perf_counter()
        remaining = self.config.timesteps - (self.model.num_timesteps if self.resume else 0)
        try:
            if remaining > 0:
                self.model.learn(remaining, callback=callbacks, reset_num_timesteps=not self.resume)
        except BaseException:
            self.save_checkpoint()
            raise

    def save_checkpoint(self, model: Any = None) -> None:
        """The model (``checkpoint.zip``), the reward normalisation's running statistics
        (``vecnormalize.pkl``: ``VecNormalize.save``, without the sub-envs) and the callbacks' records
        with the wall time so far (``state.json``), each written atomically."""
        model = self.model if model is None else model
        _save_model(model, self.out / "checkpoint.zip")
        if self.config.algo in OFF_POLICY:
            save_atomic(self.out / REPLAY_BUFFER_FILE, model.save_replay_buffer)
        if self.learning.normalize_reward:
            save_atomic(self.out / VECNORMALIZE_FILE, self.venv.save)
            (self.out / LEGACY_VECNORMALIZE_FILE).unlink(missing_ok=True)
        wall = self.state["wall_s"] + time.perf_counter() - self._start
        write_json_atomic(
            self.out / "state.json",
            {"episodes": self._stats.episodes, "evaluations": self._zero_shot.evaluations, "wall_s": wall},
        )

    def _saved_vecnormalize(self) -> Path | None:
        """The checkpoint's normalisation statistics: ``vecnormalize.pkl``, or the
        ``reward_norm.pkl`` that runs before SB3's ``VecNormalize.save`` wrote (the same pickle)."""
        for name in (VECNORMALIZE_FILE, LEGACY_VECNORMALIZE_FILE):
            if (self.out / name).is_file():
                return self.out / name
        return None


def _finish(
    config: TransferConfig,
    setup: TransferSetup,
    out: Path,
    model: Any,
    stats: FactorStatsCallback,
    zero_shot: ZeroShotEvalCallback,
    eval_env: Any,
    tree: ExperimentTree | None,
    wall: float,
    coding: dict[str, Any],
) -> dict[str, Any]:
    """Curve, final evaluation, summary and video of a trained run; writes ``result.json``."""
    rows = _write_curve(out, stats.episodes, f"{config.agent} on {setup.env_id}, seed {config.seed}")
    final = next((e for e in reversed(zero_shot.evaluations) if e["final"]), None)
    if final is None:  # the budget was spent before this (resumed) run's last step
        zero_shot.init_callback(model)
        final = zero_shot.evaluate(final=True)
    result: dict[str, Any] = {
        "config": config.to_dict(),
        "env_id": setup.env_id,
        "timesteps": int(model.num_timesteps),
        "wall_s": wall,
        "steps_per_s": model.num_timesteps / wall if wall > 0 else None,
        "episodes": len(rows),
        "final_training_return": float(np.mean([r["return"] for r in rows[-20:]])) if rows else None,
        "curve": binned_curve(rows, int(model.num_timesteps)),
        **_random_fields(random_baselines(setup, config.agent, int(config.eval_episodes or 1), config.seed)),
        "zero_shot": summarise(final),
    }
    if tree is not None:
        code_of = eval_env.code_of
        sets = {name: list(s) for name, s in setup.test.items()} | {"train": list(setup.train)}
        result["codes"] = {
            name: {factor_key(f): code_of(dict(f)).tolist() for f in s} for name, s in sets.items()
        }
        if config.code != "binary":  # what the policy saw: the graded part of z (shuffled or not)
            z_of = eval_env.z_of
            result["z"] = {
                name: {factor_key(f): z_of(dict(f)).tolist() for f in s} for name, s in sets.items()
            }
    if config.video:
        from cc_agents.plots import record_policy

        first = next(iter(setup.test.values()))[0]
        video_env = make_agent_env(
            setup, config.agent, tree, render_mode="rgb_array", render_width=240, render_height=180, **coding
        )
        try:
            _, result["video_return"] = record_policy(
                model, video_env, first, out / "policy.gif", every=setup.video_every
            )
        finally:
            video_env.close()
    write_json_atomic(out / "result.json", result)
    return result
