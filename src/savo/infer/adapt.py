"""``savo adapt``: self-supervised adaptation to one video, then inference over all of it.

:func:`adapt_to_folder` with :class:`AdaptOptions` (what ``savo adapt`` parses):

1. the checkpoint (``--checkpoint``, default the shipped weights, :mod:`savo.weights`) is
   read; its stored config gives the architecture, the image size, the losses and the
   optimiser settings;
2. the data section is pointed at the input: ``data.kind=folder`` (an image folder) or
   ``video`` (a video file), ``data.root`` the input, the intrinsics from ``--calib`` or
   ``--fx/--fy/--cx/--cy``, or without them estimated from the video's first frames
   (:mod:`savo.infer.stream.calibration`; view synthesis warps with K). No ground truth is read:
   those datasets have none. As for ``savo train`` on a folder or video, the last
   ``max(10 %, one clip)`` frames are held out of training when the video is at least two
   clips long (a shorter one trains and measures on all its frames);
   Before it, the geometric stage (the engine with the checkpoint, ``--camera-height`` when
   given) runs over the video (:mod:`savo.infer.geometric_targets`, cached in
   ``OUT/geometry_targets.npz``): its confident steps (source ``geometric``, weighted by their
   inliers) and its triangulated depths (parallax and forward-backward checked, weighted by
   their sigma) become the clips' targets (:mod:`savo.data.targets`) and three loss terms
   beside the paper's (:mod:`savo.losses.geometric_targets`, :data:`GEOMETRY_WEIGHTS`), in
   the trajectory's units: metres with ``--camera-height``, so the network's depth and
   translation learn that scale. A video with fewer than
   :data:`savo.infer.geometric_targets.MIN_CONFIDENT_STEPS` confident steps (too short, too
   static, no texture) adapts with the paper's losses alone and the summary says so;
3. the photometric error of the checkpoint is measured on the held-out clips
   (:func:`photometric_error`: each frame re-synthesised from its predecessor with the
   predicted depth and pose, L1 + SSIM without the explainability mask, un-augmented, eval mode)
   and, with targets, the network's agreement with them (:func:`geometry_agreement`);
4. ``savo train`` runs with ``--init CHECKPOINT`` semantics (the weights, fresh optimisers,
   step 0) into ``OUT`` for at most ``--minutes`` (``train.max_minutes``; ``optim.max_steps``
   is only a cap, ``--max-steps``), on the GPU when there is one (``--device auto``);
5. both are measured again on the same clips with the adapted weights;
6. :func:`savo.infer.stream.run.infer_to_folder` runs the adapted checkpoint over every frame
   of the input (optionally with ``--camera-height`` for metric outputs).

``OUT`` then holds what ``savo infer`` writes (``depth/``, ``depth_color/``,
``trajectory_kitti.txt``, ``trajectory_tum.txt``, ``trajectory_top.png``, ``calib.txt``,
``summary.json``) and the training run (``config.yaml``, ``metrics.jsonl``,
``checkpoints/last.pt`` = the adapted checkpoint, ``tb/``); ``summary.json`` has an
``adapt`` entry with the photometric error before and after, the networks' agreement with
the geometry on the same held-out frames before and after (:mod:`savo.infer.held_out_geometry`),
the steps and the time taken, and ``geometry_targets`` (the pass's record, the weights, the
network's agreement with its targets before and after).
"""

from __future__ import annotations

import copy
import logging
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from savo import weights
from savo.config import apply_overrides, save_config
from savo.errors import ArgumentError, DataError, SavoError
from savo.infer.stream import writers
from savo.infer.stream.intrinsics import resolve_camera
from savo.infer.stream.options import InferOptions, check_camera_height, check_device
from savo.infer.stream.run import infer_to_folder

# The modules that load torch (datasets, training) are imported where they are used:
# importing this module stays cheap.

__all__ = ["AdaptOptions", "adapt_to_folder", "ADAPT_MAX_STEPS", "FIXED_KEYS", "GEOMETRY_WEIGHTS", "geometry_agreement"]

log = logging.getLogger(__name__)

#: The default cap on training steps (the time budget normally ends the run first).
ADAPT_MAX_STEPS = 100_000

#: ``optim.anneal_fraction`` of an adaptation (a time-budgeted run: without it the last iterate is
#: taken at the full learning rate; measured with the geometric targets, docs/experiments/real_video.md).
ADAPT_ANNEAL_FRACTION = 0.25

#: The geometric targets' loss weights savo adapt trains with (where the checkpoint's config has
#: them off; ``loss.lambda_geo_*=...`` overrides them): a log-depth L1 of 0.2 or a rotation error of
#: 0.2 deg a step weigh about as much as a fifth of the appearance term.
GEOMETRY_WEIGHTS = {"lambda_geo_depth": 0.1, "lambda_geo_rot": 0.1, "lambda_geo_trans": 0.1}

#: Config keys savo adapt sets itself (the rest of the checkpoint's config may be overridden).
FIXED_KEYS = (
    "model.", "data.kind", "data.root", "data.height", "data.width", "data.calib", "data.fx", "data.fy", "data.cx", "data.cy",
    "data.geometry_targets",
)


@dataclass
class AdaptOptions:
    """Arguments of :func:`adapt_to_folder` (the ``savo adapt`` flags)."""

    input: str | Path
    out: str | Path
    checkpoint: str | Path | None = None  # None: the shipped default weights
    calib: str | Path | None = None
    fx: float | None = None
    fy: float | None = None
    cx: float | None = None
    cy: float | None = None
    minutes: float = 10.0
    max_steps: int | None = None
    camera_height: float | None = None
    device: str = "auto"
    seed: int | None = None
    overrides: list[str] = field(default_factory=list)
    save_npy: bool = False
    colormap: bool = True
    plot: bool = True
    fps: float | None = None
    lstm_window: int | None = None
    progress: bool = True
    pose: str = "geometric"  # inference: geometric | network (savo infer --pose)
    # The targets pass and the inference on the geometric stage's finest flow (savo infer --fine-flow):
    # the adapted depth and its targets are better for it (docs/experiments/real_video.md, "Seventh
    # session"); False (--fast-flow): the preset flow, 1.7x faster a frame. The checks against the
    # geometry keep the preset flow either way, so their figures compare between runs.
    fine_flow: bool = True
    geometry_targets: bool = True  # train with the geometric stage's targets (--no-geometry-targets: off)


def check_adapt_arguments(opts: AdaptOptions) -> None:
    """ArgumentError naming the flag for out-of-range or inconsistent arguments (before any work)."""
    m = opts.minutes
    if not (isinstance(m, (int, float)) and not isinstance(m, bool) and math.isfinite(m) and m > 0):
        raise ArgumentError(f"--minutes must be a positive number of minutes, got {m}")
    if opts.max_steps is not None and opts.max_steps < 1:
        raise ArgumentError(f"--max-steps must be at least 1, got {opts.max_steps}")
    manual = [v is not None for v in (opts.fx, opts.fy, opts.cx, opts.cy)]
    if opts.calib is not None and any(manual):
        raise ArgumentError("give either --calib FILE or --fx/--fy/--cx/--cy, not both")
    if opts.calib is None and opts.fx is None and any(manual):
        raise ArgumentError("--fy/--cx/--cy need --fx too")
    for name in ("fx", "fy"):
        v = getattr(opts, name)
        if v is not None and not (math.isfinite(v) and v > 0):
            raise ArgumentError(f"--{name} must be a positive number of pixels, got {v}")
    for name in ("cx", "cy"):
        v = getattr(opts, name)
        if v is not None and not math.isfinite(v):
            raise ArgumentError(f"--{name} must be a finite number of pixels, got {v}")
    # Without intrinsics adapt estimates them before training (its views are warped with K), so a
    # camera height never lacks them here, whichever pose the inference takes.
    check_camera_height(opts.camera_height, opts.calib, opts.fx, pose="geometric")
    if opts.lstm_window is not None and opts.lstm_window < 1:
        raise ArgumentError(f"--lstm-window must be at least 1 frame, got {opts.lstm_window}")
    if opts.fps is not None and not (math.isfinite(opts.fps) and opts.fps > 0):
        raise ArgumentError(f"--fps must be a positive number, got {opts.fps}")
    for text in opts.overrides:
        key = text.split("=", 1)[0].strip()
        if any(key == k or (k.endswith(".") and key.startswith(k)) for k in FIXED_KEYS):
            raise ArgumentError(
                f"override {text!r}: savo adapt takes the architecture and image size from the checkpoint and "
                "the data from --input/--calib/--fx; model.*, data.kind/root/height/width and the intrinsics "
                "cannot be overridden"
            )
    check_device(opts.device)


def adapt_config(stored: dict[str, Any], opts: AdaptOptions, kind: str, where: str, targets: str | Path | None = None):
    """The training config of the adaptation: the checkpoint's ``stored`` config with its
    data section pointed at the input, the time budget and the user's overrides; with
    ``targets`` (a :mod:`savo.data.targets` file) the clips carry them and the loss weights of
    :data:`GEOMETRY_WEIGHTS` are set where the stored config has them off."""
    values = copy.deepcopy(stored)
    data = values.setdefault("data", {})
    for key in ("calib", "fx", "fy", "cx", "cy", "train_sequences", "val_sequences", "flow_cache", "geometry_targets"):
        data[key] = None
    if targets is not None:
        data["geometry_targets"] = str(Path(targets).resolve())
        loss = values.setdefault("loss", {})
        for key, value in GEOMETRY_WEIGHTS.items():
            if not loss.get(key):
                loss[key] = value
    data["kind"] = kind
    data["root"] = str(Path(opts.input).expanduser().resolve())
    if opts.calib is not None:
        data["calib"] = str(Path(opts.calib).expanduser().resolve())
    else:
        data.update(fx=opts.fx, fy=opts.fy, cx=opts.cx, cy=opts.cy)
    optim = values.setdefault("optim", {})
    optim["max_steps"] = int(opts.max_steps or ADAPT_MAX_STEPS)
    optim["anneal_fraction"] = ADAPT_ANNEAL_FRACTION  # an override may set it again
    train = values.setdefault("train", {})
    train["max_minutes"] = float(opts.minutes)
    train["device"] = opts.device
    train["keep_last"] = 1  # one step file (last.pt links to it): adapting needs no history
    if opts.seed is not None:
        train["seed"] = int(opts.seed)
    return apply_overrides(values, list(opts.overrides), f"{where} (stored config) with savo adapt's settings")


def _say(opts: AdaptOptions, text: str) -> None:
    if opts.progress:
        log.info("adapt: %s", text)


def photometric_error(model, cfg, dataset, device) -> dict[str, Any]:
    """How well ``model`` re-synthesises each frame of ``dataset``'s clips from its
    predecessor (its depth and pose warp the predecessor), on an evenly spread, fixed subset
    of the clips (``train.val_batches`` batches; at least one), un-augmented, in eval mode,
    with training's validation (:func:`savo.train.validate.validate`).

    Returns ``error``: ``(1 - alpha) L1 + alpha (1 - SSIM) / 2`` over the valid pixels with
    the explainability mask left out (a model cannot lower it by masking pixels away), its
    two parts ``l1`` and ``ssim`` (the dissimilarity), ``ap_masked`` (the appearance term of
    the training loss: masked, with the mask regulariser) and ``clips``. ``model`` is on ``device``.
    """
    import dataclasses

    import torch

    from savo.train.loader import val_batches
    from savo.train.validate import evenly_spread, validate

    device = torch.device(device)
    count = max(1, int(cfg.train.val_batches)) * int(cfg.optim.batch_size)
    indices = evenly_spread(len(dataset), count)

    def measure(c) -> dict[str, float]:
        batches = val_batches(dataset, indices, c.optim.batch_size, c.data.num_workers, device, c.train.seed)
        return validate(model, batches, c)

    unmasked = measure(dataclasses.replace(cfg, model=dataclasses.replace(cfg.model, use_mask=False)))
    result = {"error": float(unmasked["ap"]), "l1": float(unmasked["pho"]), "ssim": float(unmasked["ssim"])}
    if cfg.model.use_mask:
        result["ap_masked"] = float(measure(cfg)["ap"])
    return result | {"clips": len(indices)}


def geometry_agreement(model, cfg, dataset, device) -> dict[str, Any] | None:
    """How well ``model`` agrees with the geometric targets on ``dataset``'s clips (the same
    evenly spread, un-augmented clips as :func:`photometric_error`, eval mode): ``depth_log_l1``
    the confidence-weighted mean ``|log d - log d*|`` over the pixels with a target, ``rot_deg``
    and ``trans`` the weighted mean rotation angle (degrees) and relative translation difference
    of the consecutive poses against the confident geometric steps, with the
    weights they were taken over (``depth_pixels``: weighted pixels; ``steps``: weighted steps).
    None when the dataset carries no targets."""
    import torch

    from savo.losses.geometric_targets import depth_target_error, pose_target_errors
    from savo.train.loader import val_batches
    from savo.train.validate import evenly_spread

    if getattr(dataset, "targets", None) is None:
        return None
    device = torch.device(device)
    count = max(1, int(cfg.train.val_batches)) * int(cfg.optim.batch_size)
    indices = evenly_spread(len(dataset), count)
    sums = {"depth": 0.0, "rot": 0.0, "trans": 0.0, "w_depth": 0.0, "w_pose": 0.0}
    was_training = model.training
    model.eval()
    try:
        with torch.no_grad():
            for batch in val_batches(dataset, indices, cfg.optim.batch_size, cfg.data.num_workers, device, cfg.train.seed):
                out = model(batch["images"], batch.get("flows"), batch["K"])
                d, wd = depth_target_error(out.depth[0], batch["depth_target"], batch["depth_weight"])
                r, t, wp = pose_target_errors(out.T, batch["pose_target"], batch["pose_weight"])
                sums["depth"] += float(d) * float(wd)
                sums["w_depth"] += float(wd)
                sums["rot"] += float(r) * float(wp)
                sums["trans"] += float(t) * float(wp)
                sums["w_pose"] += float(wp)
    finally:
        model.train(was_training)

    def mean(key: str, w: str) -> float | None:
        return round(sums[key] / sums[w], 5) if sums[w] > 0 else None

    return {
        "depth_log_l1": mean("depth", "w_depth"), "rot_deg": mean("rot", "w_pose"), "trans": mean("trans", "w_pose"),
        "depth_pixels": round(sums["w_depth"], 1), "steps": round(sums["w_pose"], 2), "clips": len(indices),
    }


def _geometry_targets(opts: AdaptOptions, init_path: Path, camera: tuple | None, out: Path,
                      device: str) -> tuple[Path | None, dict[str, Any]]:
    """The geometric pass before training (:mod:`savo.infer.geometric_targets`) with the input's
    ``camera`` (:func:`_camera`): (the targets file, or None where the video gives too few
    confident steps, and the record)."""
    from savo.infer.geometric_targets import MIN_CONFIDENT_STEPS, compute_targets

    if camera is None:
        return None, {"used": False, "reason": "the input delivered no frame"}
    K, distortion = camera
    path = out / "geometry_targets.npz"
    out.mkdir(parents=True, exist_ok=True)
    _say(opts, f"[0/4] the geometric stage over {opts.input} for the training targets")
    targets, record = compute_targets(opts.input, path, init_path, K, camera_height=opts.camera_height, fps=opts.fps,
                                      device=device, distortion=distortion, fine_flow=opts.fine_flow)
    if targets.confident_steps < MIN_CONFIDENT_STEPS:
        reason = (f"only {targets.confident_steps} confident geometric steps (fewer than {MIN_CONFIDENT_STEPS}): "
                  "adapting with the paper's losses alone")
        log.warning("adapt: %s", reason)
        return None, record | {"used": False, "reason": reason, "file": path.name}
    return path, record | {"used": True, "file": path.name}


def adapt_to_folder(opts: AdaptOptions) -> dict[str, Any]:
    """Adapt a checkpoint to one video and write every output (see the module docstring).

    Returns the summary (also in ``OUT/summary.json``). Raises SavoError (ArgumentError,
    DataError, ConfigError) for bad arguments, a missing or unreadable input, calib or
    checkpoint, a video too short for one training clip, an output folder that already
    holds an adaptation.
    """
    import torch

    from savo.data.factory import build_dataset
    from savo.infer.stream.sources import open_source
    from savo.train import checkpoint as ckpt_io
    from savo.train.distributed import resolve_device
    from savo.train.trainer import TrainOptions, train

    check_adapt_arguments(opts)
    out = Path(opts.out)
    source = open_source(opts.input, fps=opts.fps)  # a missing or empty input fails first
    if opts.calib is not None:
        resolve_camera(opts.calib, None, None, None, None, (1, 1), check=False)  # a bad calib file fails before any work
    if out.exists() and not out.is_dir():
        raise DataError(out, "output path exists and is not a folder")
    if ckpt_io.CheckpointDir(out / "checkpoints").has_any():
        raise SavoError(f"{out} already holds an adaptation (checkpoints/); choose another --out")
    calibration = None
    if opts.calib is None and opts.fx is None:
        opts, calibration = _self_calibrated(opts)
    init_path = Path(opts.checkpoint) if opts.checkpoint is not None else weights.default_checkpoint()
    state = ckpt_io.load_checkpoint(init_path)
    plain = adapt_config(state["config"], opts, source.kind, str(init_path))
    device = resolve_device(plain.train.device)
    build_dataset(plain, split="train")  # a video too short for one clip fails here, before the geometric pass
    camera = _camera(opts, source)  # the intrinsics of the geometric pass and of both checks against the geometry
    targets_path, targets_record = None, {"used": False, "reason": "--no-geometry-targets"}
    if opts.geometry_targets:
        targets_path, targets_record = _geometry_targets(opts, init_path, camera, out, str(device))
    cfg = adapt_config(state["config"], opts, source.kind, str(init_path), targets=targets_path)

    train_set = build_dataset(cfg, split="train")
    val_set = build_dataset(cfg, split="val", allow_empty=True)
    held_out = bool(getattr(val_set, "held_out", False))
    if len(val_set) == 0:
        val_set, held_out = build_dataset(cfg, split="train", augment=False), False
    where = "the held-out last frames" if held_out else "all frames (the video is too short to hold frames out)"
    n_frames = source.expected_frames

    _say(opts, f"[1/4] photometric error of {init_path.name} (step {state['step']}) and its agreement with the geometry "
               f"on {where} of {opts.input}")
    model, _ = ckpt_io.load_model(init_path, device)
    before = photometric_error(model, cfg, val_set, device)
    geo_before = geometry_agreement(model, cfg, val_set, device)
    del model, state
    start = val_set.held_out_start if held_out else 0
    geometry_before = _against_geometry(opts, init_path, source, start, camera, device)

    ends = time.strftime("%H:%M:%S", time.localtime(time.time() + 60.0 * opts.minutes))
    _say(
        opts,
        f"[2/4] adapting on {device} for at most {opts.minutes:g} min (until about {ends}): "
        f"{len(train_set)} training clips of {cfg.data.seq_len} frames at {cfg.data.height}x{cfg.data.width}"
        + (f" from {n_frames} frames" if n_frames else ""),
    )
    save_config(cfg, out / "config.yaml")  # creates OUT; the trainer reads it as its --config
    t0 = time.perf_counter()
    result = train(TrainOptions(out=out, config=out / "config.yaml", init=init_path, progress=opts.progress))
    train_seconds = time.perf_counter() - t0
    adapted = result.checkpoint_dir / "last.pt"

    _say(opts, f"[3/4] photometric error after {result.step} steps on the same clips")
    model, _ = ckpt_io.load_model(adapted, device)
    after = photometric_error(model, cfg, val_set, device)
    geo_after = geometry_agreement(model, cfg, val_set, device)
    del model
    if device.type == "cuda":
        torch.cuda.empty_cache()

    _say(opts, f"[4/4] inference over {'all ' + str(n_frames) if n_frames else 'all the'} frames with the adapted weights, "
               f"then their agreement with the geometry on {where}")
    summary = infer_to_folder(
        InferOptions(
            checkpoint=adapted,
            input=opts.input,
            out=out,
            calib=opts.calib,
            fx=opts.fx,
            fy=opts.fy,
            cx=opts.cx,
            cy=opts.cy,
            save_npy=opts.save_npy,
            colormap=opts.colormap,
            plot=opts.plot,
            device=str(device),
            fps=opts.fps,
            lstm_window=opts.lstm_window,
            progress=opts.progress,
            camera_height=opts.camera_height,
            pose=opts.pose,
            fine_flow=opts.fine_flow,
        )
    )
    geometry_after = _against_geometry(opts, adapted, source, start, camera, device)  # after the outputs are on disk
    summary["adapt"] = {
        "initial_checkpoint": str(init_path),
        "adapted_checkpoint": str(adapted.relative_to(out)) if adapted.is_relative_to(out) else str(adapted),
        "config": "config.yaml",
        "metrics": "metrics.jsonl",
        "device": str(device),
        "steps": result.step,
        "max_steps": cfg.optim.max_steps,
        "minutes_budget": float(opts.minutes),
        "train_seconds": round(train_seconds, 1),
        "stopped_by": "max_steps" if result.step >= cfg.optim.max_steps else "time budget",
        "training_clips": len(train_set),
        "image_size": [cfg.data.height, cfg.data.width],
        "data_kind": cfg.data.kind,
        "photometric": {
            "measured_on": where,
            "note": "error: (1 - alpha) L1 + alpha (1 - SSIM) / 2 of each frame re-synthesised from its predecessor "
            "with the predicted depth and pose, without the explainability mask; ap_masked: the appearance term "
            "of the training loss; un-augmented clips, eval mode, the same clips before and after",
            "before": before,
            "after": after,
        },
        "geometry": {
            "measured_on": where,
            "note": "the networks against the geometry of the same frames, the first 300 at most "
            "(savo.infer.held_out_geometry): "
            "rotation_deg, translation_direction_deg: medians over the geometric steps of the angle between the "
            "network's step and the geometric one; depth_log_l1: median over the frames of the mean |log| ratio of "
            "the network's map (median-scaled) to the fused one",
            "before": geometry_before,
            "after": geometry_after,
        },
        "geometry_targets": targets_record
        | {
            "weights": {k: getattr(cfg.loss, k) for k in GEOMETRY_WEIGHTS},
            "training_units": cfg.data.geometry_targets_units,
            "agreement": None
            if geo_before is None
            else {
                "measured_on": where,
                "note": "the network against the geometric stage's targets: depth_log_l1 the confidence-weighted "
                "mean |log d - log d*| over the triangulated pixels, rot_deg / trans the weighted mean rotation "
                "angle (deg) / relative translation difference of the consecutive poses against the confident "
                f"geometric steps; targets in {cfg.data.geometry_targets_units} units",
                "before": geo_before,
                "after": geo_after,
            },
        },
    }
    if calibration is not None:  # the run was given the estimate: the record says where it came from
        summary["intrinsics"] = calibration
    writers.write_summary(out / "summary.json", summary)
    return summary


def _camera(opts: AdaptOptions, source) -> tuple | None:
    """(K, lens distortion or None) of the input's native frames, from ``--calib`` or the
    given (or estimated) fx/fy/cx/cy; None where the input delivers no frame."""
    first = next(iter(source), None)
    if first is None:
        return None
    return resolve_camera(opts.calib, opts.fx, opts.fy, opts.cx, opts.cy, first.image.shape[:2])


def _against_geometry(opts: AdaptOptions, checkpoint: Path, source, start: int, camera, device) -> dict[str, Any]:
    """:func:`savo.infer.held_out_geometry.network_against_geometry` of ``checkpoint`` on the
    frames of ``source`` from ``start`` on (the held-out ones), with ``camera`` (:func:`_camera`)."""
    from savo.infer.held_out_geometry import network_against_geometry

    if camera is None:
        return {"steps": 0, "frames": 0}
    K, distortion = camera
    return network_against_geometry(checkpoint, source, start, K, distortion=distortion, device=str(device),
                                    camera_height=opts.camera_height)


def _self_calibrated(opts: AdaptOptions) -> tuple[AdaptOptions, dict[str, Any]]:
    """No intrinsics given: the video's own (:func:`savo.infer.stream.calibration.calibrate_input`,
    the prior fx = 0.7 x width where its motion does not show the focal length), for the
    training's view synthesis and the inference after it; with their record for the summary."""
    import dataclasses

    from savo.infer.engine.self_calibration import intrinsics_record
    from savo.infer.stream.calibration import calibrate_input, prior_metres_note

    _say(opts, f"[0/4] no intrinsics given: estimating them from the first frames of {opts.input}")
    cal = calibrate_input(opts.input, fps=opts.fps)
    K = cal.K
    if cal.estimate.observed:
        log.info("intrinsics estimated from the video (%d frames): fx = fy = %.1f, cx = %.1f, cy = %.1f",
                 cal.frames, K[0, 0], K[0, 2], K[1, 2])
    else:
        log.warning("no intrinsics given and %s: training and inference use the prior fx = %.1f (0.7 x width); "
                    "give --calib or --fx for a better model%s", cal.estimate.reason, K[0, 0], prior_metres_note(opts.camera_height))
    given = dataclasses.replace(opts, fx=float(K[0, 0]), fy=float(K[1, 1]), cx=float(K[0, 2]), cy=float(K[1, 2]))
    return given, intrinsics_record(K, cal.estimate.source, cal)
