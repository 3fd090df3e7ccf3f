"""The synthetic world: procedural streets rendered into the KITTI odometry layout.

:func:`render_world` is the entry point (``savo synth`` calls it); :func:`make_sequence`
gives the scene and camera path of one sequence without writing anything.

Sequence ``i`` of seed ``s`` is generated from ``numpy.random.SeedSequence([s, i])``, so
sequences are independent of each other and of how many are rendered, and the same seed
gives byte-identical files (with any number of workers).
"""

from __future__ import annotations

import os
import shutil
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from savo.errors import SavoError
from savo.geometry.camera import resize_intrinsics
from savo.synth.render import Renderer
from savo.synth.scene import Scene, build_scene, make_centreline, sample_style
from savo.synth.trajectory import CAMERA_HEIGHT, FRAME_RATE, CarPath, plan_path
from savo.synth.writer import (
    SYNTH_VERSION,
    WORLD_FILE,
    WORLD_KEYS,
    SequenceWriter,
    read_world_json,
    sequence_complete,
    sequence_name,
    world_params,
    write_world_json,
)

# KITTI's colour camera (image_2) at full resolution, as in the odometry calib files.
KITTI_SIZE = (375, 1242)
KITTI_K = np.array([[721.5377, 0.0, 609.5593], [0.0, 721.5377, 172.854], [0.0, 0.0, 1.0]])
MIN_SIZE = 32
MAX_SEQUENCES = 100  # two-digit sequence names


def synth_intrinsics(height: int, width: int) -> np.ndarray:
    """(3, 3) KITTI intrinsics resized to ``height`` x ``width`` (the project's resize rule:
    ``fx' = fx w1/w0``, ``cx' = (cx + 0.5) w1/w0 - 0.5``, the same for y)."""
    return resize_intrinsics(KITTI_K, KITTI_SIZE, (height, width))


@dataclass
class SyntheticSequence:
    """One generated sequence: its street and where the camera goes."""

    scene: Scene
    path: CarPath  # camera-to-map poses

    @property
    def poses(self) -> np.ndarray:
        """(N, 4, 4) camera-to-world poses in the KITTI convention (frame 0 = identity)."""
        T0_inv = np.linalg.inv(self.path.poses[0])
        poses = T0_inv @ self.path.poses
        poses[:, 3] = (0.0, 0.0, 0.0, 1.0)
        poses[0] = np.eye(4)  # exactly, not up to rounding
        return poses


def make_sequence(seed: int, index: int, frames: int) -> SyntheticSequence:
    """Generate (without rendering) sequence ``index`` of the world of ``seed``."""
    style_seed, line_seed, path_seed, scene_seed = np.random.SeedSequence([int(seed), int(index)]).spawn(4)
    style = sample_style(np.random.default_rng(style_seed))
    centreline = make_centreline(np.random.default_rng(line_seed), length=1.5 * frames + 300.0)
    path = plan_path(np.random.default_rng(path_seed), centreline, style, frames)
    scene = build_scene(scene_seed, centreline, style, path.s[0] - 30.0, path.s[-1] + 240.0)
    return SyntheticSequence(scene=scene, path=path)


def render_sequence(seq: SyntheticSequence, height: int, width: int, frames: range | None = None):
    """Yield ``(i, rgb (H, W, 3) uint8, depth (H, W) float32 metres, 0 = sky)`` per frame."""
    renderer = Renderer(seq.scene, synth_intrinsics(height, width), height, width)
    for i in frames if frames is not None else range(len(seq.path)):
        rgb, depth = renderer.render(seq.path.poses[i])
        yield i, rgb, depth


def _write_sequence(root: str, seed: int, index: int, frames: int, height: int, width: int, progress=None) -> str:
    """Render and write one sequence (runs in a worker process when rendering in parallel)."""
    seq = make_sequence(seed, index, frames)
    writer = SequenceWriter(Path(root), index, synth_intrinsics(height, width), frames, FRAME_RATE)
    for i, rgb, depth in render_sequence(seq, height, width):
        writer.frame(i, rgb, depth)
        if progress is not None:
            progress(1)
    writer.finish(seq.poses)
    return sequence_name(index)


@dataclass
class WorldSummary:
    """What :func:`render_world` did."""

    root: Path
    sequences: list[str]
    frames: int
    height: int
    width: int
    seed: int
    reused: bool  # True: an identical complete world was already there, nothing rendered
    seconds: float


def check_world_args(sequences: int, frames: int, height: int, width: int, seed: int, workers: int) -> None:
    """Raise SavoError (one line, naming the argument) on invalid generation parameters."""
    def is_int(x):
        return isinstance(x, (int, np.integer)) and not isinstance(x, bool)

    for name, value, lo in (("sequences", sequences, 1), ("frames", frames, 1), ("workers", workers, 1), ("seed", seed, 0)):
        if not is_int(value) or value < lo:
            raise SavoError(f"--{name} must be an integer >= {lo}, got {value!r}")
    if sequences > MAX_SEQUENCES:
        raise SavoError(f"--sequences must be at most {MAX_SEQUENCES} (two-digit sequence names), got {sequences}")
    for name, value in (("height", height), ("width", width)):
        if not is_int(value) or value < MIN_SIZE or value % 2:
            raise SavoError(f"--{name} must be an even integer >= {MIN_SIZE}, got {value!r}")


def _prepare_out_dir(root: Path, params: dict[str, object], overwrite: bool) -> bool:
    """Make ``root`` ready for rendering; returns True when it already holds this exact world."""
    try:
        return _prepare_out_dir_unchecked(root, params, overwrite)
    except OSError as e:
        raise SavoError(f"cannot use output folder {root}: {e.strerror or e}") from None


def _prepare_out_dir_unchecked(root: Path, params: dict[str, object], overwrite: bool) -> bool:
    if root.exists() and not root.is_dir():
        raise SavoError(f"output folder {root} exists and is not a folder")
    if root.is_dir() and any(root.iterdir()):
        info = read_world_json(root)
        if info is None:
            raise SavoError(f"output folder {root} is not empty and holds no savo synthetic world; choose an empty or new folder")
        same = all(info.get(k) == params[k] for k in WORLD_KEYS)
        if same and info.get("complete") and all(
            sequence_complete(root, i, int(params["frames"])) for i in range(int(params["sequences"]))
        ):
            return True
        if not same:
            if not overwrite:
                old = ", ".join(f"{k} {info.get(k)}" for k in WORLD_KEYS[1:])
                raise SavoError(
                    f"output folder {root} holds a different synthetic world ({old}); "
                    "pass --overwrite to replace it or choose another folder"
                )
            # Only what a previous run of this generator wrote is removed.
            for sub in ("sequences", "poses"):
                shutil.rmtree(root / sub, ignore_errors=True)
            (root / WORLD_FILE).unlink(missing_ok=True)
    try:
        root.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=root, prefix=".write-test-"):
            pass
    except OSError as e:
        raise SavoError(f"cannot write to output folder {root}: {e.strerror or e}") from None
    return False


def render_world(
    out_dir: str | os.PathLike,
    sequences: int,
    frames: int,
    height: int,
    width: int,
    seed: int = 0,
    workers: int = 1,
    overwrite: bool = False,
    progress: bool = True,
) -> WorldSummary:
    """Render ``sequences`` synthetic sequences of ``frames`` frames at ``height`` x ``width``.

    Writes the KITTI odometry layout (see :mod:`savo.synth.writer`) under ``out_dir``. If
    ``out_dir`` already holds a complete world with the same parameters it is reused as is;
    an interrupted render with the same parameters is resumed (its complete sequences kept).

    Args:
        workers: processes rendering sequences in parallel (1: in this process).
        overwrite: replace a synthetic world with other parameters (nothing else is ever removed).
        progress: show a tqdm progress bar (frames).
    Raises:
        SavoError: invalid arguments, or an output folder that cannot be used.
    """
    check_world_args(sequences, frames, height, width, seed, workers)
    root = Path(out_dir)
    params = world_params(seed, sequences, frames, height, width)
    start = time.perf_counter()
    names = [sequence_name(i) for i in range(sequences)]
    if _prepare_out_dir(root, params, overwrite):
        return WorldSummary(root, names, frames, height, width, seed, True, time.perf_counter() - start)
    K = synth_intrinsics(height, width)
    extra = {
        "frame_rate_hz": FRAME_RATE,
        "camera_height_m": CAMERA_HEIGHT,
        "K": K.tolist(),
        "layout": "KITTI odometry: sequences/NN/{image_2,depth}/%06d.png, sequences/NN/{calib.txt,times.txt}, poses/NN.txt",
        "depth_png": "uint16, metres x 256, 0 = no surface (sky)",
        "note": f"written by savo synth (renderer version {SYNTH_VERSION}); the same parameters give identical files",
    }
    from tqdm import tqdm

    try:
        write_world_json(root, params, False, extra)
        # Sequences finished by an interrupted run with these parameters are kept (their
        # pose file, written last, exists): rendering is deterministic.
        todo = [i for i in range(sequences) if not sequence_complete(root, i, frames)]
        with tqdm(total=sequences * frames, unit="frame", desc="synth", disable=not progress, leave=False) as bar:
            bar.update((sequences - len(todo)) * frames)
            workers = min(workers, max(len(todo), 1))
            if workers == 1:
                for i in todo:
                    _write_sequence(str(root), seed, i, frames, height, width, progress=bar.update)
            else:
                import multiprocessing

                # spawn: safe whatever the parent has loaded (torch threads and fork do not mix).
                ctx = multiprocessing.get_context("spawn")
                with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
                    futures = [pool.submit(_write_sequence, str(root), seed, i, frames, height, width) for i in todo]
                    for f in as_completed(futures):
                        f.result()
                        bar.update(frames)
        write_world_json(root, params, True, extra)
    except OSError as e:
        raise SavoError(f"cannot write the synthetic world to {root}: {e}") from None
    return WorldSummary(root, names, frames, height, width, seed, False, time.perf_counter() - start)
