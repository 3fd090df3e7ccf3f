"""``savo train``: the training run, orchestrated (the pieces live in their own modules).

Entry point: :func:`train` with :class:`TrainOptions` (what ``savo train`` parses).

A run folder ``--out DIR`` holds:

- ``config.yaml``: the resolved config (also ``checkpoints/config.yaml``);
- ``metrics.jsonl``: one JSON object per training step (``step``, every loss term, ``lr``,
  ``grad_norm``, ``time`` (unix), ``step_time``/``data_time`` (s), ``skipped`` when a
  non-finite step was skipped, ``val`` at validation steps), plus a ``{"step": 0, "val"}``
  record of the untrained network when a fresh run starts (:mod:`savo.train.logging`);
- ``checkpoints/``: ``step_XXXXXXX.pt`` every ``train.ckpt_every`` steps and at the end
  (the last ``train.keep_last`` kept), ``last.pt``, ``best.pt`` (lowest validation
  ``abs_rel``, or ``ap`` without depth ground truth) (:mod:`savo.train.checkpoint`);
- ``tb/``: TensorBoard events.

Resume (``--resume``) continues from ``checkpoints/last.pt``: weights, optimisers, LR
schedules, GradScalers, step, RNG states and the data position are restored, so on the
CPU with ``train.deterministic`` the resumed run repeats the uninterrupted one's losses.
A ``last.pt`` that does not load (truncated, empty) is renamed ``last.pt.damaged`` with a
warning and the run resumes from the newest ``step_*.pt`` that loads; torn lines of
``metrics.jsonl`` are dropped with a warning; hidden temporaries of checkpoint writes a
killed run left are removed. ``--init`` is read before any dataset work, and a checkpoint
none of whose weights fits the configured model is an error.
Iteration structure: :mod:`savo.train.step`; data order: :mod:`savo.train.sampler`;
multi-process: :mod:`savo.train.distributed`.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import torch

from savo.config import Config, ModelConfig, apply_overrides, load_config, save_config
from savo.data.check import check_dataset
from savo.data.factory import build_dataset
from savo.errors import ArgumentError, ConfigError, SavoError
from savo.models.batch import ClipBatch
from savo.models.sequence_model import SequenceModel
from savo.train import checkpoint as ckpt_io
from savo.train.distributed import (
    DistContext,
    barrier,
    broadcast_module,
    gather_objects,
    init_distributed,
    mean_scalars,
    shutdown,
    wrap_generator,
)
from savo.train.loader import train_batches, val_batches
from savo.train.logging import MetricsLog, Progress, TensorBoardLog, truncate_metrics
from savo.train.optim import anneal_factor, build_discriminator_optimizer, build_generator_optimizer, build_scheduler
from savo.train.rng import capture_rng_state, derive_seed, restore_rng_state, seed_everything, set_deterministic
from savo.train.sampler import EpochBatchSampler, SamplerPosition
from savo.train.step import StepResult, TrainStep, autocast_context, check_amp, make_scaler, resolve_amp
from savo.train.validate import evenly_spread, selection_metric, validate

log = logging.getLogger(__name__)


@dataclass
class TrainOptions:
    """What ``savo train`` was asked (``None``: take it from the config)."""

    out: str | Path
    config: str | Path | None = None
    overrides: list[str] = field(default_factory=list)
    max_steps: int | None = None
    seed: int | None = None
    resume: bool = False
    init: str | Path | None = None
    device: str | None = None
    progress: bool = True  # progress bar / log lines on stderr


@dataclass
class TrainResult:
    step: int
    out: Path
    checkpoint_dir: Path
    best_val: float | None
    best_metric: str | None
    is_main: bool


# ---------------------------------------------------------------------------- config


def _cli_overrides(opts: TrainOptions) -> list[str]:
    extra = list(opts.overrides)
    if opts.max_steps is not None:
        if opts.max_steps < 0:
            raise ConfigError(f"--max-steps must be >= 0, got {opts.max_steps}")
        extra.append(f"optim.max_steps={opts.max_steps}")
    if opts.seed is not None:
        extra.append(f"train.seed={opts.seed}")
    if opts.device is not None:
        extra.append(f"train.device={opts.device}")
    return extra


def resolve_run(opts: TrainOptions) -> tuple[Config, dict[str, Any] | None, Path | None]:
    """(config, checkpoint to resume or None, its path) for ``opts``.

    A fresh run refuses a folder that already holds checkpoints; ``--resume`` needs one.
    On resume the run's own stored config is used unless ``--config`` is given;
    overrides (and --max-steps/--seed/--device) apply on top.
    """
    out = Path(opts.out)
    if out.exists() and not out.is_dir():
        raise ArgumentError(f"--out {out}: exists and is not a folder; expected a run folder (new or to --resume)")
    ckdir = ckpt_io.CheckpointDir(out / "checkpoints")
    overrides = _cli_overrides(opts)
    if opts.resume:
        found = ckdir.intact_latest()
        if found is None:
            raise SavoError(f"{out}: nothing to resume (no checkpoint in {ckdir.root}); run without --resume")
        state, latest, damaged = found
        if damaged:
            _set_aside_damaged(ckdir, damaged, latest, int(state["step"]))
        if opts.config is not None:
            cfg = load_config(opts.config, overrides)
        else:
            cfg = apply_overrides(state["config"], overrides, f"{latest} (stored config)")
        return cfg, state, latest
    if ckdir.has_any():
        raise SavoError(
            f"{out} already holds a training run ({ckdir.latest()}); pass --resume to continue it or choose another --out"
        )
    if opts.config is None:
        raise SavoError("--config is required: a preset (cpu, paper, ablation/baseline, ...) or a YAML file")
    return load_config(opts.config, overrides), None, None


def _set_aside_damaged(ckdir: ckpt_io.CheckpointDir, damaged: list[tuple[Path, str]], used: Path, step: int) -> None:
    """Say which newer checkpoints do not load and rename them to ``*.damaged`` (rank 0), so
    that neither rotation nor a later resume takes them for the newest."""
    import os

    if int(os.environ.get("RANK", "0")) != 0:
        return
    for path, problem in damaged:
        try:
            kept = f"; renamed to {ckdir.set_aside(path).name}"
        except OSError:
            kept = ""
        log.warning("%s%s; resuming from the newest intact checkpoint %s (step %d) instead", problem, kept, used, step)


def _load_init(path: str | Path) -> dict[str, Any]:
    """The ``--init`` checkpoint, read before any dataset work so that a bad file fails fast."""
    return ckpt_io.load_checkpoint(path)


# ---------------------------------------------------------------------------- data


def _build_datasets(cfg: Config, ctx: DistContext, log, full_check: bool) -> tuple[Any, Any | None]:
    """(train set, val set or None). Rank 0 first runs ``savo check-data``'s checks (every
    image decoded on a fresh start, existence only on resume) and renders the synthetic
    world if needed; the other ranks build their datasets after it."""

    def build():
        train_set = build_dataset(cfg, split="train")
        val_set = None
        if cfg.train.val_every > 0 and cfg.train.val_batches > 0:
            val_set = build_dataset(cfg, split="val", allow_empty=True)
            if len(val_set) == 0:
                log("note: the validation split has no clips; validation is off")
                val_set = None
        return train_set, val_set

    if ctx.is_main:
        report = check_dataset(cfg, quick=not full_check, progress=False)
        if report.problems or report.warnings:
            log(report.format())
        report.raise_if_problems()
        sets = build()
    barrier(ctx)
    if not ctx.is_main:
        sets = build()
    return sets


# ---------------------------------------------------------------------------- trainer


class Trainer:
    """One training run: set up by the constructor, executed by :meth:`run`."""

    def __init__(
        self,
        cfg: Config,
        opts: TrainOptions,
        ctx: DistContext,
        resume_state: dict[str, Any] | None = None,
        resume_path: Path | None = None,
        init_state: dict[str, Any] | None = None,
    ):
        self.opts = opts
        self.ctx = ctx
        self.device = ctx.device
        self.out = Path(opts.out)
        self.show = opts.progress and ctx.is_main
        # train.amp=auto is resolved here, once: the saved config says what the run used.
        amp, why = resolve_amp(cfg.train.amp, self.device)
        if cfg.train.amp == "auto":
            self.log(f"train.amp=auto: {'bf16 autocast' if amp == 'bf16' else 'fp32'} ({why})")
            cfg = replace(cfg, train=replace(cfg.train, amp=amp))
        self.cfg = cfg
        self.ckdir = ckpt_io.CheckpointDir(self.out / "checkpoints", cfg.train.keep_last)
        check_amp(cfg.train.amp, self.device)
        set_deterministic(cfg.train.deterministic)

        self.train_set, self.val_set = _build_datasets(cfg, ctx, self.log, full_check=resume_state is None)
        self.sampler = EpochBatchSampler(
            len(self.train_set), cfg.optim.batch_size, cfg.train.seed, ctx.rank, ctx.world_size
        )
        self._build_models()
        self.step = 0
        self.position = SamplerPosition()
        self.best_val: float | None = None
        self.best_metric: str | None = None
        self.nonfinite_in_row = 0
        if resume_state is not None:
            self._restore(resume_state, resume_path)
        elif opts.init is not None:
            self._init_from(Path(opts.init), init_state)
        self.generator = wrap_generator(self.model, ctx)
        if self.discriminator is not None:
            broadcast_module(self.discriminator, ctx)
        self.train_step = TrainStep(
            cfg, self.generator, self.discriminator, self.optimizers, self.schedulers, self.scalers, ctx
        )
        self._open_logs(resumed=resume_state is not None)

    # -- setup -------------------------------------------------------------------
    def log(self, text: str, level: int = logging.INFO) -> None:
        """A message of rank 0, through ``logging`` (``savo`` prints it as ``savo: ...`` on stderr)."""
        if self.ctx.is_main:
            log.log(level, "%s", text)

    def _build_models(self) -> None:
        cfg = self.cfg
        # Same seed on every rank: identical initial weights (DDP also broadcasts rank 0's).
        seed_everything(cfg.train.seed)
        model = SequenceModel.from_config(cfg)
        # The discriminator is trained and synchronised on its own (see savo.train.distributed).
        disc = model.discriminator
        model.discriminator = None
        fmt = torch.channels_last if cfg.train.channels_last else torch.preserve_format
        self.model = model.to(self.device, memory_format=fmt)
        self.discriminator = None if disc is None else disc.to(self.device, memory_format=fmt)
        self.optimizers = {"generator": build_generator_optimizer(self.model.parameters(), cfg.optim)}
        self.schedulers = {"generator": build_scheduler(self.optimizers["generator"], cfg.optim)}
        self.scalers = {"generator": make_scaler(cfg.train.amp, self.device)}
        if self.discriminator is not None:
            self.optimizers["discriminator"] = build_discriminator_optimizer(self.discriminator.parameters(), cfg.optim)
            self.schedulers["discriminator"] = build_scheduler(self.optimizers["discriminator"], cfg.optim)
            self.scalers["discriminator"] = make_scaler(cfg.train.amp, self.device)
        # Each rank its own random stream from here on (a resume restores the saved one).
        seed_everything(derive_seed(cfg.train.seed, self.ctx.rank))

    def _restore(self, state: dict[str, Any], path: Path | None) -> None:
        where = str(path)
        try:
            self.model.load_state_dict(state["model"], strict=True)
            if (self.discriminator is None) != (state.get("discriminator") is None):
                raise SavoError(
                    f"{where}: model.use_gan differs between the checkpoint and the config; resume with the run's config"
                )
            if self.discriminator is not None:
                self.discriminator.load_state_dict(state["discriminator"], strict=True)
        except RuntimeError:
            which, state_dict = (
                ("model", state["model"])
                if ckpt_io.state_mismatch(self.model, state["model"]) != "all tensors fit"
                else ("discriminator", state["discriminator"])
            )
            target = self.model if which == "model" else self.discriminator
            raise SavoError(
                f"{where}: the {which} weights do not fit the configured model (another architecture: resume "
                f"with the run's own config): {ckpt_io.state_mismatch(target, state_dict)}"
            ) from None
        for kind in ("optimizers", "schedulers"):
            saved = state.get(kind) or {}
            for name, obj in getattr(self, kind).items():
                if saved.get(name) is not None:
                    try:
                        obj.load_state_dict(saved[name])
                    except (ValueError, KeyError, RuntimeError) as e:
                        raise SavoError(f"{where}: the {name} {kind[:-1]} state does not fit this model ({e})") from None
        saved_scalers = state.get("scalers") or {}
        for name, scaler in self.scalers.items():
            if scaler is not None and saved_scalers.get(name):
                scaler.load_state_dict(saved_scalers[name])
        self.step = int(state["step"])
        if state.get("data_state"):
            self.position = self.sampler.position_from_state(state["data_state"])
        self.best_val = state.get("best_val")
        self.best_metric = state.get("best_metric")
        self.nonfinite_in_row = int(state.get("nonfinite_in_row", 0))
        ranks = state.get("rng_ranks")
        if ranks and len(ranks) == self.ctx.world_size:
            restore_rng_state(ranks[self.ctx.rank])
        elif state.get("rng") is not None:
            restore_rng_state(state["rng"])
        self.log(f"resumed from {where} at step {self.step}")

    def _match_rotation_gain(self, weights: dict[str, Any], state: dict[str, Any], path: Path) -> dict[str, Any]:
        """``weights`` with the rotation head rescaled when the checkpoint was trained with
        another ``model.pose_rotation_gain``, so that the initialised model predicts the
        rotations the checkpoint predicted (the gain multiplies the head's outputs)."""
        stored = state.get("config", {}).get("model", {}).get("pose_rotation_gain", ModelConfig.pose_rotation_gain)
        gain = self.cfg.model.pose_rotation_gain
        keys = [k for k in ("pose_net.rotation.weight", "pose_net.rotation.bias") if k in weights]
        if stored == gain or not keys:
            return weights
        self.log(f"{path}: trained with model.pose_rotation_gain={stored:g}; its rotation head is rescaled by "
                 f"{stored:g}/{gain:g} so that the rotations it predicts stay the same")
        return {**weights, **{k: weights[k] * (float(stored) / gain) for k in keys}}

    def _warn_on_other_depth_range(self, state: dict[str, Any], path: Path) -> None:
        """The sigmoid-to-disparity map depends on ``model.min_depth`` / ``max_depth``, and no
        change of the weights keeps the predicted depths under another range: say so."""
        stored = state.get("config", {}).get("model", {})
        own = self.cfg.model
        old = (stored.get("min_depth", ModelConfig.min_depth), stored.get("max_depth", ModelConfig.max_depth))
        if old != (own.min_depth, own.max_depth):
            self.log(f"{path}: trained with model.min_depth={old[0]:g} model.max_depth={old[1]:g}; under this config's "
                     f"{own.min_depth:g}..{own.max_depth:g} its weights predict other depths at first (pass "
                     f"model.min_depth={old[0]:g} model.max_depth={old[1]:g} to keep them)")

    def _init_from(self, path: Path, state: dict[str, Any] | None = None) -> None:
        state = ckpt_io.load_checkpoint(path) if state is None else state
        weights = state["model"]
        weights = self._match_rotation_gain(weights, state, path)
        self._warn_on_other_depth_range(state, path)
        own = ckpt_io.unwrap(self.model).state_dict()
        fitting = [k for k, v in weights.items() if k in own and getattr(v, "shape", None) == own[k].shape]
        if not fitting:
            raise SavoError(
                f"{path}: none of its {len(weights)} weights fits the configured model (another "
                f"architecture): {ckpt_io.state_mismatch(self.model, weights)}"
            )
        report = ckpt_io.load_weights(self.model, weights)
        self.log(f"initialised the model from {path} (step {state['step']}): {ckpt_io.summarize_keys(report)}")

    def _open_logs(self, resumed: bool) -> None:
        main = self.ctx.is_main
        metrics_path = self.out / "metrics.jsonl"
        if main:
            self.out.mkdir(parents=True, exist_ok=True)
            self.ckdir.remove_temporaries()  # of checkpoint writes a killed run left half done
            save_config(self.cfg, self.out / "config.yaml")
            save_config(self.cfg, self.ckdir.root / "config.yaml")
            if resumed:
                truncate_metrics(metrics_path, self.step)
            elif metrics_path.exists():
                metrics_path.unlink()  # a fresh run in a folder a killed run left without checkpoints
        self.metrics = MetricsLog(metrics_path, enabled=main)
        self.tb = TensorBoardLog(self.out / "tb", enabled=main, purge_step=self.step + 1)
        self.progress = None

    # -- checkpoints ----------------------------------------------------------------
    def _checkpoint(self, per_rank_rng: bool) -> dict[str, Any] | None:
        rng = capture_rng_state()
        ranks = gather_objects(rng, self.ctx) if (per_rank_rng and self.ctx.distributed) else None
        if not self.ctx.is_main:
            return None
        return ckpt_io.make_checkpoint(
            step=self.step,
            config=self.cfg,
            model=self.model,
            discriminator=self.discriminator,
            optimizers=self.optimizers,
            schedulers=self.schedulers,
            scalers={k: v for k, v in self.scalers.items() if v is not None} or None,
            rng=rng,
            rng_ranks=ranks,
            data_state=self.sampler.state(self.position),
            best_val=self.best_val,
            best_metric=self.best_metric,
            world_size=self.ctx.world_size,
            nonfinite_in_row=self.nonfinite_in_row,
        )

    def save_checkpoint(self) -> None:
        state = self._checkpoint(per_rank_rng=True)
        if state is not None:
            self.ckdir.save(state)

    # -- validation -------------------------------------------------------------------
    def run_validation(self) -> dict[str, float] | None:
        """Validation values on rank 0 (None elsewhere or without a validation set)."""
        if self.val_set is None:
            return None
        result = None
        if self.ctx.is_main:
            cfg = self.cfg
            count = cfg.train.val_batches * cfg.optim.batch_size
            batches = val_batches(
                self.val_set,
                evenly_spread(len(self.val_set), count),
                cfg.optim.batch_size,
                cfg.data.num_workers,
                self.device,
                cfg.train.seed,
            )
            result = validate(self.model, batches, cfg, autocast=lambda: autocast_context(cfg.train.amp, self.device))
        barrier(self.ctx)
        return result

    def _maybe_save_best(self, val: dict[str, float]) -> None:
        picked = selection_metric(val)
        if picked is None or not self.ctx.is_main:
            return
        name, value = picked
        if self.best_val is None or self.best_metric != name or value < self.best_val:
            self.best_val, self.best_metric = value, name
            state = self._checkpoint(per_rank_rng=False)
            self.ckdir.save_best(state)

    # -- loop ---------------------------------------------------------------------------
    def run(self) -> TrainResult:
        """Train from ``self.step`` up to ``optim.max_steps``; returns where the run ended.

        The steps: start the progress display (and the ``train.max_minutes`` deadline);
        validate the untrained model (a fresh run); then for every batch: one iteration
        (:meth:`_iterate`), validation when due (:meth:`_validate_when_due`), the logs
        (:meth:`_log_step`), the stop after too many non-finite steps in a row
        (:meth:`_stop_if_nonfinite`), a checkpoint when due (:meth:`_checkpoint_when_due`) and
        the deadline (:meth:`_deadline_reached`); finally a checkpoint of the last step if it
        has none. The loader, the progress display and the logs are closed whatever happens.
        """
        max_steps = self.cfg.optim.max_steps
        deadline = self._start_progress()
        last_saved = self.step if self.ckdir.latest() is not None else None
        batches = None
        try:
            self._validate_untrained()
            batches = self._train_batches()
            t_wait = time.perf_counter()
            while self.step < max_steps:
                self.position, batch = next(batches)
                result, metrics, record = self._iterate(batch, t_wait, self._lr_factor(deadline))
                self._validate_when_due(result, record)
                self._log_step(result, metrics, record, batch)
                self._stop_if_nonfinite(result)
                del result, batch
                if self._checkpoint_when_due():
                    last_saved = self.step
                if self._deadline_reached(deadline):
                    self.log(f"train.max_minutes={self.cfg.train.max_minutes:g} reached: stopping at step {self.step}")
                    break
                t_wait = time.perf_counter()
            if last_saved != self.step and self.nonfinite_in_row == 0:
                self.save_checkpoint()
        finally:
            if batches is not None:
                batches.close()
            self.progress.close()
            self.metrics.close()
            self.tb.close()
        return TrainResult(
            step=self.step,
            out=self.out,
            checkpoint_dir=self.ckdir.root,
            best_val=self.best_val,
            best_metric=self.best_metric,
            is_main=self.ctx.is_main,
        )

    def _start_progress(self) -> float | None:
        """Create the progress display; the ``perf_counter`` deadline of ``train.max_minutes``
        (counted from now; None: no limit)."""
        tc = self.cfg.train
        deadline = time.perf_counter() + 60.0 * tc.max_minutes if tc.max_minutes > 0 else None
        self.progress = Progress(self.cfg.optim.max_steps, self.step, tc.log_every, enabled=self.show, deadline=deadline)
        return deadline

    def _validate_untrained(self) -> None:
        """Step 0 of a fresh run that will train: validate the initial weights (logged as step 0)."""
        if self.step == 0 and self.cfg.optim.max_steps > 0 and self.cfg.train.val_every > 0:
            val = self.run_validation()
            if val is not None:
                self.metrics.write({"step": 0, "val": val, "time": time.time()})
                self.tb.scalars(0, val, "val")

    def _train_batches(self) -> Iterator[tuple[SamplerPosition, ClipBatch]]:
        """The endless training batches from the sampler's current position, on the device."""
        cfg = self.cfg
        return train_batches(self.train_set, self.sampler, self.position, cfg.data.num_workers, self.device, cfg.train.seed)

    def _lr_factor(self, deadline: float | None) -> float:
        """The ``optim.anneal_fraction`` multiplier of the next step: progress is the larger of
        steps / ``optim.max_steps`` and, with a ``train.max_minutes`` deadline, the part of the
        budget spent (counted from this process's start, so a resumed run anneals over what
        its own budget has left). Averaged over the ranks: every rank steps at the same lr."""
        oc = self.cfg.optim
        if oc.anneal_fraction <= 0.0:
            return 1.0
        progress = self.step / max(1, oc.max_steps)
        if deadline is not None:
            budget = 60.0 * self.cfg.train.max_minutes
            spent = mean_scalars({"t": 1.0 - (deadline - time.perf_counter()) / budget}, self.ctx)["t"]
            progress = max(progress, spent)
        return anneal_factor(progress, oc.anneal_fraction, oc.anneal_min)

    def _iterate(
        self, batch: ClipBatch, t_wait: float, lr_factor: float = 1.0
    ) -> tuple[StepResult, dict[str, float], dict[str, Any]]:
        """One training iteration on ``batch`` (``t_wait``: when waiting for it began) at
        ``lr_factor`` x the scheduled lr: (its StepResult, the metrics averaged over the ranks,
        its metrics.jsonl record). Counts the non-finite steps in a row and warns about a
        skipped one."""
        tc = self.cfg.train
        t_start = time.perf_counter()
        result = self.train_step(batch, step=self.step, lr_factor=lr_factor)
        self.step += 1
        step = self.step
        metrics = mean_scalars(result.metrics, self.ctx)
        record: dict[str, Any] = {"step": step, **metrics}
        record["time"] = time.time()
        record["step_time"] = time.perf_counter() - t_start
        record["data_time"] = t_start - t_wait
        if result.skipped:
            self.nonfinite_in_row += 1
            record["skipped"] = True
            record["reason"] = result.reason
            self.log(
                f"step {step} skipped ({result.reason}); "
                f"{self.nonfinite_in_row} in a row (the run stops at {tc.max_nonfinite})",
                logging.WARNING,
            )
        else:
            self.nonfinite_in_row = 0
        return result, metrics, record

    def _validate_when_due(self, result: StepResult, record: dict[str, Any]) -> None:
        """Every ``train.val_every`` good steps: validate, keep ``best.pt``, add ``val`` to the record."""
        tc = self.cfg.train
        if tc.val_every > 0 and self.step % tc.val_every == 0 and not result.skipped:
            val = self.run_validation()
            if val is not None:
                record["val"] = val
                self._maybe_save_best(val)
                self.tb.scalars(self.step, val, "val")

    def _log_step(self, result: StepResult, metrics: dict[str, float], record: dict[str, Any], batch: ClipBatch) -> None:
        """The step's record in metrics.jsonl, its scalars (and images when due) in TensorBoard,
        the progress display."""
        step, tc = self.step, self.cfg.train
        self.metrics.write(record)
        self.tb.scalars(step, {k: v for k, v in metrics.items()}, "train")
        if self.ctx.is_main and tc.image_every > 0 and step % tc.image_every == 0:
            self.tb.images(step, result.outputs, batch)
        summary = {"loss": metrics.get("total", float("nan")), "lr": metrics["lr"]}
        if "val" in record and selection_metric(record["val"]):
            summary["val_" + selection_metric(record["val"])[0]] = selection_metric(record["val"])[1]
        self.progress.update(step, summary)

    def _stop_if_nonfinite(self, result: StepResult) -> None:
        """SavoError after ``train.max_nonfinite`` non-finite steps in a row (naming the last good checkpoint)."""
        tc = self.cfg.train
        if self.nonfinite_in_row >= tc.max_nonfinite:
            latest = self.ckdir.latest() if self.ctx.is_main else None
            kept = f"the last good checkpoint is {latest}" if latest else "no checkpoint was written"
            raise SavoError(
                f"training stopped at step {self.step}: {self.nonfinite_in_row} non-finite steps in a row "
                f"(train.max_nonfinite={tc.max_nonfinite}; last: {result.reason}); {kept}"
            )

    def _checkpoint_when_due(self) -> bool:
        """Save a checkpoint every ``train.ckpt_every`` steps and at the last step, only after a
        good step (a skipped one leaves nothing new to save); whether one was saved."""
        step = self.step
        if self.nonfinite_in_row == 0 and (step % max(1, self.cfg.train.ckpt_every) == 0 or step == self.cfg.optim.max_steps):
            self.save_checkpoint()
            return True
        return False

    def _deadline_reached(self, deadline: float | None) -> bool:
        """Whether ``train.max_minutes`` is over; every rank stops at the same step (the ranks'
        clocks may differ)."""
        return deadline is not None and mean_scalars({"late": float(time.perf_counter() >= deadline)}, self.ctx)["late"] > 0


def train(opts: TrainOptions) -> TrainResult:
    """Run (or resume) training as ``opts`` says; see the module docstring."""
    cfg, state, path = resolve_run(opts)
    init_state = _load_init(opts.init) if (opts.init is not None and state is None) else None
    ctx = init_distributed(cfg.train.device)
    # train.deterministic flips process-wide torch flags; put them back for the caller.
    flags = (
        torch.are_deterministic_algorithms_enabled(),
        torch.backends.cudnn.deterministic,
        torch.backends.cudnn.benchmark,
    )
    try:
        trainer = Trainer(cfg, opts, ctx, state, path, init_state=init_state)
        del state, init_state
        return trainer.run()
    finally:
        set_deterministic(flags[0])
        torch.backends.cudnn.deterministic, torch.backends.cudnn.benchmark = flags[1], flags[2]
        shutdown(ctx)
