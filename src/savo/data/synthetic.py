"""The built-in synthetic world, read like KITTI odometry plus exact depth.

``savo synth`` (``savo.synth.render_world``) writes ``sequences/NN/image_2/%06d.png``,
``sequences/NN/calib.txt``, ``sequences/NN/depth/%06d.png`` (KITTI depth PNGs) and
``poses/NN.txt``: the odometry layout, so :class:`SyntheticDataset` is a thin subclass of
:class:`~savo.data.kitti_odometry.KittiOdometryDataset` that adds ``depth_gt``.
The last ``synth.val_sequences`` sequences (in name order) are held out for validation
(``data.train_sequences`` / ``data.val_sequences`` override).

With ``data.kind: synthetic`` and no ``data.root``, :func:`ensure_synthetic_world` renders
the world on first use into ``<data.cache_dir>/synth-<hash>`` (default cache dir
``$XDG_CACHE_HOME/savo`` or ``~/.cache/savo``); the hash covers the synth parameters and
the image size, so a changed setting renders a new world. Rendering goes to a temporary
sibling folder that is renamed into place when complete, so a killed render never leaves
a half world that later runs would trust; a cached world found incomplete anyway is
rendered again (with a warning). A ``data.root`` that ``savo synth`` left half written
(its ``world.json`` not marked complete, or a sequence short of files) is a DataError
saying how to finish it.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np

from savo.config import Config, DataConfig
from savo.data.kitti_odometry import CAMERAS, KittiOdometryDataset
from savo.errors import DataError
from savo.io.kitti import read_depth_png
from savo.synth import SYNTH_VERSION, render_world
from savo.synth.writer import WORLD_FILE, first_missing_file, read_world_json, sequence_complete

__all__ = ["SyntheticDataset", "ensure_synthetic_world", "synthetic_world_dir", "default_cache_dir", "check_world_complete"]

log = logging.getLogger(__name__)


def default_cache_dir() -> Path:
    base = os.environ.get("XDG_CACHE_HOME")
    return (Path(base) if base else Path.home() / ".cache") / "savo"


def _data_cfg(cfg: Config | DataConfig) -> DataConfig:
    return cfg.data if isinstance(cfg, Config) else cfg


def synthetic_world_dir(cfg: Config | DataConfig) -> Path:
    """Where the world of these settings lives (rendered or not)."""
    d = _data_cfg(cfg)
    s = d.synth
    params = {
        "renderer_version": SYNTH_VERSION,  # a changed renderer renders a new world
        "sequences": s.sequences,
        "frames": s.frames,
        "seed": s.seed,
        "height": d.height,
        "width": d.width,
    }
    digest = hashlib.sha1(json.dumps(params, sort_keys=True).encode()).hexdigest()[:12]
    root = Path(d.cache_dir).expanduser() if d.cache_dir else default_cache_dir()
    return root / f"synth-{digest}"


def ensure_synthetic_world(cfg: Config | DataConfig, progress: bool = True, render=None) -> Path:
    """The root of the synthetic world of ``cfg``, rendering it first if it is not there.

    ``render(out_dir, sequences=, frames=, height=, width=, seed=, workers=, progress=)``
    defaults to :func:`savo.synth.render_world`; it renders on all cores.
    """
    d = _data_cfg(cfg)
    target = synthetic_world_dir(d)
    if (target / "sequences").is_dir():
        if _world_complete(target):
            return target
        # Only a completed render is renamed into place, so this is damage from outside
        # (files deleted, a copy cut short): it is savo's own cache, render it again.
        log.warning("the cached synthetic world %s is incomplete; rendering it again", target)
    if render is None:
        render = render_world

    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent))
    try:
        os.chmod(tmp, 0o755)  # mkdtemp makes it private; the world is an ordinary cache folder
        if progress:
            log.info("rendering the synthetic world into %s (once)", target)
        s = d.synth
        render(
            tmp,
            sequences=s.sequences,
            frames=s.frames,
            height=d.height,
            width=d.width,
            seed=s.seed,
            workers=max(1, min(os.cpu_count() or 1, s.sequences)),
            progress=progress,
        )
        if target.exists() and not _world_complete(target):
            stale = Path(tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".stale", dir=target.parent))
            os.replace(target, stale / "world")  # out of the way first; removed below
            shutil.rmtree(stale, ignore_errors=True)
        try:
            os.rename(tmp, target)
        except OSError:
            if not (target / "sequences").is_dir():  # not a concurrent render that won the race
                raise
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    return target


def _world_complete(root: Path) -> bool:
    """Whether ``root`` holds a finished world: its world.json says complete and every
    sequence has its files (or it is not a savo-written world at all: then trusted)."""
    info = read_world_json(root)
    if info is None:
        return (root / "sequences").is_dir()
    try:
        n, frames = int(info["sequences"]), int(info["frames"])
    except (KeyError, TypeError, ValueError):
        return False
    return bool(info.get("complete")) and all(sequence_complete(root, i, frames) for i in range(n))


def check_world_complete(root: Path) -> None:
    """DataError for a ``data.root`` that a ``savo synth`` run left half written."""
    info = read_world_json(root)
    if info is None:
        return  # not written by savo synth (a KITTI-odometry-like folder with depth): check-data judges it
    try:
        n, frames = int(info["sequences"]), int(info["frames"])
    except (KeyError, TypeError, ValueError):
        raise DataError(root / WORLD_FILE, "malformed world.json (no sequences / frames)") from None
    todo = [i for i in range(n) if not sequence_complete(root, i, frames)]
    if not info.get("complete") or todo:
        names = ", ".join(f"{i:02d}" for i in todo[:5]) + (" ..." if len(todo) > 5 else "")
        what = f"sequence(s) {names} incomplete" if todo else "not marked complete"
        if todo:
            missing = first_missing_file(root, todo[0], frames)
            if missing is not None:
                what += f", {missing.relative_to(root)} is missing"
        raise DataError(
            root,
            f"half-written synthetic world ({what}; savo synth was interrupted?): run savo synth --out {root} "
            f"--sequences {n} --frames {frames} --height {info.get('height')} --width {info.get('width')} "
            f"--seed {info.get('seed')} again to finish it",
        )


class SyntheticDataset(KittiOdometryDataset):
    kind = "synthetic"
    has_depth = True

    def __init__(self, cfg: DataConfig, split: str = "train", **kwargs):
        if cfg.root is None:
            from dataclasses import replace

            cfg = replace(cfg, root=str(ensure_synthetic_world(cfg)))
        root = Path(cfg.root).expanduser()
        check_world_complete(root)
        camera = self._pick_camera(root, cfg.camera)
        if camera != cfg.camera:
            from dataclasses import replace

            cfg = replace(cfg, camera=camera)
        super().__init__(cfg, split, **kwargs)

    @staticmethod
    def _pick_camera(root: Path, wanted: str) -> str:
        """``data.camera`` if the world has it, else the one camera folder it has."""
        seqs = sorted(p for p in (root / "sequences").glob("*") if p.is_dir())
        if not seqs or (seqs[0] / wanted).is_dir():
            return wanted
        present = [c for c in CAMERAS if (seqs[0] / c).is_dir()]
        return present[0] if len(present) == 1 else wanted

    def default_split(self, split: str, available: list[str]) -> list[str]:
        n_val = max(0, min(int(self.cfg.synth.val_sequences), len(available) - 1))
        return available[len(available) - n_val :] if split == "val" else available[: len(available) - n_val]

    def depth_path(self, seq: str, frame: int) -> Path:
        return self.sequence_path(seq) / "depth" / f"{frame:06d}.png"

    def load_depth(self, seq: str, frame: int) -> np.ndarray:
        p = self.depth_path(seq, frame)
        if not p.is_file():
            raise DataError(p, "depth map not found")
        return read_depth_png(p)
