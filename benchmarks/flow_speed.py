"""Data-pipeline speed: the optical flow per frame pair, and whole training items, per process.

Reports medians over ``--repeats`` of

- ``flow_ms``: one ``dense_flow`` call (``--flow-method``: farneback or dis) on a grey
  frame pair at the network size;
- ``item_ms`` (aug / no aug): one ``dataset[i]`` of ``data.seq_len`` frames (decode, resize,
  augmentation, ``seq_len`` flows), and the same without flow;
- ``cached_item_ms``: an un-augmented item whose flows come from a filled flow cache.

Frames: the real KITTI odometry sample of ``../shared/data`` (seq 06, 1226x370 grey) when
present, else a panning random texture written to a temp folder. One process: a
DataLoader with N workers gives about N times the items per second on N free cores.

Usage::

    python benchmarks/flow_speed.py                    # 128x416, seq_len 15
    python benchmarks/flow_speed.py --size 64x192 --seq-len 9
    python benchmarks/flow_speed.py --flow-method dis
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from savo.config import load_config
from savo.data import build_dataset
from savo.data.flow import dense_flow, to_grey

REPO = Path(__file__).resolve().parents[1]


def _median_ms(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return 1000.0 * float(np.median(times))


def _sample_root(tmp: Path) -> tuple[Path, str]:
    real = REPO.parent / "shared" / "data" / "kitti_odometry"
    if (real / "sequences" / "06" / "image_0").is_dir():
        return real, "image_0"
    rng = np.random.default_rng(0)
    big = cv2.GaussianBlur(rng.random((375, 1242 + 200, 3)).astype(np.float32), (0, 0), 2.0)
    big = (255 * (big - big.min()) / (big.max() - big.min())).astype(np.uint8)
    seq = tmp / "sequences" / "06"
    (seq / "image_2").mkdir(parents=True)
    for i in range(40):
        cv2.imwrite(str(seq / "image_2" / f"{i:06d}.png"), big[:, 4 * i : 4 * i + 1242])
    (seq / "calib.txt").write_text("P2: 718.9 0 607.2 0 0 718.9 185.2 0 0 0 1 0\n")
    return tmp, "image_2"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--size", default="128x416", help="HxW network size")
    ap.add_argument("--seq-len", type=int, default=15)
    ap.add_argument("--repeats", type=int, default=10)
    ap.add_argument("--flow-method", default="farneback", choices=("farneback", "dis"))
    args = ap.parse_args()
    h, w = (int(v) for v in args.size.lower().split("x"))
    with tempfile.TemporaryDirectory() as tmp_dir:
        tmp = Path(tmp_dir)
        root, camera = _sample_root(tmp / "data")
        overrides = [
            "model.use_tc=false",
            "data.kind=kitti_odometry",
            f"data.root={root}",
            f"data.camera={camera}",
            "data.train_sequences=['06']",
            "data.val_sequences=['06']",
            f"data.height={h}",
            f"data.width={w}",
            f"data.seq_len={args.seq_len}",
            f"data.flow_cache={tmp / 'flows'}",
            f"data.flow_method={args.flow_method}",
        ]
        cfg = load_config(None, overrides)
        train = build_dataset(cfg, "train", with_flow=True)
        a = to_grey(train.resized_frame("06", 0))
        b = to_grey(train.resized_frame("06", 1))
        res = {"size": f"{h}x{w}", "seq_len": args.seq_len, "flow_method": args.flow_method, "opencv_threads": cv2.getNumThreads()}
        res["flow_ms"] = _median_ms(lambda: dense_flow(a, b, train.flow_params), args.repeats * 3)
        res["item_ms_aug"] = _median_ms(lambda: train[(0, 0)], args.repeats)
        train.with_flow = False
        res["item_ms_aug_noflow"] = _median_ms(lambda: train[(0, 0)], args.repeats)
        val = build_dataset(cfg, "val", with_flow=True)
        val[0]  # fills the cache for this clip
        res["cached_item_ms"] = _median_ms(lambda: val[0], args.repeats)
        print(json.dumps(res, indent=2))


if __name__ == "__main__":
    main()
