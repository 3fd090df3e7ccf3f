"""One training iteration: the GAN step order, mixed precision, gradient checks.

Per iteration (Sec. 3.5 / 4.1):

1. generator forward over the batch of clips;
2. if ``model.use_gan``: discriminator update (SGD) on the *detached* synthesised views;
3. generator update (Adam) on ``L_final``, whose GAN term runs the just-updated
   discriminator with frozen weights.

A non-finite loss or gradient skips the corresponding update (no optimiser step; under
fp16 the GradScaler's own inf/NaN skipping is left alone and not counted), the BatchNorm
statistics are put back as they were before the iteration, and the iteration is
reported with ``skipped=True``. In multi-process runs the decision is taken
jointly (any rank non-finite -> all skip), so ranks never diverge or deadlock.
The LR schedules advance every iteration, skipped or not (the schedule is on iterations).
"""

from __future__ import annotations

import contextlib
import math
import warnings
from dataclasses import dataclass, field
from typing import Any

import torch

from savo.config import AmpMode, Config
from savo.errors import ConfigError
from savo.losses.total import compute_discriminator_loss, compute_generator_losses
from savo.models.batch import ClipBatch
from savo.models.outputs import SequenceOutputs
from savo.train.distributed import DistContext, all_reduce_gradients, any_true, broadcast_module
from savo.train.optim import clip_and_check, current_lr, scaled_lr
from savo.utils.precision import bf16_is_fast


@dataclass
class StepResult:
    metrics: dict[str, float]
    skipped: bool
    reason: str | None
    outputs: SequenceOutputs | None = field(repr=False, default=None)


def autocast_context(amp: AmpMode, device: torch.device):
    """The autocast context of a resolved ``train.amp`` (none | bf16 | fp16) on ``device``."""
    if amp == "auto":
        raise ValueError("autocast_context: resolve train.amp=auto first (resolve_amp)")
    if amp == "none":
        return contextlib.nullcontext()
    dtype = torch.bfloat16 if amp == "bf16" else torch.float16
    return torch.autocast(device_type=device.type, dtype=dtype)


def resolve_amp(amp: AmpMode, device: torch.device) -> tuple[AmpMode, str]:
    """(the mode a run uses, why): ``auto`` becomes ``bf16`` where bf16 is faster
    (:func:`savo.utils.precision.bf16_is_fast`), else ``none``; the others stay."""
    if amp != "auto":
        return amp, "requested"
    fast, why = bf16_is_fast(device)
    return ("bf16" if fast else "none"), why


def check_amp(amp: AmpMode, device: torch.device) -> None:
    if amp == "auto":
        raise ValueError("check_amp: resolve train.amp=auto first (resolve_amp)")
    if amp == "fp16" and device.type != "cuda":
        raise ConfigError(f"train.amp=fp16 needs a CUDA device (training on {device}); use train.amp=bf16 or none")


def make_scaler(amp: AmpMode, device: torch.device) -> torch.amp.GradScaler | None:
    return torch.amp.GradScaler(device.type) if amp == "fp16" else None


def _finite(t: torch.Tensor) -> bool:
    return bool(torch.isfinite(t.detach()).all())


class TrainStep:
    """Callable running one iteration on a batch already on the device.

    Args:
        cfg: resolved config.
        generator: the SequenceModel without its discriminator (possibly DDP-wrapped).
        discriminator: the Discriminator or None (``model.use_gan`` off).
        optimizers / schedulers / scalers: dicts keyed ``generator`` / ``discriminator``.
        ctx: distributed context.
    """

    def __init__(
        self,
        cfg: Config,
        generator: torch.nn.Module,
        discriminator: torch.nn.Module | None,
        optimizers: dict[str, torch.optim.Optimizer | None],
        schedulers: dict[str, Any],
        scalers: dict[str, torch.amp.GradScaler | None],
        ctx: DistContext,
    ):
        self.cfg = cfg
        self.generator = generator
        self.discriminator = discriminator
        self.opt_g = optimizers["generator"]
        self.opt_d = optimizers.get("discriminator")
        self.sched_g = schedulers["generator"]
        self.sched_d = schedulers.get("discriminator")
        self.scaler_g = scalers.get("generator")
        self.scaler_d = scalers.get("discriminator")
        self.ctx = ctx
        self.device = ctx.device
        self.g_params = [p for group in self.opt_g.param_groups for p in group["params"]]
        self.d_params = [] if self.opt_d is None else [p for group in self.opt_d.param_groups for p in group["params"]]

    def _backward_and_step(
        self,
        loss: torch.Tensor,
        opt: torch.optim.Optimizer,
        params: list,
        scaler,
        reduce_manually: bool,
        lr_factor: float = 1.0,
    ) -> tuple[float, bool]:
        """Backward, (all-reduce), clip, step at ``lr_factor`` x the scheduled lr.
        Returns (grad norm, stepped)."""
        opt.zero_grad(set_to_none=True)
        if scaler is not None:
            scaler.scale(loss).backward()
        else:
            loss.backward()
        if reduce_manually:
            all_reduce_gradients(params, self.ctx)
        if scaler is not None:
            scaler.unscale_(opt)
            norm, _ = clip_and_check(params, self.cfg.optim.grad_clip)
            with scaled_lr(opt, lr_factor):
                scaler.step(opt)  # skips by itself on inf/NaN gradients (normal while fp16 scales calibrate)
            scaler.update()
            return norm, True
        # Gradients are identical on every rank after the reduction, so this decision is too.
        norm, finite = clip_and_check(params, self.cfg.optim.grad_clip)
        if finite:
            with scaled_lr(opt, lr_factor):
                opt.step()
        return norm, finite

    def __call__(self, batch: ClipBatch, step: int = 0, lr_factor: float = 1.0) -> StepResult:
        """One iteration on ``batch``; ``step`` is the number of iterations done before it
        (it sets the trajectory-consistency warm-up, ``loss.tc_warmup_steps``); both
        optimisers step at ``lr_factor`` x their scheduled lr (``optim.anneal_fraction``)."""
        amp = self.cfg.train.amp
        # BatchNorm statistics move during the forward passes; a skipped step must not keep
        # statistics of a non-finite forward (they would poison every later step).
        buffers = [b for m in (self.generator, self.discriminator) if m is not None for b in m.buffers()]
        saved_buffers = [b.detach().clone() for b in buffers]
        self.generator.train()
        metrics: dict[str, float] = {}
        reasons: list[str] = []
        with autocast_context(amp, self.device):
            outputs = self.generator(batch["images"], batch.get("flows"), batch["K"])

        d_losses = {}
        if self.discriminator is not None:
            self.discriminator.train()
            with autocast_context(amp, self.device):
                d_losses = compute_discriminator_loss(self.discriminator, outputs, batch)
            if any_true(not _finite(d_losses["gan_d"]), self.ctx):
                reasons.append("non-finite discriminator loss")
            else:
                norm, stepped = self._backward_and_step(
                    d_losses["gan_d"], self.opt_d, self.d_params, self.scaler_d, reduce_manually=True, lr_factor=lr_factor
                )
                metrics["grad_norm_d"] = norm
                if not stepped:
                    reasons.append("non-finite discriminator gradients")

        with autocast_context(amp, self.device):
            g_losses = compute_generator_losses(outputs, batch, self.cfg, discriminator=self.discriminator, step=step)
        total = g_losses["total"]
        if any_true(not _finite(total), self.ctx):
            reasons.append("non-finite generator loss")
        else:
            # DDP averages the generator's gradients during backward.
            norm, stepped = self._backward_and_step(
                total, self.opt_g, self.g_params, self.scaler_g, reduce_manually=False, lr_factor=lr_factor
            )
            metrics["grad_norm"] = norm
            if not stepped:
                reasons.append("non-finite generator gradients")

        if reasons:
            with torch.no_grad():
                for b, saved in zip(buffers, saved_buffers):
                    b.copy_(saved)
        if self.discriminator is not None:
            # BatchNorm statistics of D move in both passes; keep them rank 0's everywhere.
            broadcast_module(self.discriminator, self.ctx, buffers_only=True)

        metrics["lr"] = current_lr(self.opt_g) * lr_factor
        if self.opt_d is not None:
            metrics["lr_d"] = current_lr(self.opt_d) * lr_factor
        with warnings.catch_warnings():
            # A skipped first iteration makes torch warn that the schedule moved before the optimiser.
            warnings.filterwarnings("ignore", message=r"Detected call of `lr_scheduler.step\(\)`")
            for scheduler in (self.sched_g, self.sched_d):
                if scheduler is not None:
                    scheduler.step()

        for name, value in {**g_losses, **d_losses}.items():
            v = float(value.detach().float())
            metrics[name] = v if math.isfinite(v) else float("nan")
        return StepResult(metrics, bool(reasons), "; ".join(reasons) or None, outputs)
