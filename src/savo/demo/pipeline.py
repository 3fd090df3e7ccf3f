"""``savo demo``: render the synthetic world, train the full model on it, evaluate against baselines.

Phases (each timed; the report lists the wall times):

1. **render**: the synthetic world (:func:`savo.data.synthetic.ensure_synthetic_world`) into
   ``OUT/data/`` (reused by a later demo with the same settings). Its sequences, in name
   order, are split: the last two are the **test** sequences (never seen in training or
   validation), the one before is the **validation** sequence of the trainer, the rest train.
2. **init**: a zero-step training run writes the initial weights of the run
   (``OUT/untrained.pt``): the untrained baseline is exactly the network training starts from.
3. **evaluate untrained**: online inference over both test sequences (LSTM state carried
   from the first frame; :func:`savo.infer.evaluation.predict_sequence`). Its duration is
   also the estimate of phase 5's.
4. **train**: the run resumes from step 0 with the wall-clock limit ``train.max_minutes``
   set to what the budget has left after the evaluation still to come (progress bars,
   ``OUT/train/metrics.jsonl``, TensorBoard ``OUT/train/tb``, ``OUT/train/checkpoints``).
5. **evaluate trained**: the last checkpoint (``checkpoint="best"``: the one with the best
   validation abs_rel on the validation sequence), as phase 3. Within a demo's budget the
   model is still improving, and its pose more slowly than its depth, so a checkpoint
   selected by depth alone lags in pose (docs/deviations.md).
6. **baselines and report**: training-set mean depth, zero motion and constant velocity on
   the same test frames; ``OUT/report.md``, ``OUT/report.json`` and the figures
   (:mod:`savo.demo.report`).

Evaluation protocol (the same for every method):

- depth: every frame of both test sequences against the renderer's exact depth (0 = sky is
  no ground truth); per-image median scaling, caps 80 and 50 m, no Garg crop (the crop
  suits KITTI's velodyne coverage, not dense synthetic depth), ``min_depth = 1e-3`` m;
- pose per test sequence: the snippet ATE / RE of the paper's Table 2 (5 frames,
  least-squares scale per snippet) and the KITTI devkit metrics (t_err, r_err, ATE, RPE) of
  the full trajectory after a least-squares scale. A prediction whose positions are all 0
  (zero motion) has no least-squares scale (``p.p = 0``); any scale gives the same aligned
  positions, so it is evaluated with scale 0 (``align=none``; the snippet protocol does the
  same): its errors are those of the ground-truth motion itself.
"""

from __future__ import annotations

import json
import logging
import math
import shutil
import time
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, Iterator

import numpy as np

from savo.errors import ArgumentError, ConfigError, DataError, SavoError

if TYPE_CHECKING:  # annotations only (the engine loads torch)
    from savo.config import Config
    from savo.infer.engine.precision import Precision

log = logging.getLogger(__name__)

__all__ = [
    "DemoWorld",
    "DemoOptions",
    "DemoResult",
    "TestSequence",
    "DEPTH_CAPS",
    "METHODS",
    "world_for_budget",
    "ensure_demo_world",
    "split_sequences",
    "depth_metrics",
    "pose_metrics",
    "run_demo",
]

#: Depth caps of the tables (metres), largest first as in the paper.
DEPTH_CAPS = (80.0, 50.0)
MIN_DEPTH = 1e-3
SNIPPET_LENGTH = 5
#: Rows of report.json: the trained model and its baselines. ``trained`` is the network's own
#: pose (PoseMaskNet: what the verdict judges, the learning); ``trained_geometric`` the same
#: model through ``savo infer``'s default geometric pose (:mod:`savo.infer.engine.geometric_pose`),
#: pose only and outside the verdict.
METHODS = ("trained", "trained_geometric", "untrained", "train_mean_depth", "zero_motion", "constant_velocity")
MARKER = ".savo-demo"  # marks a folder this command wrote (so a rerun may clear it)
# Outputs of an earlier demo that a rerun removes (the rendered world in data/ is kept).
_OWN_OUTPUTS = ("train", "trajectories", "report.md", "report.json", "untrained.pt", "config.yaml")


@dataclass
class DemoWorld:
    """Size of the rendered world: ``sequences`` (training + 1 validation + 2 test), then
    ``extra_train`` more training sequences.

    The extra ones are rendered after the held-out ones (indices ``sequences`` and up), so
    that adding training data leaves the validation and test sequences those of the
    smaller world, and figures stay comparable (sequence ``i`` does not depend on how many
    are rendered).
    """

    sequences: int = 7
    frames: int = 200
    extra_train: int = 0

    def __post_init__(self) -> None:
        if self.sequences < 4:
            raise ConfigError(f"the demo world needs at least 4 sequences (train, val, 2 test), got {self.sequences}")
        if self.extra_train < 0:
            raise ConfigError(f"the demo world's extra training sequences must be 0 or more, got {self.extra_train}")
        if self.frames < SNIPPET_LENGTH + 1:
            raise ConfigError(f"the demo world needs at least {SNIPPET_LENGTH + 1} frames a sequence, got {self.frames}")


def world_for_budget(minutes: float) -> DemoWorld:
    """The world a budget affords: a full one from 5 minutes up, a small one below.

    Test sequences of 200 frames (10 Hz, 5-13.5 m/s) are usually long enough for KITTI's
    100 m segments; the small world keeps every phase inside a 1-minute look (its drives
    are too short for t_err / r_err, which the report then shows as ``-``).
    """
    if minutes >= 5.0:
        return DemoWorld(sequences=7, frames=200)
    return DemoWorld(sequences=4, frames=100)


@dataclass
class DemoOptions:
    """What ``savo demo`` was asked.

    ``overrides``: config overrides on top of ``config`` (tests use tiny networks);
    ``world``: None = :func:`world_for_budget`; ``max_steps``: cap of the training steps
    (None: the config's ``optim.max_steps``); the time budget usually stops training first.
    """

    out: str | Path
    minutes: float = 10.0
    seed: int = 0
    device: str = "auto"
    config: str | Path = "cpu"
    overrides: list[str] = field(default_factory=list)
    world: DemoWorld | None = None
    max_steps: int | None = None
    progress: bool = True
    depth_examples: int = 3
    world_seed: int | None = None  # seed of the rendered world (None: ``seed``)
    checkpoint: str = "last"  # which checkpoint is evaluated: last | best (validation abs_rel)
    precision: Precision = "auto"  # inference precision of the evaluation (savo.infer.engine.odometry.choose_precision)
    data_dir: str | Path | None = None  # where the world is rendered (None: OUT/data; may be shared)
    extra_train: int | None = None  # the world's extra training sequences (None: the world's own)


@dataclass
class DemoResult:
    out: Path
    report: dict[str, Any]
    learned: bool


@dataclass
class TestSequence:
    """One held-out sequence: frame images, exact depth (metres, 0 = sky), GT trajectory, intrinsics."""

    name: str
    images: list[Path]
    depths: list[np.ndarray]
    poses: np.ndarray  # (N, 4, 4) camera-to-world, relative to the first frame
    K: np.ndarray | None = None  # (3, 3) of the images at their size (the geometric pose needs it)

    def __len__(self) -> int:
        return len(self.images)

    @property
    def path_length(self) -> float:
        from savo.infer.stream.writers import path_length

        return path_length(self.poses)


# ---------------------------------------------------------------------------- helpers
class PhaseClock:
    """Wall time of each named phase, in order; logs the start and end of each (``show``)."""

    def __init__(self) -> None:
        self.start = time.perf_counter()
        self.phases: dict[str, float] = {}

    @contextmanager
    def __call__(self, name: str, show: bool = True) -> Iterator[None]:
        if show:
            log.info(f"demo: {name} ...")
        t = time.perf_counter()
        try:
            yield
        finally:
            self.phases[name] = time.perf_counter() - t
            if show:
                log.info(f"demo: {name} done in {self.phases[name]:.1f} s")

    def elapsed(self) -> float:
        return time.perf_counter() - self.start


def _resolve_device(device: str) -> str:
    import torch

    if device == "auto":
        return "cuda" if torch.cuda.is_available() else "cpu"
    if device.startswith("cuda") and not torch.cuda.is_available():
        raise SavoError(f"--device {device}: CUDA is not available on this machine (use cpu or auto)")
    return device


def _prepare_out(out: Path) -> None:
    """Create ``out``; clear what an earlier demo wrote there; refuse a foreign non-empty folder."""
    if out.exists() and not out.is_dir():
        raise DataError(out, "exists and is not a folder")
    if out.is_dir() and any(out.iterdir()):
        if not (out / MARKER).is_file():
            raise DataError(out, "folder is not empty and was not written by savo demo; choose another --out")
        for name in _OWN_OUTPUTS:
            p = out / name
            if p.is_dir():
                shutil.rmtree(p)
            elif p.exists():
                p.unlink()
        for p in out.glob("*.png"):
            p.unlink()
    out.mkdir(parents=True, exist_ok=True)
    (out / MARKER).write_text("written by savo demo; a rerun replaces everything here except data/\n")


def split_sequences(names: list[str], extra_train: int = 0) -> tuple[list[str], str, list[str]]:
    """(train, val, test) of the world's sequence names.

    The last ``extra_train`` names (in sorted order) train; of the others the last two
    test, the one before validates and the rest train.
    """
    names = sorted(names)
    core = len(names) - int(extra_train)
    if core < 4:
        raise ArgumentError(
            f"the demo world needs at least 4 sequences besides its {extra_train} extra training ones, "
            f"found {len(names)}: {names}")
    return names[:core - 3] + names[core:], names[core - 3], names[core - 2:core]


def _copy_file(src: Path, dst: Path) -> None:
    from savo.utils.atomic import atomic_write_bytes

    atomic_write_bytes(dst, Path(src).read_bytes())


def _reader(cfg, sequences: list[str]):
    """A dataset object over ``sequences`` (for its file paths and readers only)."""
    from savo.data.synthetic import SyntheticDataset

    data = replace(cfg.data, val_sequences=list(sequences), augment=False)
    return SyntheticDataset(data, split="val", with_flow=False)


def load_test_sequence(cfg, name: str) -> TestSequence:
    ds = _reader(cfg, [name])
    frames = [int(f) for f in ds.list_frames(name)]
    if len(frames) < SNIPPET_LENGTH:
        raise DataError(ds.sequence_path(name), f"test sequence has {len(frames)} frames, need {SNIPPET_LENGTH}")
    poses = np.asarray(ds.load_poses(name), dtype=np.float64)
    if len(poses) < frames[-1] + 1:
        raise DataError(ds.pose_path(name), f"{len(poses)} poses for frames up to {frames[-1]}")
    poses = poses[frames]
    poses = np.linalg.inv(poses[0]) @ poses
    return TestSequence(
        name=name,
        images=[Path(ds.image_path(name, f)) for f in frames],
        depths=[ds.load_depth(name, f) for f in frames],
        poses=poses,
        K=np.asarray(ds.intrinsics(name), dtype=np.float64),
    )


def training_statistics(cfg, train_names: list[str]) -> tuple[float, np.ndarray, int]:
    """(mean GT depth over every valid training pixel, mean GT relative motion, frames read)."""
    from savo.demo.baselines import mean_relative_motion, train_mean_depth

    ds = _reader(cfg, train_names)
    trajectories, maps = [], []
    for name in train_names:
        frames = [int(f) for f in ds.list_frames(name)]
        poses = np.asarray(ds.load_poses(name), dtype=np.float64)
        trajectories.append(poses[frames])
        maps.extend(ds.load_depth(name, f) for f in frames)
    return train_mean_depth(maps, MIN_DEPTH), mean_relative_motion(trajectories), len(maps)


# ---------------------------------------------------------------------------- metrics
def depth_metrics(gts: list[np.ndarray], preds: list[np.ndarray], pred_is_depth: bool = False) -> dict[str, dict]:
    """``{"80": {abs_rel, ..., a3, n, cap}, "50": {...}}`` of predictions (disparities by
    default) against exact ground truth: median scaling, no Garg crop."""
    from savo.eval.depth_metrics import evaluate_depth

    return {
        f"{cap:g}": evaluate_depth(
            gts, preds, min_depth=MIN_DEPTH, max_depth=cap, garg_crop=False, median_scaling=True, pred_is_depth=pred_is_depth
        )
        for cap in DEPTH_CAPS
    }


def pose_metrics(gt_poses: np.ndarray, pred_poses: np.ndarray) -> tuple[dict[str, dict], np.ndarray, np.ndarray]:
    """(``{"snippet": {...}, "kitti": {...}, "motion": {...}}``, GT positions, aligned predicted positions).

    ``motion`` is the
    decomposition of :func:`savo.eval.motion_diagnostics.motion_diagnostics` (yaw gain and
    correlation, translation-direction error and lean, step-size spread);
    ``snippet["by_turning"]`` the snippet ATE over the turning and the straight snippets
    (:func:`savo.eval.snippet.split_by_turning`).

    Positions are those of the KITTI protocol (relative to the first frame, the prediction
    scaled by least squares; all-zero predictions with scale 0, see the module docstring).
    """
    from savo.eval.pose_metrics import evaluate_pose
    from savo.io.poses import Trajectory

    idx = np.arange(len(gt_poses), dtype=np.int64)
    gt = Trajectory(np.asarray(gt_poses, dtype=np.float64), idx)
    pred = Trajectory(np.asarray(pred_poses, dtype=np.float64), idx)
    from savo.eval.motion_diagnostics import motion_diagnostics
    from savo.eval.snippet import split_by_turning

    snippet = evaluate_pose(gt, pred, "snippet", snippet_length=SNIPPET_LENGTH, details=True)
    per_snippet = snippet.pop("details")
    snippet["by_turning"] = split_by_turning(gt.poses, per_snippet["first_frame"], per_snippet["ate"], SNIPPET_LENGTH)
    rel = np.linalg.inv(pred.poses[0]) @ pred.poses
    moves = bool(np.any(np.abs(rel[:, :3, 3]) > 0))
    kitti = evaluate_pose(gt, pred, "kitti", align="scale" if moves else "none", details=True)
    details = kitti.pop("details")
    kitti["align"] = "scale" if moves else "none (all positions 0: scale 0)"
    motion = motion_diagnostics(gt.poses, pred.poses)
    return {"snippet": snippet, "kitti": kitti, "motion": motion}, details["gt_positions"], details["pred_positions"]


# ---------------------------------------------------------------------------- phases
def _predict(
    checkpoint: Path, tests: list[TestSequence], device: str, progress: bool, precision: Precision = "auto"
) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Per test sequence: (disparities (N, h, w), the network's trajectory (N, 4, 4), the
    trajectory of the geometric pose (N, 4, 4)), online from frame 0, through the same engine
    and defaults as ``savo infer`` (the second as ``savo infer --calib``, the first as
    ``--pose network``, from the same pass)."""
    from savo.infer.engine.odometry import Odometry
    from savo.infer.evaluation import predict_sequence

    engine = Odometry.from_checkpoint(checkpoint, device=device, precision=precision, pose="geometric")
    try:
        out = {}
        for t in tests:
            if t.K is not None:
                engine.set_intrinsics(t.K)
            disps, geometric = predict_sequence(engine, t.images, progress=progress)
            out[t.name] = (disps, engine.network_trajectory, geometric)
        return out
    finally:
        engine.close()


def _train(opts_kwargs: dict[str, Any]):
    from savo.train.trainer import TrainOptions, train

    return train(TrainOptions(**opts_kwargs))


def _train_budget_s(budget_s: float, elapsed_s: float, eval_s: float, startup_s: float) -> float:
    """Seconds of training loop the budget leaves: after what ran, the trained model's
    evaluation (as long as the untrained one's), the trainer's start-up (as the init
    phase's) and a reserve for baselines, figures, report, the process start-up and timing
    noise on a busy machine (10 s + 3 % of the budget)."""
    reserve = 10.0 + 0.03 * budget_s
    return budget_s - elapsed_s - 1.1 * eval_s - startup_s - reserve


@dataclass
class _DemoRun:
    """What the phases of one demo share; each phase fills in its part."""

    opts: DemoOptions
    out: Path
    budget_s: float
    clock: PhaseClock
    device: str
    world: DemoWorld
    show: bool
    cfg: Any = None  # the resolved Config (set by _start, completed by _render)
    root: Path | None = None  # the rendered world
    train_names: list[str] = field(default_factory=list)
    val_name: str = ""
    test_names: list[str] = field(default_factory=list)
    config_path: Path | None = None
    tests: list[TestSequence] = field(default_factory=list)
    untrained_ckpt: Path | None = None
    untrained_pred: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]] = field(default_factory=dict)
    train_s: float = 0.0  # the training loop's wall-clock limit
    train_result: Any = None  # savo.train.trainer.TrainResult
    trained_ckpt: Path | None = None
    selection: dict[str, Any] = field(default_factory=dict)  # which checkpoint, chosen how
    trained_pred: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]] = field(default_factory=dict)

    @property
    def train_dir(self) -> Path:
        return self.out / "train"


def _check_options(opts: DemoOptions) -> None:
    """SavoError for options no demo can run with."""
    if not (math.isfinite(opts.minutes) and opts.minutes > 0):
        raise SavoError(f"--minutes must be a positive number, got {opts.minutes}")
    if opts.checkpoint not in ("last", "best"):
        raise SavoError(f"checkpoint must be last or best, got {opts.checkpoint!r}")


def _start(opts: DemoOptions) -> _DemoRun:
    """Start the clock, pick the device and the world, prepare OUT and load the config."""
    out = Path(opts.out)
    budget_s = 60.0 * float(opts.minutes)
    clock = PhaseClock()
    device = _resolve_device(opts.device)
    world = _world(opts)
    _prepare_out(out)
    run = _DemoRun(opts=opts, out=out, budget_s=budget_s, clock=clock, device=device, world=world, show=opts.progress)
    run.cfg = _demo_config(opts, device, world)
    return run


def _world(opts: DemoOptions) -> DemoWorld:
    """The world the options ask for, else the one sized for their budget (with
    ``extra_train`` in place of the world's own where given)."""
    world = opts.world or world_for_budget(opts.minutes)
    return world if opts.extra_train is None else replace(world, extra_train=int(opts.extra_train))


def _demo_config(opts: DemoOptions, device: str, world: DemoWorld) -> Config:
    """The demo's resolved Config before the world's split is known."""
    from savo.config import load_config

    base = [
        f"data.synth.sequences={world.sequences + world.extra_train}",
        f"data.synth.frames={world.frames}",
        f"data.synth.seed={opts.seed if opts.world_seed is None else opts.world_seed}",
        "data.synth.val_sequences=1",
        f"data.cache_dir={json.dumps(str(Path(opts.data_dir or Path(opts.out) / 'data').resolve()))}",
        f"train.seed={opts.seed}",
        f"train.device={device}",
    ]
    return load_config(opts.config, base + list(opts.overrides))


def ensure_demo_world(opts: DemoOptions) -> Path:
    """Render (or reuse) the world a demo with ``opts`` would train on, outside any demo's
    budget: ``savo ablate`` renders its shared world first, so that no run pays for it."""
    from savo.data.synthetic import ensure_synthetic_world

    return ensure_synthetic_world(_demo_config(opts, _resolve_device(opts.device), _world(opts)), progress=opts.progress)


def _render(run: _DemoRun) -> None:
    """Phase 1: render (or reuse) the world, split its sequences, save the run's config and
    load the test sequences."""
    from savo.config import save_config
    from savo.data.synthetic import ensure_synthetic_world

    opts, cfg = run.opts, run.cfg
    with run.clock("render", run.show):
        root = ensure_synthetic_world(cfg, progress=run.show)  # renders on all cores
        if opts.data_dir is None:  # the demo's own data folder: drop worlds of earlier settings
            for old in root.parent.glob("synth-*"):
                if old != root and old.is_dir():
                    shutil.rmtree(old, ignore_errors=True)
    run.root = root
    names = sorted(p.name for p in (root / "sequences").iterdir() if p.is_dir())
    run.train_names, run.val_name, run.test_names = split_sequences(names, run.world.extra_train)
    cfg.data.root = str(root)
    cfg.data.train_sequences = run.train_names
    cfg.data.val_sequences = [run.val_name]
    if opts.max_steps is not None:
        cfg.optim.max_steps = int(opts.max_steps)
    cfg.validate()
    run.config_path = run.out / "config.yaml"
    save_config(cfg, run.config_path)
    run.tests = [load_test_sequence(cfg, n) for n in run.test_names]


def _initial_weights(run: _DemoRun) -> None:
    """Phase 2: a zero-step run of the trainer; its checkpoint is ``OUT/untrained.pt``."""
    with run.clock("init", run.show):
        _train(dict(out=run.train_dir, config=run.config_path, max_steps=0, progress=run.show))
        run.untrained_ckpt = run.out / "untrained.pt"
        _copy_file(run.train_dir / "checkpoints" / "last.pt", run.untrained_ckpt)


def _evaluate_untrained(run: _DemoRun) -> None:
    """Phase 3: the untrained network over the test sequences (also times phase 5)."""
    with run.clock("evaluate untrained", run.show):
        run.untrained_pred = _predict(run.untrained_ckpt, run.tests, run.device, run.show, run.opts.precision)


def _train_within_budget(run: _DemoRun) -> None:
    """Phase 4: resume the zero-step run with the wall-clock limit the budget leaves."""
    clock = run.clock
    train_s = _train_budget_s(run.budget_s, clock.elapsed(), clock.phases["evaluate untrained"], clock.phases["init"])
    run.train_s = max(train_s, 1.0)  # at least one step, even when the budget is spent
    with clock("train", run.show):
        if run.show:
            log.info(f"demo: training for up to {run.train_s / 60:.1f} min (or {run.cfg.optim.max_steps} steps)")
        run.train_result = _train(
            dict(
                out=run.train_dir,
                resume=True,
                max_steps=run.cfg.optim.max_steps,  # the init run stored max_steps=0 in its config
                overrides=[f"train.max_minutes={run.train_s / 60.0:.6f}"],
                progress=run.show,
            )
        )


def _select_checkpoint(run: _DemoRun) -> None:
    """The checkpoint phase 5 evaluates: the last one, or that of the best validation abs_rel
    (validation sequence only; the test sequences play no part in the choice)."""
    from savo.train.checkpoint import load_checkpoint

    checkpoints = run.train_dir / "checkpoints"
    trained_ckpt = checkpoints / ("best.pt" if run.opts.checkpoint == "best" else "last.pt")
    if not trained_ckpt.is_file():
        trained_ckpt = checkpoints / "last.pt"
    trained_state = load_checkpoint(trained_ckpt)
    run.trained_ckpt = trained_ckpt
    run.selection = {
        "checkpoint_step": int(trained_state["step"]),
        "checkpoint_selected_by": f"best validation {trained_state.get('best_metric')} on sequence {run.val_name}"
        if trained_ckpt.name == "best.pt"
        else "last step",
    }


def _evaluate_trained(run: _DemoRun) -> None:
    """Phase 5: the selected checkpoint over the test sequences, as phase 3."""
    with run.clock("evaluate trained", run.show):
        run.trained_pred = _predict(run.trained_ckpt, run.tests, run.device, run.show, run.opts.precision)


def _score_methods(
    run: _DemoRun, mean_depth: float, mean_step: np.ndarray
) -> tuple[dict[str, dict[str, Any]], dict[str, dict[str, np.ndarray]], dict[str, dict[str, np.ndarray]]]:
    """(metrics of every method, trajectories and aligned positions per test sequence and method)
    of the networks and the baselines on the same test frames."""
    from savo.demo.baselines import constant_depth_predictions, constant_velocity_trajectory, zero_motion_trajectory

    tests = run.tests
    gts = [d for t in tests for d in t.depths]
    results: dict[str, dict[str, Any]] = {m: {} for m in METHODS}
    for name, pred in (("trained", run.trained_pred), ("untrained", run.untrained_pred)):
        results[name]["depth"] = depth_metrics(gts, [d for t in tests for d in pred[t.name][0]])
    results["train_mean_depth"]["depth"] = depth_metrics(
        gts, constant_depth_predictions(mean_depth, [g.shape for g in gts]), pred_is_depth=True
    )
    trajectories: dict[str, dict[str, np.ndarray]] = {}
    positions: dict[str, dict[str, np.ndarray]] = {}
    for t in tests:
        trajectories[t.name] = {
            "trained": run.trained_pred[t.name][1],
            "trained_geometric": run.trained_pred[t.name][2],
            "untrained": run.untrained_pred[t.name][1],
            "constant_velocity": constant_velocity_trajectory(mean_step, len(t)),
            "zero_motion": zero_motion_trajectory(len(t)),
        }
        positions[t.name] = {}
        for method, traj in trajectories[t.name].items():
            metrics, gt_pos, pred_pos = pose_metrics(t.poses, traj)
            results[method].setdefault("pose", {})[t.name] = metrics
            positions[t.name][method] = pred_pos
        positions[t.name]["ground_truth"] = gt_pos
    return results, trajectories, positions


def _run_info(run: _DemoRun, mean_depth: float, mean_step: np.ndarray, n_train_frames: int) -> dict[str, Any]:
    """The ``info`` section of the report: settings, world, splits, training and checkpoints."""
    opts, cfg, tests, world = run.opts, run.cfg, run.tests, run.world
    return {
        "minutes": float(opts.minutes),
        "seed": int(opts.seed),
        "device": run.device,
        "config": str(opts.config),
        "overrides": list(opts.overrides),
        "world": {"root": str(run.root), "sequences": world.sequences, "frames": world.frames, "extra_train": world.extra_train},
        "train_sequences": run.train_names,
        "val_sequence": run.val_name,
        "test_sequences": run.test_names,
        "test_frames": {t.name: len(t) for t in tests},
        "test_path_length_m": {t.name: t.path_length for t in tests},
        "train_frames": n_train_frames,
        "train_steps": int(run.train_result.step),
        "train_budget_s": float(run.train_s),
        "train_mean_depth_m": float(mean_depth),
        "constant_velocity_step": mean_step.tolist(),
        "image_size": [int(cfg.data.height), int(cfg.data.width)],
        "components": {k: bool(getattr(cfg.model, f"use_{k}")) for k in ("code", "lstm", "gan", "tc")},
        "checkpoint": str(run.trained_ckpt.relative_to(run.out)),
        **run.selection,
        "untrained_checkpoint": str(run.untrained_ckpt.relative_to(run.out)),
    }


def _baselines_and_report(run: _DemoRun) -> dict[str, Any]:
    """Phase 6: baselines and metrics, figures and trajectories, then report.md / report.json."""
    from savo.demo import report as rep

    with run.clock("baselines and report", run.show):
        mean_depth, mean_step, n_train_frames = training_statistics(run.cfg, run.train_names)
        results, trajectories, positions = _score_methods(run, mean_depth, mean_step)
        info = _run_info(run, mean_depth, mean_step, n_train_frames)
        figures = rep.write_figures(
            run.out, run.tests, run.trained_pred, run.untrained_pred, positions, mean_depth, run.opts.depth_examples
        )
        rep.write_trajectories(run.out, trajectories)
        info["figures"] = figures
    info["phases_s"] = dict(run.clock.phases)
    info["total_s"] = run.clock.elapsed()
    report = rep.assemble(results, info)
    rep.write_report(run.out, report)
    if run.show:
        log.info(f"demo: report in {run.out / 'report.md'} ({info['total_s']:.0f} s in all)")
    return report


def run_demo(opts: DemoOptions) -> DemoResult:
    """Run every phase of the module docstring; returns the report (also in OUT/report.json)."""
    _check_options(opts)
    run = _start(opts)
    _render(run)  # 1. render the world, split it, load the test sequences
    _initial_weights(run)  # 2. OUT/untrained.pt
    _evaluate_untrained(run)  # 3.
    _train_within_budget(run)  # 4.
    _select_checkpoint(run)  # last.pt or best.pt
    _evaluate_trained(run)  # 5.
    report = _baselines_and_report(run)  # 6.
    return DemoResult(out=run.out, report=report, learned=bool(report["verdict"]["learned"]))
