"""What a training run reports: ``metrics.jsonl``, TensorBoard, progress bar or log lines.

- ``metrics.jsonl``: one JSON object per line, one line per training step, append-only
  and flushed after every line, so a killed run keeps everything up to its last step.
  Non-finite numbers are written as ``null`` (strict JSON). On resume from step ``s`` the
  file is first cut to the lines with ``step <= s`` (:func:`truncate_metrics`), so a
  re-done step never appears twice.
- TensorBoard (``tb/``): a scalar per loss term, lr, validation value; every
  ``train.image_every`` steps the depth (colour-mapped disparity), the warped source view
  and the explainability mask of the first clip.
- Progress: a tqdm bar with it/s and ETA when stderr is a terminal, otherwise a plain
  line every ``train.log_every`` steps (logs of batch jobs stay readable).
"""

from __future__ import annotations

import json
import logging
import math
import sys
import time
from pathlib import Path
from typing import Any, TextIO

import numpy as np
import torch

from savo.errors import DataError
from savo.eval.plots import colorize_depth
from savo.models.outputs import SequenceOutputs
from savo.utils.atomic import atomic_write_text

log = logging.getLogger(__name__)


def _jsonable(value: Any) -> Any:
    if isinstance(value, torch.Tensor):
        value = value.item() if value.numel() == 1 else value.tolist()
    if isinstance(value, (np.floating, np.integer)):
        value = value.item()
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    return value


def read_metrics(path: str | Path, damaged: list[int] | None = None) -> list[dict[str, Any]]:
    """All records of a ``metrics.jsonl``. A line that is not a JSON object with an integer
    ``step`` (the torn last line of a killed run, bytes a crash garbled) is skipped; its
    line number is appended to ``damaged`` when given."""
    records = []
    path = Path(path)
    if not path.is_file():
        return records
    text = path.read_bytes().decode("utf-8", errors="replace")
    for n, line in enumerate(text.splitlines(), start=1):
        line = line.strip()
        if not line:
            continue
        try:
            record = json.loads(line)
        except json.JSONDecodeError:
            record = None
        if not isinstance(record, dict) or not isinstance(record.get("step"), int) or isinstance(record["step"], bool):
            if damaged is not None:
                damaged.append(n)
            continue
        records.append(record)
    return records


def truncate_metrics(path: str | Path, last_step: int) -> int:
    """Keep only the records with ``step <= last_step`` (atomic rewrite); returns how many stay.

    Damaged lines are dropped with a warning naming the file and the lines."""
    path = Path(path)
    if not path.is_file():
        return 0
    damaged: list[int] = []
    kept = [r for r in read_metrics(path, damaged) if r["step"] <= last_step]
    if damaged:
        shown = ", ".join(map(str, damaged[:5])) + (" ..." if len(damaged) > 5 else "")
        log.warning(
            "%s: dropped %d damaged line(s) (line %s; a crash mid-write); the run carries on from step %d",
            path, len(damaged), shown, last_step,
        )
    atomic_write_text(path, "".join(json.dumps(r) + "\n" for r in kept))
    return len(kept)


class MetricsLog:
    """Append-only ``metrics.jsonl`` writer (a no-op when ``enabled`` is False, e.g. rank > 0)."""

    def __init__(self, path: str | Path, enabled: bool = True):
        self.path = Path(path)
        self.enabled = enabled
        self._file: TextIO | None = None
        if enabled:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._file = open(self.path, "a", encoding="utf-8")

    def write(self, record: dict[str, Any]) -> None:
        if self._file is None:
            return
        try:
            self._file.write(json.dumps(_jsonable(record)) + "\n")
            self._file.flush()
        except OSError as e:
            raise DataError(
                self.path, f"cannot append the step-{record.get('step')} record ({e.strerror or e}); the lines before it are kept"
            ) from None

    def close(self) -> None:
        if self._file is not None:
            try:
                self._file.close()
            except OSError:
                pass  # a full disk: write() has already said so; a torn last line is dropped on resume
            self._file = None


def disparity_colormap(depth: torch.Tensor) -> np.ndarray:
    """depth (1, H, W) or (H, W) -> (H, W, 3) uint8 RGB: magma of the disparity from 0 to its
    95th percentile (near = bright), the usual way depth is shown."""
    return colorize_depth(depth.detach().float().cpu().reshape(depth.shape[-2:]).numpy(), vmin=0.0)


class TensorBoardLog:
    """Scalars and images under ``logdir`` (a no-op when ``enabled`` is False).

    ``purge_step``: on resume, events of an earlier attempt at steps >= it are discarded by
    TensorBoard, so the curves do not double back.
    """

    def __init__(self, logdir: str | Path, enabled: bool = True, purge_step: int | None = None):
        self.writer = None
        if enabled:
            from torch.utils.tensorboard import SummaryWriter

            self.writer = SummaryWriter(log_dir=str(logdir), purge_step=purge_step)

    def scalars(self, step: int, values: dict[str, Any], prefix: str) -> None:
        if self.writer is None:
            return
        for name, value in values.items():
            if isinstance(value, dict):
                self.scalars(step, value, f"{prefix}/{name}")
                continue
            if isinstance(value, (bool, str)) or value is None:
                continue
            v = float(value)
            if math.isfinite(v):
                self.writer.add_scalar(f"{prefix}/{name}", v, step)

    def images(self, step: int, outputs: SequenceOutputs | None, batch: dict[str, Any]) -> None:
        """Depth of frame 1 of clip 0, frame 0 warped into frame 1 (finest scale), its mask,
        and the real frame 1 to compare with."""
        if self.writer is None:
            return
        if outputs is None:
            return
        self.writer.add_image("images/depth", disparity_colormap(outputs.depth[0][0, 1]), step, dataformats="HWC")
        if outputs.warped is not None:
            warped = outputs.warped[0][0, 0].detach().float().clamp(0, 1).cpu()
            self.writer.add_image("images/warped", warped, step, dataformats="CHW")
            self.writer.add_image("images/target", batch["images"][0, 1].detach().float().cpu(), step, dataformats="CHW")
        if outputs.mask is not None:
            mask = outputs.mask[0][0, 0].detach().float().clamp(0, 1).cpu()
            self.writer.add_image("images/mask", mask, step, dataformats="CHW")

    def flush(self) -> None:
        if self.writer is not None:
            self.writer.flush()

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()
            self.writer = None


def _format_seconds(seconds: float) -> str:
    if not math.isfinite(seconds):
        return "?"
    seconds = int(round(seconds))
    h, rem = divmod(seconds, 3600)
    m, s = divmod(rem, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m:02d}:{s:02d}"


class Progress:
    """Progress of steps ``initial+1 .. total``: a tqdm bar on a terminal, else log lines."""

    def __init__(
        self,
        total: int,
        initial: int,
        log_every: int,
        enabled: bool = True,
        stream: TextIO | None = None,
        deadline: float | None = None,
    ):
        # deadline: time.perf_counter() at which a wall-clock budget (train.max_minutes) stops
        # the run; the ETA is then the sooner of the two ends.
        self.deadline = deadline
        self.total = total
        self.initial = initial
        self.log_every = max(1, log_every)
        self.enabled = enabled
        self.stream = stream or sys.stderr
        self.started = time.perf_counter()
        self.bar = None
        if enabled and getattr(self.stream, "isatty", lambda: False)():
            from tqdm import tqdm

            self.bar = tqdm(total=total, initial=initial, unit="it", dynamic_ncols=True, file=self.stream)

    def update(self, step: int, summary: dict[str, float]) -> None:
        if not self.enabled:
            return
        text = " ".join(f"{k} {v:.4g}" for k, v in summary.items())
        left = None if self.deadline is None else max(0.0, self.deadline - time.perf_counter())
        if self.bar is not None:
            if left is not None:
                text += f" | time budget ends in {_format_seconds(left)}"
            self.bar.update(step - self.bar.n)
            self.bar.set_postfix_str(text, refresh=False)
            return
        if step % self.log_every and step != self.total:
            return
        elapsed = time.perf_counter() - self.started
        rate = (step - self.initial) / elapsed if elapsed > 0 else float("nan")
        eta = (self.total - step) / rate if rate > 0 else float("nan")
        if left is not None and not eta < left:
            eta = left
        print(
            f"step {step}/{self.total} {text} | {rate:.2f} it/s, elapsed {_format_seconds(elapsed)}, "
            f"ETA {_format_seconds(eta)}",
            file=self.stream,
            flush=True,
        )

    def message(self, text: str) -> None:
        """A line that does not break the bar."""
        if not self.enabled:
            return
        if self.bar is not None:
            self.bar.write(text, file=self.stream)
        else:
            print(text, file=self.stream, flush=True)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None
