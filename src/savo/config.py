"""Configuration: dataclasses, YAML presets and dotted command-line overrides.

A preset is a YAML file whose top-level keys are the sections below (``model``,
``loss``, ``data``, ``optim``, ``train``); a preset may name another one to start
from with ``base: other.yaml`` (relative to its own folder). Overrides are
``section.key=value`` strings whose value is parsed as YAML
(``model.use_gan=false``, ``data.seq_len=5``, ``loss.tc_spans=[2,4]``).
Unknown keys are errors, so a typo never silently trains the wrong model.

The resolved config is saved beside every checkpoint (``config.yaml``).
"""

from __future__ import annotations

import dataclasses
import logging
import math
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import yaml

from savo.errors import ConfigError

PRESET_DIR = Path(__file__).resolve().parent / "configs"

log = logging.getLogger(__name__)

#: The savo commit whose code last held the options of :data:`RETIRED_OPTIONS`.
RETIRED_IN = "595d16d"

_ANY = object()

#: Options that were measured and not adopted and whose code was removed
#: (docs/removed_options.md): dotted key -> its off value (``_ANY``: every value is off, a
#: schedule of a removed weight). A stored config (a checkpoint of an older savo) or a preset
#: that holds the off value loads as before, the key dropped; another value is a ConfigError
#: naming the option and the commit where its code last lived.
RETIRED_OPTIONS: dict[str, Any] = {
    "model.depth_uses_flow": False,
    "model.pose_init_forward": 0.0,
    "loss.lambda_epi": 0.0,
    "loss.epi_start_step": _ANY,
    "loss.epi_ramp_steps": _ANY,
    "loss.automask": False,
    "loss.min_reproj": False,
    "loss.lambda_ap_back": 0.0,
    "loss.lambda_gc": 0.0,
    "loss.warp_resolution": "full",
    "loss.ap_span_pose": "composed",
    "data.flip_prob": 0.0,
    "optim.ema_decay": 0.0,
}

# The choices of the string fields, each a Literal type and the tuple of its values (for the
# checks and messages at run time; the tuple is read off the Literal, so the two cannot drift).

#: ``train.amp``: mixed precision of training (``none``: float32).
AmpMode = Literal["none", "bf16", "fp16", "auto"]
AMP_MODES: tuple[AmpMode, ...] = typing.get_args(AmpMode)

#: ``model.pose_norm`` / ``flow_norm`` / ``depth_norm``: the normalisation layers of an encoder:
#: ``batch`` (the paper's default reading), ``group`` (GroupNorm: per sample, so a clip's pose
#: does not depend on which clips share its batch) and ``none`` (conv with bias, as SfMLearner's
#: pose net). :mod:`savo.models.layers` re-exports both names.
Norm = Literal["batch", "group", "none"]
NORMS: tuple[Norm, ...] = typing.get_args(Norm)

#: ``data.flow_method``: the classic optical flow of consecutive frames (:mod:`savo.data.flow`):
#: OpenCV's Farneback (the paper's reading) or its DIS flow (Kroeger et al. 2016).
FlowMethod = Literal["farneback", "dis"]
FLOW_METHODS: tuple[FlowMethod, ...] = typing.get_args(FlowMethod)

#: ``data.kind``: the dataset classes of :func:`savo.data.factory.dataset_class`.
DataKind = Literal["synthetic", "kitti_raw", "kitti_odometry", "cityscapes", "folder", "video"]
DATASET_KINDS: tuple[DataKind, ...] = typing.get_args(DataKind)


@dataclass
class ModelConfig:
    """Networks of Sec. 3 / 4.1. Each ``use_*`` switch removes its component entirely."""

    use_code: bool = True  # FlowEncoder + code input of DepthNet (and PoseMaskNet)
    use_lstm: bool = True  # CodeLSTM refining the codes along the sequence (needs use_code)
    use_gan: bool = True  # Discriminator and the conditional GAN loss
    use_tc: bool = True  # trajectory-consistency loss (extra direct pose predictions)
    use_mask: bool = True  # explainability mask decoder of PoseMaskNet
    pose_uses_code: bool = True  # PoseMaskNet also sees (c'_a, c'_b) at its bottleneck
    pose_uses_flow: bool = False  # PoseMaskNet also sees the pair's Farneback flow (2 more input channels)
    # Normalisation layers (batch | group | none) of PoseMaskNet, FlowEncoder and DepthNet.
    pose_norm: Norm = "batch"
    flow_norm: Norm = "batch"
    depth_norm: Norm = "batch"
    code_dim: int = 128
    lstm_hidden: int = 128
    lstm_layers: int = 1
    # Channel widths of the 6 stride-2 encoder layers (shared by FlowEncoder, DepthNet,
    # PoseMaskNet's encoder and the Discriminator).
    encoder_channels: list[int] = field(default_factory=lambda: [32, 64, 128, 256, 512, 512])
    num_scales: int = 4
    min_depth: float = 0.1
    max_depth: float = 100.0
    # The depth an untrained DepthNet predicts (its output bias); None: the sigmoid's midpoint
    # (about 2 x min_depth), the usual initialisation. See savo.models.depth_net.
    depth_init: float | None = None
    pose_scale: float = 0.01  # small initial pose outputs, as SfMLearner
    # The rotation outputs are scaled by pose_scale x pose_rotation_gain (1: one scale, the
    # paper's reading): a larger gain lets the rotation move faster than the translation.
    pose_rotation_gain: float = 1.0

    @property
    def reads_flow(self) -> bool:
        """Whether the networks read optical flow: the flow codes, or PoseMaskNet's flow input."""
        return self.use_code or self.pose_uses_flow


@dataclass
class LossConfig:
    """Losses of Sec. 3.6: L_final = l_ap L_ap + l_smo L_smo + l_tc L_TC + l_gan L_GAN."""

    lambda_ap: float = 0.75
    lambda_smo: float = 0.1
    lambda_tc: float = 0.14
    lambda_gan: float = 0.01
    alpha_ssim: float = 0.85
    ssim_window: int = 10
    mask_reg_weight: float = 0.2
    tc_spans: list[int] = field(default_factory=lambda: [2, 4, 8])
    tc_window: int = 8
    smooth_on_disparity: bool = True
    # lambda_tc grows linearly from 0 to its value over the first tc_warmup_steps steps
    # (0: full weight from step 0, the paper's literal form).
    tc_warmup_steps: int = 0
    # Weight of the appearance loss of the long-span pairs (i, i+span) of loss.tc_spans, frame i
    # warped into frame i+span with the composed consecutive poses, finest scale, no mask (not
    # in the paper: 0): a longer baseline shows the rotation and the translation's direction
    # several times larger than one frame's motion.
    lambda_ap_span: float = 0.0
    # Weight of a smooth-motion prior (savo.losses.motion_smoothness; not in the paper: 0):
    # the relative change of the translation between consecutive steps of a clip. It ramps
    # up linearly over accel_warmup_steps (0: full weight from step 0).
    lambda_accel: float = 0.0
    accel_warmup_steps: int = 300
    # Weight of a no-sideslip prior for a camera on a car (savo.losses.no_slip; not in the
    # paper: 0): each step's horizontal translation along the chord of its own turn. It
    # ramps up linearly over slip_warmup_steps (0: full weight from step 0).
    lambda_slip: float = 0.0
    slip_warmup_steps: int = 300
    # Weights of the geometric targets (savo.losses.geometric_targets; not in the paper: 0, off;
    # savo adapt sets them): the log depth's weighted L1 against the triangulated depth, the
    # consecutive poses' rotation angle (degrees) and translation difference (the targets'
    # units: metres with --camera-height) against the geometric stage's confident steps.
    lambda_geo_depth: float = 0.0
    lambda_geo_rot: float = 0.0
    lambda_geo_trans: float = 0.0


@dataclass
class SynthConfig:
    """The built-in synthetic world, rendered on first use when ``data.kind`` is synthetic."""

    sequences: int = 6
    frames: int = 120
    seed: int = 0
    val_sequences: int = 1


@dataclass
class DataConfig:
    kind: DataKind = "synthetic"  # synthetic | kitti_raw | kitti_odometry | cityscapes | folder | video
    root: str | None = None
    height: int = 128
    width: int = 416
    seq_len: int = 15
    clip_stride: int = 1  # frames between the starts of consecutive training clips
    frame_step: int = 1  # temporal subsampling of the video
    camera: str = "image_2"  # kitti_odometry: image_2 (colour) or image_0 (grey)
    train_sequences: list[str] | None = None  # None: the dataset's standard training split
    val_sequences: list[str] | None = None  # None: the dataset's standard held-out split
    calib: str | None = None  # folder/video: a calib file (KITTI P-lines or 3x3 K)
    fx: float | None = None
    fy: float | None = None
    cx: float | None = None
    cy: float | None = None
    augment: bool = True
    rotation_deg: float = 5.0
    zoom_max: float = 1.15
    color_jitter: float = 0.2
    # farneback | dis (FLOW_METHODS): which classic flow feeds the FlowEncoder (and the pose
    # net's flow input); a checkpoint's inference uses the method it was trained with.
    flow_method: FlowMethod = "farneback"
    flow_cache: str | None = None
    # folder/video: the geometric stage's targets of the frames (savo.data.targets; savo adapt writes it)
    geometry_targets: str | None = None
    # their units: model (divided by the file's metres per model unit: the network keeps its own
    # scale and learns the geometry's shape and its scale consistency) | metres (as measured)
    geometry_targets_units: str = "model"
    num_workers: int = 2
    cache_dir: str | None = None  # where the synthetic world is rendered (default ~/.cache/savo)
    synth: SynthConfig = field(default_factory=SynthConfig)


@dataclass
class OptimConfig:
    lr: float = 1e-4
    beta1: float = 0.9
    beta2: float = 0.99
    weight_decay: float = 3e-4
    # AdamW's decoupled decay for the generator (false: the paper's coupled L2 in Adam).
    decoupled_weight_decay: bool = False
    lr_step: int = 15000
    lr_gamma: float = 0.5
    disc_lr: float = 1e-4
    disc_momentum: float = 0.9
    batch_size: int = 4
    max_steps: int = 100000
    grad_clip: float | None = None
    # Final annealing (0: off, the paper's plain step schedule): over the last anneal_fraction
    # of the run - by steps (max_steps) or by time (train.max_minutes), whichever is further -
    # both learning rates fall along a half cosine to anneal_min x the scheduled value.
    anneal_fraction: float = 0.0
    anneal_min: float = 0.05


@dataclass
class TrainConfig:
    seed: int = 0
    device: str = "auto"  # auto | cpu | cuda | cuda:N
    # none | bf16 | fp16 | auto (bf16 where it is faster: savo.utils.precision.bf16_is_fast)
    amp: AmpMode = "none"
    channels_last: bool = False
    deterministic: bool = False
    log_every: int = 10
    image_every: int = 500
    ckpt_every: int = 1000
    keep_last: int = 3
    val_every: int = 1000
    val_batches: int = 8
    max_nonfinite: int = 10
    # Wall-clock limit of the training loop in minutes (0: none): the run stops after the step
    # that reaches it (before optim.max_steps) and saves its checkpoint (savo demo's budget).
    max_minutes: float = 0.0


@dataclass
class Config:
    model: ModelConfig = field(default_factory=ModelConfig)
    loss: LossConfig = field(default_factory=LossConfig)
    data: DataConfig = field(default_factory=DataConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    train: TrainConfig = field(default_factory=TrainConfig)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def validate(self) -> "Config":
        self._check_ranges()
        m, d = self.model, self.data
        if m.use_lstm and not m.use_code:
            raise ConfigError("model.use_lstm=true needs model.use_code=true (the LSTM refines the flow codes)")
        if d.height % 32 or d.width % 32 or d.height < 64 or d.width < 64:
            raise ConfigError(
                f"data.height and data.width must be multiples of 32 and at least 64; got {d.height}x{d.width}"
            )
        if d.seq_len < 2:
            raise ConfigError(f"data.seq_len must be at least 2, got {d.seq_len}")
        if m.use_tc and max(self.loss.tc_spans) >= d.seq_len:
            raise ConfigError(
                f"loss.tc_spans {self.loss.tc_spans} needs data.seq_len > {max(self.loss.tc_spans)}; "
                f"got {d.seq_len} (or set model.use_tc=false)"
            )
        if self.loss.lambda_ap_span > 0 and min(self.loss.tc_spans) >= d.seq_len:
            raise ConfigError(
                f"loss.lambda_ap_span warps the pairs of loss.tc_spans {self.loss.tc_spans}, and none fits a clip of "
                f"data.seq_len={d.seq_len} frames (or set loss.lambda_ap_span=0)"
            )
        if d.flow_method not in FLOW_METHODS:
            raise ConfigError(f"data.flow_method must be farneback or dis, got {d.flow_method!r}")
        for key in ("pose_norm", "flow_norm", "depth_norm"):
            if getattr(m, key) not in NORMS:
                raise ConfigError(f"model.{key} must be batch, group or none, got {getattr(m, key)!r}")
        if self.train.amp not in AMP_MODES:
            raise ConfigError(f"train.amp must be none, bf16, fp16 or auto, got {self.train.amp!r}")
        return self

    # (section.key, lowest allowed value, what it means) of the counts and sizes.
    _AT_LEAST = (
        ("data.frame_step", 1, ""),
        ("data.clip_stride", 1, ""),
        ("data.num_workers", 0, " (0: load in the training process)"),
        ("data.synth.sequences", 1, ""),
        ("data.synth.frames", 1, ""),
        ("data.synth.val_sequences", 0, ""),
        ("model.code_dim", 1, ""),
        ("model.lstm_hidden", 1, ""),
        ("model.lstm_layers", 1, ""),
        ("model.num_scales", 1, ""),
        ("loss.ssim_window", 1, ""),
        ("loss.tc_window", 1, ""),
        ("loss.tc_warmup_steps", 0, " (0: no warm-up)"),
        ("loss.accel_warmup_steps", 0, " (0: no warm-up)"),
        ("loss.slip_warmup_steps", 0, " (0: no warm-up)"),
        ("optim.batch_size", 1, ""),
        ("optim.max_steps", 0, " (0: only the untrained checkpoint)"),
        ("optim.lr_step", 1, ""),
        ("train.log_every", 1, ""),
        ("train.image_every", 0, " (0: no images)"),
        ("train.ckpt_every", 1, ""),
        ("train.keep_last", 1, ""),
        ("train.val_every", 0, " (0: no validation)"),
        ("train.val_batches", 0, ""),
        ("train.max_nonfinite", 1, ""),
    )
    # Real numbers that must be > 0, and those that must be >= 0.
    _POSITIVE = ("model.min_depth", "model.max_depth", "model.pose_scale", "model.pose_rotation_gain", "optim.lr", "optim.disc_lr", "optim.lr_gamma")
    _NON_NEGATIVE = ("train.max_minutes", "optim.weight_decay", "data.rotation_deg", "data.color_jitter", "loss.lambda_ap_span", "loss.lambda_accel", "loss.lambda_slip")

    def _get(self, dotted: str) -> Any:
        node: Any = self
        for part in dotted.split("."):
            node = getattr(node, part)
        return node

    def _check_ranges(self) -> None:
        for key, lo, note in self._AT_LEAST:
            value = self._get(key)
            if value < lo:
                raise ConfigError(f"{key} must be an integer >= {lo}{note}, got {value}")
        for key in self._POSITIVE:
            value = self._get(key)
            if not (math.isfinite(value) and value > 0):
                raise ConfigError(f"{key} must be a positive number, got {value}")
        for key in self._NON_NEGATIVE:
            value = self._get(key)
            if not (math.isfinite(value) and value >= 0):
                note = " (0: no limit)" if key == "train.max_minutes" else ""
                raise ConfigError(f"{key} must be a number >= 0{note}, got {value}")
        if self.model.max_depth <= self.model.min_depth:
            raise ConfigError(
                f"model.max_depth must be larger than model.min_depth, got {self.model.max_depth} <= {self.model.min_depth}"
            )
        d0 = self.model.depth_init
        if d0 is not None and not self.model.min_depth < d0 < self.model.max_depth:
            raise ConfigError(
                f"model.depth_init must lie between model.min_depth and model.max_depth ({self.model.min_depth}, "
                f"{self.model.max_depth}) or be null, got {d0}"
            )
        if self.data.zoom_max < 1.0:
            raise ConfigError(f"data.zoom_max must be >= 1 (1: no zoom), got {self.data.zoom_max}")
        for key in ("optim.anneal_fraction", "optim.anneal_min"):
            value = self._get(key)
            if not (math.isfinite(value) and 0.0 <= value <= 1.0):
                raise ConfigError(f"{key} must be a number in [0, 1], got {value}")
        if self.optim.grad_clip is not None and not (math.isfinite(self.optim.grad_clip) and self.optim.grad_clip > 0):
            raise ConfigError(
                f"optim.grad_clip must be a positive number or null (no clipping), got {self.optim.grad_clip}"
            )
        if not self.model.encoder_channels or any(
            not isinstance(c, int) or isinstance(c, bool) or c < 1 for c in self.model.encoder_channels
        ):
            raise ConfigError(f"model.encoder_channels must be positive integers, got {self.model.encoder_channels}")
        spans = self.loss.tc_spans
        if not spans or any(not isinstance(c, int) or isinstance(c, bool) or c < 1 for c in spans):
            raise ConfigError(f"loss.tc_spans must be a list of integers >= 1, got {self.loss.tc_spans}")


def _from_dict(cls, values: dict[str, Any], where: str):
    if not isinstance(values, dict):
        raise ConfigError(f"{where}: expected a mapping, got {type(values).__name__}")
    known = {f.name: f for f in dataclasses.fields(cls)}
    hints = typing.get_type_hints(cls)
    kwargs = {}
    for key, value in values.items():
        if key not in known:
            raise ConfigError(f"{where}: unknown key {key!r} (known: {', '.join(sorted(known))})")
        default = getattr(cls(), key)
        if dataclasses.is_dataclass(default):
            kwargs[key] = _from_dict(type(default), value, _join(where, key))
        else:
            kwargs[key] = _coerce_typed(value, default, hints.get(key), _join(where, key))
    return cls(**kwargs)


_TYPE_NAMES = {bool: "true or false", int: "int", float: "float", str: "str", list: "list"}


def _coerce_typed(value: Any, default: Any, hint: Any, where: str) -> Any:
    """``value`` as the field's declared type (``hint``); a ConfigError naming the key and the
    expected type otherwise. ``None`` (YAML ``null`` or an empty override) only where the
    field allows it."""
    union = typing.get_origin(hint) in (typing.Union, types.UnionType)
    args = typing.get_args(hint) if union else ()
    optional = type(None) in args
    base = next((typing.get_origin(a) or a for a in args if a is not type(None)), typing.get_origin(hint) or hint)
    expected = _TYPE_NAMES.get(base, getattr(base, "__name__", str(base)))
    if value is None:
        if optional or default is None:
            return None
        raise ConfigError(f"{where}: expected {expected}, got no value (null)")
    if default is not None or base not in _TYPE_NAMES:
        return _coerce(value, default, where)
    # A field whose default is None: coerce to its declared type.
    try:
        if base is float and not isinstance(value, bool):
            return float(value)
        if base is str and isinstance(value, (str, int, float)) and not isinstance(value, bool):
            return str(value)
        if isinstance(value, base) and not (base is int and isinstance(value, bool)):
            return value
    except (TypeError, ValueError):
        pass
    raise ConfigError(f"{where}: expected {expected} or null, got {value!r}")


def _join(where: str, key: str) -> str:
    # "file.yaml: data.seq_len" - the source, then the dotted key.
    return f"{where}.{key}" if where.endswith(tuple("abcdefghijklmnopqrstuvwxyz_0123456789")) and ": " in where else f"{where}: {key}"


def _coerce(value: Any, default: Any, where: str) -> Any:
    if value is None or default is None:
        return value
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: expected true or false, got {value!r}")
        return value
    if isinstance(default, float) and not isinstance(value, bool):
        # YAML 1.1 reads '3e-4' (no dot) as a string; accept any float spelling.
        try:
            return float(value)
        except (TypeError, ValueError):
            pass
    if isinstance(default, int) and isinstance(value, int) and not isinstance(value, bool):
        return value
    if isinstance(default, str) and isinstance(value, str):
        return value
    if isinstance(default, list) and isinstance(value, list):
        return value
    raise ConfigError(f"{where}: expected {type(default).__name__}, got {value!r}")


def _merge(base: dict, update: dict) -> dict:
    out = dict(base)
    for k, v in update.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = _merge(out[k], v)
        else:
            out[k] = v
    return out


def resolve_preset(name_or_path: str | Path) -> Path:
    """A path to a YAML file, or a preset name (``paper``, ``cpu``, ``ablation/baseline``)."""
    p = Path(name_or_path)
    if p.is_file():
        return p
    candidate = PRESET_DIR / (str(name_or_path) if str(name_or_path).endswith(".yaml") else f"{name_or_path}.yaml")
    if candidate.is_file():
        return candidate
    presets = sorted(str(q.relative_to(PRESET_DIR).with_suffix("")) for q in PRESET_DIR.rglob("*.yaml"))
    raise ConfigError(f"{name_or_path}: no such config file or preset (presets: {', '.join(presets)})")


def _load_yaml_chain(path: Path, seen: tuple[Path, ...] = ()) -> dict:
    path = path.resolve()
    if path in seen:
        raise ConfigError(f"{path}: 'base' chain loops back on itself")
    try:
        raw = yaml.safe_load(path.read_text()) or {}
    except OSError as e:
        raise ConfigError(f"{path}: cannot read config ({e.strerror})") from None
    except yaml.YAMLError as e:
        raise ConfigError(f"{path}: not valid YAML ({str(e).splitlines()[0]})") from None
    if not isinstance(raw, dict):
        raise ConfigError(f"{path}: a config must be a mapping of sections")
    base = raw.pop("base", None)
    if base is None:
        return raw
    base_path = (path.parent / base) if not Path(base).is_absolute() else Path(base)
    if not base_path.is_file():
        base_path = resolve_preset(base)
    return _merge(_load_yaml_chain(base_path, seen + (path,)), raw)


def parse_override(text: str) -> tuple[list[str], Any]:
    if "=" not in text:
        raise ConfigError(f"override {text!r}: expected section.key=value")
    key, value = text.split("=", 1)
    parts = key.strip().split(".")
    if len(parts) < 2 or not all(parts):
        raise ConfigError(f"override {text!r}: expected section.key=value")
    try:
        parsed = yaml.safe_load(value) if value.strip() else None
    except yaml.YAMLError:
        parsed = value
    return parts, parsed


def _is_off(value: Any, off: Any) -> bool:
    if off is _ANY:
        return True
    if isinstance(off, bool) or isinstance(value, bool):
        return value is off
    return value == off


def drop_retired(values: dict[str, Any], where: str = "config") -> dict[str, Any]:
    """``values`` without the :data:`RETIRED_OPTIONS` keys that hold their off value (logged
    at debug level); a ConfigError for one that is on.

    >>> drop_retired({"loss": {"automask": False, "lambda_ap": 0.5}})
    {'loss': {'lambda_ap': 0.5}}
    """
    out = dict(values)
    for dotted, off in RETIRED_OPTIONS.items():
        section, key = dotted.split(".")
        node = out.get(section)
        if not isinstance(node, dict) or key not in node:
            continue
        value = node[key]
        if not _is_off(value, off):
            raise ConfigError(
                f"{where}: {dotted}={value!r}: this option was measured, not adopted and removed from savo "
                f"(its code last lived in commit {RETIRED_IN}; docs/removed_options.md). Leave it out "
                f"(or at its off value {off!r}), or run that commit to use it"
            )
        log.debug("%s: %s=%r is a removed option at its off value; ignored", where, dotted, value)
        out[section] = {k: v for k, v in node.items() if k != key}
    return out


def config_from_dict(values: dict[str, Any], where: str = "config") -> Config:
    return _from_dict(Config, drop_retired(values, where), where).validate()


def apply_overrides(values: dict[str, Any], overrides: list[str] | tuple[str, ...], where: str = "config") -> Config:
    """Apply ``section.key=value`` overrides to a raw config mapping and build the Config."""
    values = dict(values)
    for text in overrides:
        parts, parsed = parse_override(text)
        node = values
        for p in parts[:-1]:
            child = node.get(p)
            child = dict(child) if isinstance(child, dict) else ({} if child is None else child)
            if not isinstance(child, dict):
                raise ConfigError(f"override {text!r}: {p} is not a section")
            node[p] = child
            node = child
        node[parts[-1]] = parsed
    return config_from_dict(values, where)


def load_config(preset: str | Path | None = None, overrides: list[str] | tuple[str, ...] = ()) -> Config:
    """Load a preset (name or path; None: the defaults, which are the paper's) and apply overrides."""
    values: dict[str, Any] = {}
    where = "config"
    if preset is not None:
        path = resolve_preset(preset)
        values = _load_yaml_chain(path)
        where = str(path)
    return apply_overrides(values, overrides, where)


def save_config(cfg: Config, path: str | Path) -> None:
    from savo.utils.atomic import atomic_write_text

    atomic_write_text(path, yaml.safe_dump(cfg.to_dict(), sort_keys=False))
