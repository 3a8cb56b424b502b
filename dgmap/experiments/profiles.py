"""The kit's three profiles: one frozen :class:`Profile` per name, a field per stage.

* ``smoke``: tests and CI, seconds to minutes.
* ``cpu``: a full, honest run on a 2-core machine, in hours. The defaults serve this user.
* ``paper``: the paper's scale (a GPU for training, Ray for data and benchmark).

Notebooks take a ``profile`` parameter and read their stage's settings from ``get(profile)``;
any single value can still be overridden from the notebook's parameters cell. Paths (data,
runs, checkpoints, manifest) are notebook parameters, not settings.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from dgmap.data.collect import CollectProfile
from dgmap.errors import DgmapError
from dgmap.experiments.ablations import DEFAULT
from dgmap.experiments.baselines import BCConfig
from dgmap.experiments.benchmark import KIT, shipped_checkpoints  # noqa: F401 (imported from here too)
from dgmap.experiments.dagger import DAggerConfig
from dgmap.models.distil import DistilConfig
from dgmap.models.ql import QLConfig
from dgmap.models.train import ModelConfig, TrainConfig

PROFILES = ("smoke", "cpu", "paper")


def check(profile: str) -> str:
    """``profile`` itself, or a DgmapError naming the profiles there are."""
    if profile not in PROFILES:
        raise DgmapError(f"unknown profile {profile!r}: expected one of {', '.join(PROFILES)}")
    return profile


@dataclass(frozen=True)
class TrainProfile:
    """The two diffusion models (notebook 02, ``dgmap train``)."""

    single: TrainConfig
    dual: TrainConfig
    student: DistilConfig = DistilConfig()
    """The single-arm model's one-step student, distilled from it after training
    (:mod:`dgmap.models.distil`)."""

    def config(self, model: str) -> TrainConfig:
        """The training run of ``model`` single|dual."""
        if model not in ("single", "dual"):
            raise DgmapError(f"unknown model {model!r}: expected single or dual")
        return getattr(self, model)


@dataclass(frozen=True)
class QLProfile:
    """The DiffusionQL versions of the two models (notebook 08, ``dgmap train --model *-ql``)."""

    single: QLConfig
    dual: QLConfig
    tasks_per_cell: int = 0
    """Table 5's tasks: the first this many of each (arms, difficulty) cell of notebook 04's
    task set (the same files; 0: all of them)."""
    pool: int = 25
    """Samples the QL actor draws per arm and per Repair request, of which the critic keeps the
    best B (the paper: 50 of which 10; here 5 x the default B = 5)."""
    pickplace_trials: int = 0
    """Trials of the pick-and-place variant (0: notebook 07's)."""
    grid_tasks: int = 0
    """The two cells of Table 5's grid that are not its columns (BC actors with the critic's
    pick, QL actors with the first B) on only the first this many of its tasks (0: all of them,
    as the comparisons need; smoke: a budget)."""

    def config(self, model: str) -> QLConfig:
        if model not in ("single", "dual"):
            raise DgmapError(f"unknown model {model!r}: expected single or dual")
        return getattr(self, model)


@dataclass(frozen=True)
class BaselineProfile:
    """Ha et al.'s baselines (notebook 04_baselines, ``dgmap train --model baseline-*``): the behaviour
    clone (round 0) and the DAgger rounds after it (:mod:`dgmap.experiments.dagger`)."""

    ld: BCConfig
    ed: BCConfig
    ld_dagger: DAggerConfig = DAggerConfig(rounds=0)
    ed_dagger: DAggerConfig = DAggerConfig(rounds=0)

    def config(self, model: str) -> BCConfig:
        """The clone of ``model`` baseline-ld|baseline-ed (a ``-bc`` suffix: the same)."""
        model = _baseline_name(model)
        return self.ld if model == "baseline-ld" else self.ed

    def dagger(self, model: str) -> DAggerConfig:
        """The DAgger rounds of ``model`` baseline-ld|baseline-ed."""
        model = _baseline_name(model)
        return self.ld_dagger if model == "baseline-ld" else self.ed_dagger


def _baseline_name(model: str) -> str:
    name = model.removesuffix("-bc")
    if name not in ("baseline-ld", "baseline-ed"):
        raise DgmapError(f"unknown baseline {model!r}: expected baseline-ld or baseline-ed "
                         "(or their clones, baseline-ld-bc and baseline-ed-bc)")
    return name


@dataclass(frozen=True)
class EvaluationProfile:
    """How notebook 02 judges the trained models."""

    eval_tasks: int
    """Held-out single-arm tasks the single-arm model reaches alone, in closed loop."""
    conflict_states: int
    """Dual-arm conflict states on which the two models' collision rates are compared."""
    samples: int = 10
    """B: candidates per call."""
    denoise_steps: int = 10
    """DDIM steps."""


@dataclass(frozen=True)
class BenchmarkProfile:
    """The 3-8 arm benchmark (notebook 04); its world's step limit also holds for the ablations."""

    arms: tuple[int, ...]
    tasks_per_cell: int
    """Tasks per (arm count, difficulty); 34 gives 102 per arm count."""
    planners: tuple[str, ...]
    workers: int
    backend: str = "process"
    birrt_arms: tuple[int, ...] = (3, 4)
    birrt_tasks_per_cell: int = 1
    max_steps: int = 400


CALL_NODES = 150
"""Search nodes per planning call of every row of notebooks 05 and 09 (``SearchConfig.max_nodes``,
with no cap in seconds). Calibrated on the rows' old caps in seconds: with Repair drawing from
the single-arm model (the row that searches longest) a call expanded 11 nodes a second and its
10-s cap came at 110-171 nodes; the default's calls expand 1-2 (docs/planner.md, "Budgets in
nodes")."""
EPISODE_NODES = 1000
"""Search nodes per episode of those rows (:func:`dgmap.planner.run_episode`'s ``node_budget``),
the old 120 s of planning per episode at that pace being about 1400: a node costs the most in
the paper-as-written row (DDPM-100 Repairs), so the budget is kept below the seconds' equal."""


@dataclass(frozen=True)
class AblationProfile:
    """The ablations (notebook 05): hard tasks at a few arm counts, one setting changed at a time."""

    arms: tuple[int, ...] = (6, 8)
    tasks: int = 2
    """Hard tasks per arm count for each setting."""
    settings: tuple[str, ...] | None = None
    """Names of the settings to run (``dgmap.experiments.ablations.SETTINGS``); None: all of them."""
    costly: tuple[str, ...] = ()
    """Settings run on only the first ``costly_tasks`` of the tasks per arm count (same tasks,
    same seeds: a prefix of the set), for a budget."""
    costly_tasks: int | None = None
    options: tuple[tuple[str, object], ...] = (("max_nodes", CALL_NODES),)
    """Planner settings of every DG-MAP setting here: the per-call budget in nodes."""
    episode_nodes: int | None = EPISODE_NODES
    """Search nodes per episode of every setting (the same on a busy machine as on an idle one)."""


@dataclass(frozen=True)
class PickPlaceProfile:
    """The 4-arm pick-and-place trials (notebook 07, ``dgmap pickplace``)."""

    trials: int
    planners: tuple[str, ...] = ("dgmap", "baseline-ed", "baseline-ld", "no-search", "scripted",
                                 "scripted-waits")
    """DG-MAP, the paper's baselines and three controls on the same draws: no search (each arm's
    first single-model sample), scripted (straight joint moves, blind to the other arms) and
    scripted-waits (the same moves, every arm under the waiting rule: what waiting alone does)."""
    scenes: tuple[str, ...] = ("paper", "staggered")
    """The layouts (:data:`dgmap.pickplace.run.SCENES`) notebook 07 runs: Ha et al.'s, and
    ``staggered``, where the arms of a side cross on their approach (the scripted control
    collides there; docs/pickplace.md)."""
    dgmap_options: tuple[tuple[str, object], ...] = (("max_nodes", CALL_NODES),)
    """Planner options of the DG-MAP planners here (as ``dgmap benchmark --option``): the
    per-call budget in nodes, as notebooks 05 and 09 (the same search on a busy machine as on an
    idle one)."""
    workers: int = 1
    several: tuple[tuple[str, int, int], ...] = (("staggered", 3, 20),)
    """The tables beyond the paper's: (layout, objects per arm, trials), every planner on them."""


@dataclass(frozen=True)
class BeyondProfile:
    """Notebook 09 (beyond the paper): the conflict-dense suite and its one-change-at-a-time rows
    (:mod:`dgmap.experiments.beyond`)."""

    arms: tuple[int, ...] = (4, 6, 8)
    per_arms: int = 10
    """Conflict-suite tasks per arm count (medium bucket)."""
    settings: tuple[str, ...] = (DEFAULT, "Repair with the single-arm model",
                                 "no search", "Rebranch only", "Repair only", "hold plans off",
                                 "deadlock breaker off", "solo escape off", "t* as Algorithm 1",
                                 "the paper as written", "centralized BiRRT", "DDIM-4, no student")
    costly: tuple[str, ...] = ("the paper as written",)
    """Settings run on only the first ``costly_tasks`` tasks per arm count."""
    costly_tasks: int | None = 3
    options: tuple[tuple[str, object], ...] = (("max_nodes", CALL_NODES),)
    """Planner settings of every DG-MAP row here: the per-call budget in nodes (the single-arm
    Repair can search a call to its cap, and the default 5000 nodes then take the stage past
    its budget)."""
    workers: int = 2
    episode_nodes: int | None = EPISODE_NODES
    """Search nodes per episode of the suite's rows (the same for every row, and on a busy machine
    as on an idle one): with the single-arm Repair one episode searched call after call to the
    cap, and one such episode could take an hour at 400 steps."""
    team_arms: tuple[int, ...] = (10, 12, 16)
    """Teams beyond the paper's 8 arms: DG-MAP, no search and centralized BiRRT on them."""
    team_tasks_per_cell: int = 5
    team_birrt_per_cell: int = 5
    """Centralized BiRRT on the first this many tasks of each (arms, bucket) cell: all of them
    at the cpu profile (its 9 episodes of the first cpu run took 0.05-0.5 s of wall clock each)."""
    crowded_arms: tuple[int, ...] = (2, 3, 4, 5, 6)
    """The crowded bucket's table (difficulty in (0.5, 1], evaluation only): these arm counts."""
    crowded_per_arms: int = 34
    crowded_rows: tuple[str, ...] | None = None
    """Labels of :data:`dgmap.experiments.beyond.CROWDED_ROWS` to run; None: all of them."""


@dataclass(frozen=True)
class MovingProfile:
    """Notebook 10 (moving targets, Ha et al.'s dynamic benchmark: :mod:`dgmap.experiments.moving`)."""

    arms: tuple[int, ...] = (2, 4, 6, 8, 10)
    per_arms: int = 20
    """Moving-target tasks per arm count (medium bucket)."""
    workers: int = 2
    latency: float = 0.1
    """Seconds charged per call in the fixed-latency table (every planner alike)."""
    replan_steps: int = 4
    sweep_arms: tuple[int, ...] = (4, 8)
    sweep_latencies: tuple[float, ...] = (0.0, 0.02, 0.05, 0.1, 0.2, 0.5, 1.0, 2.0, 5.0)
    reference_tasks: int = 5
    """Tasks per arm count of the measured-latency rows (the reference's calls cost seconds)."""


@dataclass(frozen=True)
class Profile:
    """Every stage's settings under one name."""

    name: str
    collect: CollectProfile
    train: TrainProfile
    baselines: BaselineProfile
    evaluation: EvaluationProfile
    benchmark: BenchmarkProfile
    ablations: AblationProfile
    pickplace: PickPlaceProfile
    ql: QLProfile
    beyond: BeyondProfile
    ships: bool
    """The run makes the kit's own artifacts: notebooks 01-07 record them in data_manifest.json,
    02 trains into checkpoints/ and 04 behaviour-clones the baselines there before the benchmark.
    False (smoke): nothing is recorded, 02 trains into its out_dir, 04 reads the shipped baselines."""
    models: str
    """Which checkpoints notebooks 03-05 read: ``<model>_<models>.*`` (smoke: the shipped cpu ones)."""
    moving: MovingProfile = MovingProfile()

    def manifest(self, choice: str | Path | None = None) -> Path | None:
        """The manifest the notebooks record into, from their ``manifest`` parameter: None, the
        profile's (the kit's, or None for a run that ships nothing); "", none; else that file."""
        if choice is None:
            return KIT / "data_manifest.json" if self.ships else None
        return Path(choice) if choice else None

    def trained_models(self, out_dir: str | Path) -> Path:
        """Where notebook 02 writes the models it trains: the shipped folder, or its ``out_dir``."""
        return shipped_checkpoints() if self.ships else Path(out_dir)


MAIN_PLANNERS = ("dgmap", "no-search", "baseline-ld", "baseline-ed", "baseline-ld-bc", "baseline-ed-bc")
"""The benchmark's planners: DG-MAP, the decentralised diffusion policy, Ha et al.'s baselines
(DAgger) and the behaviour clones they start from (Tables 1-2's companion rows)."""


def _train(model: str, name: str) -> TrainConfig:
    # The dual-arm model is called only where two arms' plans collide (Repair), so it trains
    # mostly on that moment: the first 2 windows after a give-way episode's lead-in (where the
    # expert reverses or steps aside) are drawn 1000x as often as the others, 90% of its draws.
    # With 6x on 16 windows it hit the other arm at 0.644 of held-out give-way states (ratio 0.66
    # to the single-arm model); with this, 0.319 (0.32): docs/models.md, "Training: the
    # dual-arm model learns the hand-over".
    focus = {"focus": 1000.0, "focus_span": 2} if model == "dual" else {}
    if name == "smoke":
        return TrainConfig(ModelConfig(model=model, down_dims=(32, 64, 128)), batch_size=64,
                           steps=40, warmup_steps=5, val_every=20, **focus)
    if name == "cpu":
        # The largest network and schedule that trains in under 30 minutes on 2 cores
        # (docs/models.md, network sizes: [64, 128, 256] forward at batch 80 in ~29 ms).
        # 2000 steps at batch 256: the run at 6a316de trained 3000 in 27.9 and 28.2 min at
        # 1.8 steps/s, and its chain came to about 157 min with stage 07 at 50 trials, over
        # #12's 150 (README, "time per stage"); 2000 saves about 19 min. lr 5e-4 instead of
        # the paper's 1e-4 because this budget is ~100x fewer samples than the paper's 100 epochs.
        # The dual-arm model 1500: on the run at 6a316de's dual data it hit the other arm on the
        # 100 held-out give-way states at 0.330 after 1500 steps against 0.319 after 2000 (the
        # single-arm model: 0.983), validation loss 0.070 against 0.069, and 1500 saves about 5
        # minutes of #12's budget (docs/models.md, "Training: the dual-arm model learns the hand-over").
        return TrainConfig(ModelConfig(model=model, down_dims=(64, 128, 256)), batch_size=256,
                           steps=1500 if model == "dual" else 2000, lr=5e-4, warmup_steps=300, **focus)
    # Table 3 of the paper: [256, 512, 1024], batch 4096, 100 epochs, the paper's layout.
    return TrainConfig(ModelConfig(model=model, layout="paper", down_dims=(256, 512, 1024)),
                       batch_size=4096, epochs=100, warmup_steps=500, **focus)


def _student(name: str) -> DistilConfig:
    if name == "smoke":
        return DistilConfig(pairs=512, steps=40, batch_size=64, lr=1e-3, warmup_steps=5,
                            val_pairs=64, val_every=20, chunk=256)
    if name == "cpu":
        # 100,000 pairs (about 3 min of teacher sampling on 2 cores) and the teacher's own
        # batch and step count: docs/models.md, "The one-step students"
        return DistilConfig()
    return DistilConfig(pairs=1_000_000, steps=20_000, batch_size=4096, chunk=16384)


def _models(name: str) -> TrainProfile:
    return TrainProfile(single=_train("single", name), dual=_train("dual", name),
                        student=_student(name))


SMOKE = Profile(
    name="smoke",
    collect=CollectProfile(single=20, dual=8, multi=4, workers=1),
    train=_models("smoke"),
    baselines=BaselineProfile(BCConfig("baseline-ld", hidden=32, mlp=32, steps=30, batch_size=64),
                              BCConfig("baseline-ed", hidden=32, mlp=32, steps=30, batch_size=64),
                              *(DAggerConfig(rounds=1, tasks=4, held_out=1, steps=20, max_steps=60)
                                for _ in range(2))),
    evaluation=EvaluationProfile(eval_tasks=4, conflict_states=4),
    benchmark=BenchmarkProfile(arms=(3, 4), tasks_per_cell=1, planners=MAIN_PLANNERS, workers=1,
                               birrt_arms=(3,), max_steps=120),
    ablations=AblationProfile(arms=(4,), tasks=1,
                              settings=(DEFAULT, "B=10", "DDIM-10",
                                        "Rebranch only", "Repair only", "position control")),
    pickplace=PickPlaceProfile(trials=1, several=(("staggered", 3, 1),)),
    ql=QLProfile(*(QLConfig(windows=300, critic_steps=30, steps=4, batch_size=32, q_batch=8)
                   for _ in range(2)), grid_tasks=2),
    beyond=BeyondProfile(arms=(3,), per_arms=1, settings=(DEFAULT,
                         "Repair with the single-arm model", "no search"), costly=(),
                         workers=1, team_arms=(10,),
                         team_tasks_per_cell=1, team_birrt_per_cell=1, crowded_arms=(3,),
                         crowded_per_arms=1,
                         crowded_rows=("DG-MAP", "DG-MAP with the pair escape", "no search",
                                       "centralized BiRRT")),
    ships=False,
    models="cpu",
    moving=MovingProfile(arms=(2,), per_arms=1, workers=1, sweep_arms=(2,),
                         sweep_latencies=(0.0, 0.5), reference_tasks=1),
)

CPU = Profile(
    name="cpu",
    # About 3000 + 3000 for the training issue, in minutes on 2 cores (README: figures).
    # A quarter of the single-arm goals drawn Ha et al.'s way: a model trained so solved 148 of
    # their 150 one-arm files against 145 without, and the kit's own 150 of 150 either way
    # (docs/data.md, "Goals drawn Ha et al.'s way"; python tools/widened_single.py --share 0.25).
    collect=CollectProfile(single=3000, dual=3000, multi=600, workers=2, theirs_goals=0.25),
    train=_models("cpu"),
    # 8000 behaviour-cloning steps each (12,000 took 5.2 and 5.9 min in the run at 6a316de).
    # DAgger within its stage's 25 minutes (docs/baselines.md): 4 rounds of 128 tasks and 2000 steps
    # each took 38.6 min for the two; the held-out curves had flattened after round 1 (LD, 0.80 of
    # 0.78) and round 3 (ED, 0.79 of 0.80), so LD runs 2 short rounds and ED 3.
    baselines=BaselineProfile(BCConfig("baseline-ld", steps=8000), BCConfig("baseline-ed", steps=8000),
                              DAggerConfig(rounds=2, tasks=96, beta=0.3, steps=1000, held_out=25, workers=2),
                              DAggerConfig(rounds=3, tasks=128, beta=0.3, steps=1500, held_out=25, workers=2)),
    # 200 held-out reaching tasks: a success rate near 0.99 is told from 0.95.
    evaluation=EvaluationProfile(eval_tasks=200, conflict_states=100),
    # 612 tasks x 4 planners plus BiRRT on 72 tasks: 44.6 min with the baselines' cloning (README).
    benchmark=BenchmarkProfile(arms=(3, 4, 5, 6, 7, 8), tasks_per_cell=34, planners=MAIN_PLANNERS,
                               workers=2, birrt_arms=(3, 4, 5, 6, 7, 8), birrt_tasks_per_cell=4),
    # The rows of the B / sampler / search / dynamics ablations and the kit's additions (hold
    # plans, deadlock breaker, solo escape, t*, the paper as written), on 10 hard tasks per arm count. DDPM-100
    # costs about 20x a DDIM-4 call (README, ablations): the two rows that use it run on the first 3. On 5 they
    # took 15.2 of the stage's 26.4 summed episode-minutes in the run at 6a316de (7.6 of its 16.1 minutes on 2
    # workers); on 3 the stage comes to about 13.5 (tools/pace.py). The other settings of ablations.SETTINGS:
    # notebook 05's `settings` parameter.
    ablations=AblationProfile(arms=(6, 8), tasks=10,
                              settings=(DEFAULT, "B=10", "DDIM-10", "DDPM-100",
                                        "Rebranch only", "Repair only", "position control",
                                        "hold plans off", "deadlock breaker off",
                                        "solo escape off", "t* as Algorithm 1",
                                        "the paper as written", "DDIM-4, no student"),
                              costly=("DDPM-100", "the paper as written"), costly_tasks=3),
    # 50 trials per planner (the paper ran 100): DG-MAP's 100 took 17 min in the run at 6a316de,
    # and the three planners must fit #13's 45 minutes. `dgmap pickplace --trials 100` for more.
    # DG-MAP's calls here have 150 nodes (CALL_NODES), not the paper's 60 s: on 12 staggered
    # trials of seed 0 that bins all 12, the slowest trial 22 s of wall time (docs/pickplace.md).
    pickplace=PickPlaceProfile(trials=50, workers=2),
    # A fine-tune of the cpu models: the critic alone, then 150 joint steps (each
    # samples 64 segments with gradient through DDIM-4; README, DiffusionQL). Then DG-MAP on
    # them: the pool of 25 samples per arm costs about 5x the default's sampling, so Table 5 runs
    # on the first 8 tasks of each of notebook 04's cells (144) and 20 pick-and-place trials.
    # Table 5's grid runs four planners on those 144 (BC / QL actors x the critic's 5 of 25 / the
    # first 5 of 5, all at DDIM-4), and the control critics are trained against the new actors
    # (131 + 177 s at 5837c21). On 1 worker beside other work the grid's planners took 4.2, 5.1,
    # 20.2 and 20.1 min (docs/ql.md, Table 5 like for like): with 2 workers about 11 minutes more
    # than the stage's 10.1 at f6c298a, so about 21 of its 45.
    # eta 0.01, 150 joint steps: the Q term at Wang et al.'s eta 1 (and at 0.1) turns the actor
    # into one that exploits the critic and no longer reaches (0 of 4 probe tasks after 150 steps
    # at 0.1, 2 of 4 at 0.03, 4 of 4 at 0.01 and at 0), and its Q keeps climbing: fewer steps
    # drift less (docs/ql.md, "The Q term against reaching").
    ql=QLProfile(QLConfig(steps=150, eta=0.01), QLConfig(steps=150, eta=0.01, focus=1000.0, focus_span=2),
                 tasks_per_cell=8, pickplace_trials=20),
    # Notebook 09: 34.4 min on 2 workers on a clone at bad9a60, with a make test beside it for 17
    # (docs/results.md, "Beyond the paper"); the single-arm Repair row is the longest (8 of its
    # 30 episodes spend the 120-s planning budget).
    beyond=BeyondProfile(),
    ships=True,
    models="cpu",
)

PAPER = Profile(
    name="paper",
    # Ha et al. scale is hundreds of thousands of steps per kind: use a Ray cluster.
    collect=CollectProfile(single=100_000, dual=100_000, multi=20_000, workers=32, backend="ray",
                           theirs_goals=0.25),
    train=_models("paper"),
    # DAgger at scale: more rounds, 15x the states per round, rollouts on a Ray cluster. Not run
    # here (docs/baselines.md): the rounds' curve of this scale is its own to read.
    baselines=BaselineProfile(BCConfig("baseline-ld", steps=60000, batch_size=2048),
                              BCConfig("baseline-ed", steps=60000, batch_size=2048),
                              *(DAggerConfig(rounds=10, tasks=2000, beta=0.3, steps=20000, held_out=200,
                                             workers=32, backend="ray") for _ in range(2))),
    evaluation=EvaluationProfile(eval_tasks=200, conflict_states=100),
    # The paper's 3000 tasks per arm count (1000 per bucket), on a Ray cluster.
    benchmark=BenchmarkProfile(arms=(3, 4, 5, 6, 7, 8), tasks_per_cell=1000, planners=MAIN_PLANNERS,
                               workers=32, backend="ray", birrt_arms=(3, 4, 5, 6),
                               birrt_tasks_per_cell=50),
    ablations=AblationProfile(arms=(4, 6, 8), tasks=200),
    pickplace=PickPlaceProfile(trials=100, workers=32),
    # eta 0.01 as measured at the cpu profile (docs/ql.md): not measured at this scale, where 5000
    # joint steps may drift further; check the QL actor's reaching before a benchmark.
    ql=QLProfile(*(QLConfig(windows=200_000, critic_steps=20_000, steps=5000, batch_size=1024,
                            q_batch=256, eta=0.01) for _ in range(2))),
    beyond=BeyondProfile(arms=(3, 4, 5, 6, 7, 8), per_arms=200, costly_tasks=50, workers=32,
                         team_tasks_per_cell=100, team_birrt_per_cell=10),
    ships=True,
    models="paper",
    moving=MovingProfile(arms=tuple(range(2, 11)), per_arms=200, workers=32, reference_tasks=20),
)

_BY_NAME = {p.name: p for p in (SMOKE, CPU, PAPER)}


def get(name: str) -> Profile:
    """The profile called ``name`` (smoke|cpu|paper)."""
    return _BY_NAME[check(name)]


def collect(name: str) -> CollectProfile:
    """The expert data of profile ``name`` (the command recorded with a collected dataset)."""
    return get(name).collect


def train(name: str, model: str) -> TrainConfig:
    """The training profile ``smoke``, ``cpu`` or ``paper`` for ``model`` single|dual."""
    return get(name).train.config(model)


def ql(name: str, model: str) -> QLConfig:
    """The DiffusionQL fine-tune of profile ``name`` for ``model`` single|dual."""
    return get(name).ql.config(model)


def baseline(name: str, model: str) -> BCConfig:
    """The behaviour-cloning profile of Ha et al.'s baseline ``model`` (baseline-ld|-ed)."""
    return get(name).baselines.config(model)


def dagger(name: str, model: str) -> DAggerConfig:
    """The DAgger rounds of profile ``name`` for ``model`` (baseline-ld|-ed)."""
    return get(name).baselines.dagger(model)
