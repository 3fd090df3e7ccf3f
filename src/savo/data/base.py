"""The clip dataset every dataset of savo derives from (one base class with hooks).

A dataset is a set of *sequences* (one camera's video: a KITTI drive camera, an odometry
sequence, a Cityscapes snippet, a folder, a video), each a sorted list of integer frame
ids. An item is a *clip*: ``L = data.seq_len`` frames ``a, a + s, ..., a + (L-1) s``
(``s = data.frame_step``), plus the frame ``a - s`` before it, which only serves the first
flow (``flows[0] = F(I_{a-s}, I_a)``). Clips therefore start at the second frame of a
sequence or later, and consecutive clips start ``data.clip_stride`` frames apart (greedily,
in frame-id units). Frames a dataset excludes (KITTI's static frames) never appear among
a clip's L frames; the predecessor may be any existing frame. A gap in the numbering (a
missing file) simply leaves no clip across it; ``savo check-data`` reports the gap.
A dataset built with ``require_predecessor=False`` also starts clips at the first frame;
for those ``flows[0]`` is zeros (the convention of a stream without a predecessor).

An item (``dataset[i]``) is the dict of the batch contract, without the batch axis
(:class:`savo.models.batch.ClipItem`; collated: :class:`savo.models.batch.ClipBatch`):

- ``images`` (L, 3, H, W) float32 in [0, 1] at ``data.height x data.width``;
- ``flows`` (L, 2, H, W) float32 optical flow (``data.flow_method``) F(I_{t-1}, I_t) on the grey versions of the
  images the network sees (after augmentation), divided by (W, H); only when ``with_flow``;
- ``K`` (3, 3) float32 intrinsics of those images;
- ``depth_gt`` (L, 1, H, W) float32 metres, 0 = none (datasets with depth only);
- ``poses_gt`` (L, 4, 4) float32 camera-to-world (datasets with poses only; rotated with
  the augmentation's camera rotation);
- ``depth_target``, ``depth_weight``, ``pose_target``, ``pose_weight``: the geometric stage's
  targets (folder and video datasets given ``data.geometry_targets``, :mod:`savo.data.targets`);
- ``sequence`` str and ``frame_ids`` (L,) int64.

Determinism: an item's augmentation comes from ``numpy.random.default_rng([seed, epoch,
index])``. A key may be an int (uses the epoch of :meth:`SequenceDataset.set_epoch`) or an
``(index, epoch)`` pair. DataLoader workers hold copies of the dataset, so a trainer that
iterates one loader over many epochs (persistent workers or an endless batch sampler)
must pass ``(index, epoch)`` keys; ``set_epoch`` only reaches workers created after it.

Subclasses implement :meth:`discover_sequences`, :meth:`list_frames`, :meth:`load_image`,
:meth:`intrinsics` and optionally :meth:`excluded_frames`, :meth:`load_depth` (with
``has_depth``), :meth:`load_poses` (with ``has_poses``), :meth:`image_path`,
:meth:`sequence_path`, :meth:`expected_frame_count`, :meth:`cache_identity`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from torch.utils.data import Dataset

from savo.config import DataConfig
from savo.data.augment import (
    IDENTITY,
    AugmentParams,
    apply_colour,
    plan_geometry,
    rotate_poses,
    sample_augment_params,
    warp_depth,
    warp_image,
)
from savo.data.flow import dense_flow, flow_params_for, normalise_flow, to_grey
from savo.data.flow_cache import FlowCache, source_signature
from savo.errors import DataError
from savo.models.batch import ClipItem

__all__ = ["SequenceDataset", "SPLITS"]

SPLITS = ("train", "val")


class SequenceDataset(Dataset):
    """Clips of ``data.seq_len`` consecutive frames of the sequences of one split."""

    kind = "base"
    has_depth = False
    has_poses = False
    #: A :class:`savo.data.targets.GeometricTargets` (``data.geometry_targets``) or None.
    targets = None

    def __init__(
        self,
        cfg: DataConfig,
        split: str = "train",
        with_flow: bool = True,
        augment: bool | None = None,
        seed: int = 0,
        clip_stride: int | None = None,
        require_predecessor: bool = True,
    ):
        """
        Args:
            cfg: the ``data`` section of the config.
            split: ``train`` or ``val``; which sequences the subclass selects.
            with_flow: compute ``flows`` (False when ``model.use_code`` is false).
            augment: None = ``cfg.augment`` for the train split, never for val.
            seed: the run's seed (``train.seed``); items depend on (seed, epoch, index).
            clip_stride: frames between clip starts (None = ``cfg.clip_stride``).
            require_predecessor: drop clips whose first frame has no predecessor.
        """
        if split not in SPLITS:
            raise ValueError(f"split must be one of {SPLITS}, got {split!r}")
        if cfg.seq_len < 1 or cfg.frame_step < 1:
            raise ValueError(f"seq_len and frame_step must be positive, got {cfg.seq_len}, {cfg.frame_step}")
        self.cfg = cfg
        self.split = split
        self.with_flow = with_flow
        self.augment = (cfg.augment and split == "train") if augment is None else augment
        self.seed = int(seed)
        self.epoch = 0
        self.height, self.width = int(cfg.height), int(cfg.width)
        self.seq_len = int(cfg.seq_len)
        self.frame_step = int(cfg.frame_step)
        self.clip_stride = max(1, int(cfg.clip_stride if clip_stride is None else clip_stride))
        self.require_predecessor = require_predecessor
        self.flow_params = flow_params_for(cfg.flow_method)
        self._K: dict[str, np.ndarray] = {}
        self._poses: dict[str, np.ndarray] = {}
        self.sequences: list[str] = list(self.discover_sequences())
        self._frames: dict[str, np.ndarray] = {
            s: np.unique(np.asarray(list(self.list_frames(s)), dtype=np.int64)) for s in self.sequences
        }
        self._build_clips()
        self.flow_cache = (
            FlowCache(cfg.flow_cache, self.cache_identity(), self.height, self.width, self.flow_params)
            if cfg.flow_cache
            else None
        )

    # ----------------------------------------------------------------- hooks
    def discover_sequences(self) -> list[str]:
        """Sequence ids of this split (strings, stable across runs)."""
        raise NotImplementedError

    def list_frames(self, seq: str) -> list[int]:
        """Frame ids present on disk for ``seq``."""
        raise NotImplementedError

    def load_image(self, seq: str, frame: int) -> np.ndarray:
        """(h0, w0, 3) uint8 RGB frame at native resolution; DataError when unreadable."""
        raise NotImplementedError

    def intrinsics(self, seq: str) -> np.ndarray:
        """(3, 3) float64 K of the frames :meth:`load_image` returns (native resolution)."""
        raise NotImplementedError

    def excluded_frames(self, seq: str) -> set[int]:
        """Frame ids that must not appear in a clip (e.g. KITTI static frames)."""
        return set()

    def load_depth(self, seq: str, frame: int) -> np.ndarray:
        """(h0, w0) float32 depth in metres, 0 = none (only when ``has_depth``)."""
        raise NotImplementedError

    def load_poses(self, seq: str) -> np.ndarray:
        """(N, 4, 4) camera-to-world poses indexed by frame id (only when ``has_poses``)."""
        raise NotImplementedError

    def image_path(self, seq: str, frame: int) -> Path | None:
        """The file a frame comes from (messages, cache signatures); None if not a file."""
        return None

    def sequence_path(self, seq: str) -> Path | None:
        """The folder (or file) of a sequence, for messages."""
        return None

    def pose_path(self, seq: str) -> Path | None:
        return None

    def expected_frame_count(self, seq: str) -> tuple[int, Path] | None:
        """(number of frames, file that says so) when the dataset records it (timestamps)."""
        return None

    def cache_identity(self) -> dict:
        """What identifies this dataset's frames in the flow-cache key."""
        root = getattr(self, "root", None)
        return {"kind": self.kind, "root": None if root is None else str(Path(root).resolve())}

    def load_frames(self, seq: str, frames: list[int]) -> list[np.ndarray]:
        """Several frames of one sequence (video datasets read them in one pass)."""
        return [self.load_image(seq, f) for f in frames]

    # --------------------------------------------------------------- indexing
    def _build_clips(self) -> None:
        L, step = self.seq_len, self.frame_step
        offsets = np.arange(L, dtype=np.int64) * step
        seq_idx, starts, has_prev = [], [], []
        for si, seq in enumerate(self.sequences):
            ids = self._frames[seq]
            if len(ids) == 0:
                continue
            excluded = np.asarray(sorted(self.excluded_frames(seq)), dtype=np.int64)
            usable = np.setdiff1d(ids, excluded, assume_unique=False)
            ok = np.isin(ids[:, None] + offsets[None, :], usable).all(axis=1)
            prev_ok = np.isin(ids - step, ids)
            if self.require_predecessor:
                ok &= prev_ok
            last = None
            for a, p in zip(ids[ok].tolist(), prev_ok[ok].tolist()):
                if last is None or a >= last + self.clip_stride:
                    seq_idx.append(si)
                    starts.append(a)
                    has_prev.append(p)
                    last = a
        self._clip_seq = np.asarray(seq_idx, dtype=np.int32)
        self._clip_start = np.asarray(starts, dtype=np.int64)
        self._clip_has_prev = np.asarray(has_prev, dtype=bool)

    def __len__(self) -> int:
        return len(self._clip_start)

    def clip(self, index: int) -> tuple[str, list[int], int | None]:
        """(sequence, the L frame ids, predecessor id or None) of clip ``index``."""
        if not 0 <= index < len(self):
            raise IndexError(f"clip index {index} out of range for {len(self)} clips")
        seq = self.sequences[int(self._clip_seq[index])]
        a = int(self._clip_start[index])
        ids = [a + k * self.frame_step for k in range(self.seq_len)]
        prev = a - self.frame_step if self._clip_has_prev[index] else None
        return seq, ids, prev

    def frame_ids(self, seq: str) -> np.ndarray:
        """Sorted frame ids present for ``seq``."""
        return self._frames[seq]

    def summary(self) -> dict[str, int]:
        return {
            "sequences": len(self.sequences),
            "frames": int(sum(len(v) for v in self._frames.values())),
            "clips": len(self),
        }

    def set_epoch(self, epoch: int) -> None:
        """Epoch used by integer keys (see the module docstring for DataLoader workers)."""
        self.epoch = int(epoch)

    # ------------------------------------------------------------ cached reads
    def intrinsics_cached(self, seq: str) -> np.ndarray:
        if seq not in self._K:
            K = np.asarray(self.intrinsics(seq), dtype=np.float64)
            if K.shape != (3, 3):
                raise DataError(self.sequence_path(seq), f"intrinsics must be 3x3, got {K.shape}")
            self._K[seq] = K
        return self._K[seq]

    def poses_cached(self, seq: str) -> np.ndarray:
        if seq not in self._poses:
            self._poses[seq] = np.asarray(self.load_poses(seq), dtype=np.float64)
        return self._poses[seq]

    def frame_name(self, seq: str, frame: int) -> str:
        p = self.image_path(seq, frame)
        return str(p) if p is not None else f"{seq} frame {frame}"

    # ------------------------------------------------------------------ items
    def item_rng(self, index: int, epoch: int) -> np.random.Generator:
        return np.random.default_rng([self.seed & 0xFFFFFFFF, int(epoch) & 0xFFFFFFFF, int(index)])

    def augment_params(self, index: int, epoch: int) -> AugmentParams:
        """The augmentation of item ``index`` at ``epoch`` (IDENTITY when not augmenting)."""
        if not self.augment:
            return IDENTITY
        c = self.cfg
        return sample_augment_params(
            self.item_rng(index, epoch), (self.height, self.width), c.rotation_deg, c.zoom_max, c.color_jitter
        )

    def __getitem__(self, key: int | tuple[int, int]) -> ClipItem:
        """The clip ``key`` (an index, or an ``(index, epoch)`` pair) as a :class:`ClipItem`."""
        if isinstance(key, (tuple, list)):
            index, epoch = int(key[0]), int(key[1])
        else:
            index, epoch = int(key), self.epoch
        seq, ids, prev = self.clip(index)
        load_ids = ids if prev is None else [prev, *ids]
        frames = self.load_frames(seq, load_ids)
        native_hw = frames[-1].shape[:2]
        for fid, img in zip(load_ids, frames):
            if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
                raise DataError(self.frame_name(seq, fid), f"expected an RGB uint8 image, got {img.shape} {img.dtype}")
            if img.shape[:2] != native_hw:
                raise DataError(
                    self.frame_name(seq, fid),
                    f"frame size {img.shape[1]}x{img.shape[0]} differs from the sequence's "
                    f"{native_hw[1]}x{native_hw[0]}",
                )
        params = self.augment_params(index, epoch)
        plan = plan_geometry(self.intrinsics_cached(seq), native_hw, (self.height, self.width), params)
        out_frames = apply_colour([warp_image(f, plan) for f in frames], params)

        item: ClipItem = {}  # type: ignore[typeddict-item]  # images, K, sequence, frame_ids are set below
        own = out_frames[1:] if prev is not None else out_frames
        item["images"] = torch.from_numpy(np.stack(own)).permute(0, 3, 1, 2).float().div_(255.0)
        if self.with_flow:
            item["flows"] = torch.from_numpy(self._clip_flows(seq, load_ids, out_frames, prev is not None, params))
        item["K"] = torch.from_numpy(plan.K.astype(np.float32))
        if self.has_depth:
            depths = []
            for fid in ids:
                d = np.asarray(self.load_depth(seq, fid), dtype=np.float32)
                if d.shape != tuple(native_hw):
                    raise DataError(
                        self.frame_name(seq, fid),
                        f"depth map is {d.shape[1]}x{d.shape[0]} but the image is {native_hw[1]}x{native_hw[0]}",
                    )
                depths.append(warp_depth(d, plan))
            item["depth_gt"] = torch.from_numpy(np.stack(depths)[:, None])
        if self.has_poses:
            poses = self.poses_cached(seq)
            if ids[-1] >= len(poses):
                raise DataError(
                    self.pose_path(seq), f"has {len(poses)} poses but frame {ids[-1]} of {seq} needs one"
                )
            P = poses[ids]
            if params.angle != 0.0:
                P = rotate_poses(P, plan.R_cam)
            item["poses_gt"] = torch.from_numpy(P.astype(np.float32))
        if self.targets is not None:
            item.update(self.targets.clip_item(ids, native_hw, plan, params, where=f"of {seq}"))  # type: ignore[typeddict-item]
        item["sequence"] = seq
        item["frame_ids"] = torch.tensor(ids, dtype=torch.int64)
        return item

    # ------------------------------------------------------------------- flow
    def pair_signature(self, seq: str, prev_id: int, next_id: int) -> str:
        return source_signature(self.image_path(seq, prev_id), self.image_path(seq, next_id))

    def _clip_flows(
        self, seq: str, load_ids: list[int], frames: list[np.ndarray], has_prev: bool, params: AugmentParams
    ) -> np.ndarray:
        """(L, 2, H, W) float32 normalised flows of the clip (cache only for un-augmented frames)."""
        H, W = self.height, self.width
        L = self.seq_len
        out = np.zeros((L, 2, H, W), dtype=np.float32)
        greys: dict[int, np.ndarray] = {}
        use_cache = self.flow_cache is not None and params == IDENTITY
        # frames[j] is load_ids[j]; output flow t pairs (I_{t-1}, I_t).
        first = 1 if has_prev else 0
        for t in range(L):
            j = t + first
            if j == 0:
                continue  # no predecessor: zeros
            a, b = load_ids[j - 1], load_ids[j]
            flow = None
            if use_cache:
                sig = self.pair_signature(seq, a, b)
                flow = self.flow_cache.load(seq, a, b, sig)
            if flow is None:
                for k in (j - 1, j):
                    if k not in greys:
                        greys[k] = to_grey(frames[k])
                flow = normalise_flow(dense_flow(greys[j - 1], greys[j], self.flow_params), W, H)
                if use_cache:
                    self.flow_cache.save(seq, a, b, sig, flow)
            out[t] = flow.transpose(2, 0, 1)
        return out

    def resized_frame(self, seq: str, frame: int, native: np.ndarray | None = None) -> np.ndarray:
        """(H, W, 3) uint8 un-augmented network-size frame (what the flow cache is built on)."""
        img = self.load_image(seq, frame) if native is None else native
        plan = plan_geometry(self.intrinsics_cached(seq), img.shape[:2], (self.height, self.width), IDENTITY)
        return warp_image(img, plan)

    def flow_pairs(self) -> dict[str, list[tuple[int, int]]]:
        """Every (prev, next) frame pair whose flow some clip of this dataset uses, per sequence."""
        pairs: dict[str, set[tuple[int, int]]] = {}
        for i in range(len(self)):
            seq, ids, prev = self.clip(i)
            chain = ids if prev is None else [prev, *ids]
            s = pairs.setdefault(seq, set())
            s.update(zip(chain[:-1], chain[1:]))
        return {seq: sorted(p) for seq, p in pairs.items()}

    def __getstate__(self) -> dict:
        # Caches are per process; open handles (video readers) are dropped by subclasses.
        state = dict(self.__dict__)
        state["_poses"] = {}
        return state
