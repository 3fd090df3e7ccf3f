"""``build_dataset(cfg, split, with_flow)``: the dataset a config names."""

from __future__ import annotations

from savo.config import DATASET_KINDS, Config, DataKind
from savo.data.base import SPLITS, SequenceDataset
from savo.data.cityscapes import CityscapesDataset
from savo.data.folder import ImageFolderDataset, VideoDataset
from savo.data.kitti_odometry import KittiOdometryDataset
from savo.data.kitti_raw import KittiRawDataset
from savo.data.synthetic import SyntheticDataset
from savo.errors import ConfigError, DataError

__all__ = ["build_dataset", "DATASET_KINDS", "DataKind", "dataset_class"]


def _classes() -> dict[DataKind, type[SequenceDataset]]:
    return {
        "synthetic": SyntheticDataset,
        "kitti_raw": KittiRawDataset,
        "kitti_odometry": KittiOdometryDataset,
        "cityscapes": CityscapesDataset,
        "folder": ImageFolderDataset,
        "video": VideoDataset,
    }


def dataset_class(kind: DataKind) -> type[SequenceDataset]:
    """The dataset class of ``data.kind`` (one of :data:`savo.config.DATASET_KINDS`, re-exported here)."""
    classes = _classes()
    if kind not in classes:
        raise ConfigError(f"data.kind {kind!r} is not a dataset kind (kinds: {', '.join(DATASET_KINDS)})")
    return classes[kind]


def build_dataset(
    cfg: Config,
    split: str = "train",
    with_flow: bool | None = None,
    augment: bool | None = None,
    allow_empty: bool = False,
) -> SequenceDataset:
    """The ``split`` (``train`` / ``val``) clips of the dataset ``cfg.data`` describes.

    ``with_flow`` defaults to whether the model reads flow (``cfg.model.reads_flow``); augmentation to ``cfg.data.augment``
    on the train split (never on val). Validation clips do not overlap (clip stride
    ``max(data.clip_stride, data.seq_len)``), so a few validation batches cover distinct
    frames. The item seed is ``cfg.train.seed``. Raises ConfigError for an unknown
    ``data.kind`` or a missing ``data.root`` (each dataset says what its root must hold),
    DataError when the split has no clip (unless ``allow_empty``).
    """
    if split not in SPLITS:
        raise ValueError(f"split must be one of {SPLITS}, got {split!r}")
    d = cfg.data
    cls = dataset_class(d.kind)
    stride = d.clip_stride if split == "train" else max(d.clip_stride, d.seq_len)
    ds = cls(
        d,
        split,
        with_flow=cfg.model.reads_flow if with_flow is None else with_flow,
        augment=augment,
        seed=cfg.train.seed,
        clip_stride=stride,
    )
    if len(ds) == 0 and not allow_empty:
        span = d.seq_len * d.frame_step + 1
        raise DataError(
            getattr(ds, "root", None),
            f"the {split} split of this {d.kind} dataset has no clip: {len(ds.sequences)} sequence(s), none with "
            f"{span} consecutive usable frames (data.seq_len={d.seq_len}, data.frame_step={d.frame_step}, plus the "
            f"frame before); run savo check-data, or set data.{split}_sequences",
        )
    return ds
