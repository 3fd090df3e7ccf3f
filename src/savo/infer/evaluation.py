"""Prediction for the evaluation: Eigen-split depth and whole sequences through the engine.

- :func:`predict_split_depths`: disparities of the Eigen test images for ``savo eval-depth``.
- :func:`predict_sequence`: depth of every frame and the trajectory of one sequence.
- :func:`clip_disparity`, :func:`context_clip`: one test image as the last frame of a clip.

They run the online engine (:class:`savo.infer.engine.odometry.Odometry`, layer 9), so they
live beside it rather than in :mod:`savo.eval` (layer 7), whose metrics they feed.

**Context of an Eigen test image.** The network was trained on clips of ``seq_len``
frames (``cfg.data.seq_len``, 15 in the paper) whose LSTM starts from zeros and whose first
flow comes from the frame before the clip. Each test image is therefore predicted as the
*last frame of such a clip*: the ``seq_len - 1`` frames before it (``frame_step`` apart,
as in training) run through the flow encoder and the CodeLSTM, the first one with the flow
from its own predecessor, and the test image's disparity is read at the end. Near the
start of a drive (or where earlier frames are missing on disk) the clip is as long as the
consecutive frames present allow, down to the test image alone (zero flow). Only the flow
encoder, the LSTM and DepthNet run for this (no pose net). Each test image gets its own
fresh clip, so the result does not depend on the order or the set of test images.
"""

from __future__ import annotations

import logging
from collections import OrderedDict
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Iterable, Sequence

import numpy as np

from savo.errors import ArgumentError, DataError, SavoError
from savo.eval.velodyne import read_eigen_test_files, split_file
from savo.infer.progress import progress_bar
from savo.io.kitti import read_image

# The engine (torch, OpenCV) is imported where it is used: importing this module stays cheap.
if TYPE_CHECKING:  # annotations only
    from savo.infer.engine.precision import Precision

__all__ = ["predict_split_depths", "predict_sequence", "clip_disparity", "context_clip"]

log = logging.getLogger(__name__)


def _engine(checkpoint, device, **kwargs):
    """An Odometry engine: ``checkpoint`` itself when it is one, else loaded from the path."""
    from savo.infer.engine.odometry import Odometry

    if isinstance(checkpoint, Odometry):
        return checkpoint
    if checkpoint is None:
        raise SavoError("no checkpoint given")
    return Odometry.from_checkpoint(checkpoint, device=device, **kwargs)


# ---------------------------------------------------------------------------- depth of clips
class _FrameCache:
    """Network-size frames, greys and flows of recently used files (test clips overlap)."""

    def __init__(self, engine, capacity: int = 64):
        from savo.data.flow import to_grey

        self.engine = engine
        self.to_grey = to_grey
        self.capacity = capacity
        self.frames: OrderedDict[Any, tuple[np.ndarray, np.ndarray | None]] = OrderedDict()
        self.flows: OrderedDict[Any, Any] = OrderedDict()

    def _put(self, store: OrderedDict, key, value) -> None:
        store[key] = value
        store.move_to_end(key)
        while len(store) > self.capacity:
            store.popitem(last=False)

    def frame(self, key, load: Callable[[], np.ndarray]) -> tuple[np.ndarray, np.ndarray | None]:
        if key in self.frames:
            self.frames.move_to_end(key)
            return self.frames[key]
        small = self.engine.prepare(load())
        value = (small, self.to_grey(small) if self.engine.uses_flow else None)
        self._put(self.frames, key, value)
        return value

    def flow(self, key_a, key_b, grey_a, grey_b):
        key = (key_a, key_b)
        if key not in self.flows:
            self._put(self.flows, key, self.engine.flow_tensor(grey_a, grey_b))
        return self.flows[key]


def clip_disparity(
    engine,
    frames: Sequence[Any],
    has_predecessor: bool,
    cache: _FrameCache | None = None,
    *,
    return_code: bool = False,
):
    """(h, w) float32 disparity of the last frame of a clip, LSTM from zeros.

    ``frames``: the clip's images in order (arrays, or paths read with
    :func:`savo.io.kitti.read_image`); with ``has_predecessor`` the first entry is the frame
    before the clip and only serves the first flow, as in training. With ``return_code``:
    ``(disparity, refined code (D,) or None)``.
    """
    import torch

    if not frames:
        raise ValueError("clip_disparity: a clip needs at least one frame")
    cache = cache or _FrameCache(engine)
    model = engine.model
    # Only what reaches the last frame runs: with an LSTM, every frame's code (DepthNet only
    # for the last one); without an LSTM, the last frame and the flow from its predecessor.
    first = 1 if has_predecessor else 0
    if model.code_lstm is None:
        first = max(first, len(frames) - 1)
    needed = range(max(first - 1, 0), len(frames))
    # Files are cached by path (clips of nearby test images overlap); arrays are not cached.
    keys = {j: str(frames[j]) if isinstance(frames[j], (str, Path)) else None for j in needed}
    loaded = {}
    for j in needed:
        item = frames[j]
        if keys[j] is not None:
            loaded[j] = cache.frame(keys[j], lambda item=item: read_image(item))
        else:
            small = engine.prepare(item)
            loaded[j] = (small, cache.to_grey(small) if engine.uses_flow else None)

    def flow_into(j: int):
        if not engine.uses_flow or j == 0:
            return None  # the first frame of a stream: zero flow
        if keys[j - 1] is not None and keys[j] is not None:
            return cache.flow(keys[j - 1], keys[j], loaded[j - 1][1], loaded[j][1])
        return engine.flow_tensor(loaded[j - 1][1], loaded[j][1])

    lstm_state = None
    last = len(frames) - 1
    with torch.inference_mode():
        for j in range(first, last):  # context frames: flow code and LSTM step only
            flow = flow_into(j)
            if flow is None:
                flow = torch.zeros((1, 2, engine.height, engine.width), device=engine.device)
            code = model.flow_encoder(flow)
            _, lstm_state = model.code_lstm.step(code, lstm_state)
        disps, _, code, _ = model.encode_frame(engine.image_tensor(loaded[last][0]), flow_into(last), lstm_state)
        disp = disps[0][0, 0].float().cpu().numpy()
    if return_code:
        return disp, None if code is None else code[0].float().cpu().numpy()
    return disp


def context_clip(image_path: str | Path, length: int, frame_step: int = 1) -> tuple[list[Path], bool]:
    """The clip that predicts a test image: ``(paths, has_predecessor)``.

    ``image_path`` is a KITTI-style ``.../%010d.png``; the clip holds up to ``length - 1``
    consecutive earlier frames (``frame_step`` apart) that exist on disk and the image, and,
    when that full clip exists, the frame before it first (``has_predecessor``).
    """
    target = Path(image_path)
    frame = int(target.stem)
    chain = [target]
    for k in range(1, length + 1):  # length-1 context frames, then the predecessor
        earlier = frame - k * frame_step
        p = target.with_name(f"{earlier:0{len(target.stem)}d}{target.suffix}")
        if earlier < 0 or not p.is_file():
            break
        chain.append(p)
    chain.reverse()
    return chain, len(chain) == length + 1


def predict_split_depths(
    checkpoint: str | Path | Any,
    data_root: str | Path,
    split: str = "eigen",
    *,
    device: str = "cpu",
    context: int | None = None,
    progress: bool = True,
) -> np.ndarray:
    """Disparities (N, h, w) float32 at the network size of the ``split`` test images of KITTI raw.

    ``split``: a split name (``eigen``) or the path of a test-file list in either community
    layout. The order is that of the split file (as :func:`savo.eval.velodyne.export_gt_depths`).
    Each image is the last frame of a clip of ``context + 1`` frames (default:
    ``cfg.data.seq_len``; see the module docstring). ``checkpoint``: a path or an
    :class:`~savo.infer.engine.odometry.Odometry`. Raises DataError listing missing test images.
    The values are disparities ``1 / depth`` in the model's (unknown-scale) units: evaluate
    them with median scaling.
    """
    root = Path(data_root)
    if not root.is_dir():
        raise DataError(root, "KITTI raw folder not found")
    split_path = Path(split)
    tests = read_eigen_test_files(split_path if split_path.suffix == ".txt" and split_path.is_file() else split_file(split))
    missing = [t.image_path(root) for t in tests if not t.image_path(root).is_file()]
    if missing:
        shown = ", ".join(str(p) for p in missing[:10])
        raise DataError(root, f"{len(missing)} of {len(tests)} test images are missing: {shown}" + (" ..." if len(missing) > 10 else ""))
    engine = _engine(checkpoint, device)
    length = int(engine.cfg.data.seq_len) if context is None else int(context) + 1
    if length < 1:
        raise SavoError(f"context must be at least 0, got {context}")
    step = max(1, int(engine.cfg.data.frame_step))
    cache = _FrameCache(engine, capacity=4 * length + 8)
    out = []
    for t in progress_bar(tests, len(tests), "eval-depth", progress):
        chain, has_prev = context_clip(t.image_path(root), length, step)
        out.append(clip_disparity(engine, chain, has_prev, cache))
    return np.stack(out).astype(np.float32)


def predict_sequence(
    checkpoint: str | Path | Any,
    images: str | Path | Iterable[Any],
    *,
    device: str = "cpu",
    depth_scale: float = 1.0,
    lstm_window: int | None = None,
    progress: bool = False,
    precision: Precision = "auto",
) -> tuple[np.ndarray, np.ndarray]:
    """Run the online engine over one whole sequence from its first frame.

    Args:
        checkpoint: a checkpoint path or an :class:`~savo.infer.engine.odometry.Odometry` (reset here;
            it keeps its own ``depth_scale`` and ``lstm_window``, the arguments below apply
            to a checkpoint path).
        images: a folder or video path, or an iterable of images (arrays / tensors as
            :meth:`Odometry.step` accepts, or image file paths).
        lstm_window, precision: see :class:`~savo.infer.engine.odometry.Odometry`.
    Returns:
        ``disps`` (N, h, w) float32 network disparities (``1 / depth``, no depth_scale) and
        ``trajectory`` (N, 4, 4) float64 camera-to-world poses (pose[0] = identity,
        translations times ``depth_scale``).
    """
    engine = _engine(checkpoint, device, depth_scale=depth_scale, lstm_window=lstm_window, precision=precision)
    engine.reset()
    if isinstance(images, (str, Path)):
        from savo.infer.stream.sources import open_source

        source = open_source(images)
        items: Iterable[Any] = (f.image for f in source)
        total = source.expected_frames
    else:
        items = images
        total = len(images) if hasattr(images, "__len__") else None
    disps = []
    for item in progress_bar(items, total, "predict", progress):
        if isinstance(item, (str, Path)):
            item = read_image(item)
        disps.append(engine.process(item).disp)
    if not disps:
        if isinstance(images, (str, Path)):
            raise DataError(images, "no frames to predict")
        raise ArgumentError("no frames to predict: images is empty")
    return np.stack(disps).astype(np.float32), engine.trajectory
