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
a half world that later runs would trust.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np

from savo.config import Config, DataConfig
from savo.data.kitti_odometry import CAMERAS, KittiOdometryDataset
from savo.errors import DataError
from savo.io.kitti import read_depth_png

__all__ = ["SyntheticDataset", "ensure_synthetic_world", "synthetic_world_dir", "default_cache_dir"]


def default_cache_dir() -> Path:
    base = os.environ.get("XDG_CACHE_HOME")
    return (Path(base) if base else Path.home() / ".cache") / "savo"


def _data_cfg(cfg: Config | DataConfig) -> DataConfig:
    return cfg.data if isinstance(cfg, Config) else cfg


def synthetic_world_dir(cfg: Config | DataConfig) -> Path:
    """Where the world of these settings lives (rendered or not)."""
    from savo.synth import SYNTH_VERSION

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
        return target
    if render is None:
        from savo.synth import render_world as render

    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent))
    try:
        os.chmod(tmp, 0o755)  # mkdtemp makes it private; the world is an ordinary cache folder
        if progress:
            print(f"savo: rendering the synthetic world into {target} (once)", flush=True)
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
        try:
            os.rename(tmp, target)
        except OSError:
            if not (target / "sequences").is_dir():  # not a concurrent render that won the race
                raise
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    return target


class SyntheticDataset(KittiOdometryDataset):
    kind = "synthetic"
    has_depth = True

    def __init__(self, cfg: DataConfig, split: str = "train", **kwargs):
        if cfg.root is None:
            from dataclasses import replace

            cfg = replace(cfg, root=str(ensure_synthetic_world(cfg)))
        root = Path(cfg.root).expanduser()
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
