"""Memory and speed of ``savo infer`` over a long input: do they stay constant?

Runs the whole ``savo infer`` pipeline (:func:`savo.infer.stream.run.infer_to_folder`: the
engine, the depth maps, the per-frame records and trajectories appended as it goes) over a
synthetic video of ``--frames`` small frames, once as it is and once with
``--camera-height`` (the depth maps wait in ``depth_spill.f32`` for the scale, then are
written at the end), each in a fresh process. A thread samples the resident memory (``/proc/self/statm``) with the
frames done; the frames per second come from the ``wall_s`` of each record of
``frames.jsonl``.

Reports, for each run: RSS after the first 1000 frames and its largest growth after them
(the end of the run included: the metric rewrite, the summary), the frames per second of
the first 1000 and of the last 1000 frames and their ratio, the process CPU time per frame
of the same windows, and the median ms of the engine step, the read and the writes of a
frame in both windows (from the records: which stage, if any, slows). The targets of
issue 41: growth at most 50 MB, last-1000 fps within 10 % of the first 1000's. On a machine
shared with other programs the wall clock (and OpenCV's idle worker threads, the CPU time)
move with their load: compare the medians of the stages.

The model is an untrained one of the CPU preset at ``--size`` (random weights: speed and
memory do not depend on them); the video a smooth random texture panning one pixel a frame
with a little noise (no frame repeats the previous, none is skipped).

Usage::

    python benchmarks/stream_memory.py                        # 20000 frames at 64x96, both runs
    python benchmarks/stream_memory.py --frames 3000 --runs plain
    python benchmarks/stream_memory.py --json stream.json
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import torch

REPO = Path(__file__).resolve().parents[1]
WINDOW = 1000


def make_checkpoint(path: Path, hw: tuple[int, int]) -> Path:
    from savo.config import load_config
    from savo.models.sequence_model import SequenceModel
    from savo.train.checkpoint import make_checkpoint as assemble
    from savo.train.checkpoint import save_checkpoint

    cfg = load_config("cpu", [f"data.height={hw[0]}", f"data.width={hw[1]}", "model.encoder_channels=[8,8,16,16,16,16]",
                              "model.code_dim=16", "model.lstm_hidden=16"])
    torch.manual_seed(0)
    return save_checkpoint(path, assemble(step=0, config=cfg, model=SequenceModel.from_config(cfg)))


def make_video(path: Path, n: int, hw: tuple[int, int]) -> Path:
    """An MJPG AVI of ``n`` frames: a random texture (period 2000 px) panning right."""
    import cv2

    h, w = hw
    rng = np.random.default_rng(0)
    period = 2000
    big = cv2.GaussianBlur((rng.random((h, period + w, 3)) * 255).astype(np.uint8), (0, 0), 2.0)
    big[:, period:] = big[:, :w]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10.0, (w, h))
    for i in range(n):
        x = i % period
        frame = big[:, x : x + w].astype(np.int16) + rng.integers(-3, 4, (h, w, 3), dtype=np.int16)
        writer.write(frame.clip(0, 255).astype(np.uint8))
    writer.release()
    return path


def rss_mb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


class Sampler(threading.Thread):
    """(frames done, RSS MB, process CPU seconds) every ``every`` seconds; frames counted
    from frames.jsonl's newlines."""

    def __init__(self, records: Path, every: float = 0.1):
        super().__init__(daemon=True)
        self.records, self.every = records, every
        self.samples: list[tuple[int, float, float]] = []
        self.done = threading.Event()

    def run(self) -> None:
        offset, lines = 0, 0
        while not self.done.is_set():
            if self.records.is_file():
                with open(self.records, "rb") as f:
                    f.seek(offset)
                    chunk = f.read()
                offset += len(chunk)
                lines += chunk.count(b"\n")
            self.samples.append((lines, rss_mb(), time.process_time()))
            self.done.wait(self.every)


def fps_of(walls: np.ndarray, lo: int, hi: int) -> float:
    """Frames per second of frames lo..hi-1 (from the wall clock of their records)."""
    return (hi - lo - 1) / (walls[hi - 1] - walls[lo])


def cpu_ms_per_frame(samples: np.ndarray, lo: int, hi: int) -> float:
    """Process CPU milliseconds per frame over frames lo..hi: from the last sample at or
    before ``lo`` frames to the first at or after ``hi`` (not the setup before the first
    frame, nor the end of the run after the last)."""
    frames, cpu = samples[:, 0], samples[:, 2]
    a = np.flatnonzero(frames <= lo)[-1]
    b = np.flatnonzero(frames >= hi)[0]
    return 1000.0 * (cpu[b] - cpu[a]) / max(frames[b] - frames[a], 1)


def run_once(name: str, ckpt: Path, video: Path, out: Path, camera_height: float | None) -> dict:
    from savo.infer.stream.options import InferOptions
    from savo.infer.stream.run import infer_to_folder

    sampler = Sampler(out / "frames.jsonl")
    sampler.start()
    t0 = time.perf_counter()
    summary = infer_to_folder(InferOptions(
        checkpoint=ckpt, input=video, out=out, progress=False, plot=False, precision="fp32",
        fx=80.0 if camera_height else None, camera_height=camera_height,
    ))
    wall = time.perf_counter() - t0
    sampler.done.set()
    sampler.join()
    records = [json.loads(line) for line in (out / "frames.jsonl").read_text().splitlines()]
    walls = np.asarray([r["wall_s"] for r in records])
    n = len(walls)
    stages = {}  # median ms of the engine step, the read and the writes, first and last 1000 frames
    for k in ("total", "read", "write"):
        ms = np.asarray([r["ms"][k] for r in records])
        stages[f"ms_{k}_first_last_1000"] = [round(float(np.median(ms[1:WINDOW])), 2), round(float(np.median(ms[-WINDOW:])), 2)]
    del records
    samples = np.asarray(sampler.samples)
    after = samples[samples[:, 0] >= WINDOW]
    rss_1k = float(after[0, 1]) if len(after) else float("nan")
    end_of_stream = np.flatnonzero(samples[:, 0] >= n)[0]  # the first sample once every frame is done
    first, last = fps_of(walls, 0, WINDOW), fps_of(walls, n - WINDOW, n)
    cpu_first, cpu_last = cpu_ms_per_frame(samples, 0, WINDOW), cpu_ms_per_frame(samples, n - WINDOW, n)
    return {
        "run": name,
        "frames": n,
        "rss_mb_at_1000": round(rss_1k, 1),
        "rss_mb_end_of_stream": round(float(samples[end_of_stream, 1]), 1),
        "rss_growth_mb_in_stream": round(float(samples[: end_of_stream + 1, 1].max() - rss_1k), 1),
        "rss_growth_mb_after_1000": round(float(after[:, 1].max() - rss_1k), 1) if len(after) else None,
        "fps_first_1000": round(first, 1),
        "fps_last_1000": round(last, 1),
        "fps_last_over_first": round(last / first, 3),
        "cpu_ms_per_frame_first_1000": round(cpu_first, 2),
        "cpu_ms_per_frame_last_1000": round(cpu_last, 2),
        "cpu_last_over_first": round(cpu_last / cpu_first, 3),
        **stages,
        "wall_s": round(wall, 1),
        "summary_throughput_fps": summary["throughput_fps"],
    }


def cpu_name() -> str:
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return platform.processor()
    model = next((line.split(":", 1)[1].strip() for line in text.splitlines() if line.startswith("model name")), "?")
    flags = next((line.split(":", 1)[1].split() for line in text.splitlines() if line.startswith("flags")), [])
    have = [f for f in ("avx2", "avx512f", "avx512_bf16", "amx_bf16") if f in flags]
    return f"{model} ({os.cpu_count()} cores; {', '.join(have) or 'no avx2'})"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--frames", type=int, default=20000)
    parser.add_argument("--size", default="64x96", help="HxW of the frames and of the network (default 64x96)")
    parser.add_argument("--runs", nargs="+", default=["plain", "camera-height"], choices=["plain", "camera-height"])
    parser.add_argument("--threads", type=int, default=1, help="torch intra-op threads (default 1)")
    parser.add_argument("--json", help="also write the figures here")
    parser.add_argument("--child", nargs=2, metavar=("CKPT", "VIDEO"), help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.frames < 2 * WINDOW:
        parser.error(f"--frames must be at least {2 * WINDOW}")
    hw = tuple(int(v) for v in args.size.split("x"))
    torch.set_num_threads(args.threads)
    rows = []
    with tempfile.TemporaryDirectory(prefix="savo-stream-") as tmp:
        tmp = Path(tmp)
        if args.child:  # one run in this process (each run gets a fresh process: its own RSS)
            ckpt, video = Path(args.child[0]), Path(args.child[1])
            row = run_once(args.runs[0], ckpt, video, tmp / "out", 1.65 if args.runs[0] == "camera-height" else None)
            print(json.dumps(row))
            return 0
        ckpt = make_checkpoint(tmp / "model.pt", hw)
        video = make_video(tmp / "long.avi", args.frames, hw)
        for name in args.runs:
            cmd = [sys.executable, __file__, "--runs", name, "--frames", str(args.frames), "--size", args.size,
                   "--threads", str(args.threads), "--child", str(ckpt), str(video)]
            done = subprocess.run(cmd, check=True, stdout=subprocess.PIPE, text=True)
            rows.append(json.loads(done.stdout.strip().splitlines()[-1]))
            print(json.dumps(rows[-1]), file=sys.stderr)
    info = {"cpu": cpu_name(), "torch_threads": args.threads, "size": args.size, "frames": args.frames,
            "python": platform.python_version(), "torch": torch.__version__}
    print(f"savo infer over {args.frames} frames at {args.size}; {info['cpu']}; torch threads {args.threads}")
    print("| run | RSS at 1k frames | growth after 1k | fps first / last 1k | CPU ms a frame first / last 1k |")
    print("|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['run']} | {r['rss_mb_at_1000']} MB | {r['rss_growth_mb_after_1000']} MB | "
              f"{r['fps_first_1000']} / {r['fps_last_1000']} ({r['fps_last_over_first']}x) | "
              f"{r['cpu_ms_per_frame_first_1000']} / {r['cpu_ms_per_frame_last_1000']} ({r['cpu_last_over_first']}x) |")
    if args.json:
        Path(args.json).write_text(json.dumps({"info": info, "runs": rows}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
