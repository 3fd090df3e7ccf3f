"""Walk a dataset before training and report everything that would break a run.

``check_dataset(cfg)`` builds the train and val splits and, per sequence, reports:

- missing frames: gaps in the frame numbering, or frames a ``times.txt`` /
  ``timestamps.txt`` lists that are not on disk;
- unreadable images: every frame is decoded (``quick=True``: existence only), and a frame
  whose size differs from its sequence's first frame, or that is grey where the first is
  colour (or the reverse: PNG / JPEG / PGM / PPM headers);
- missing or malformed calibration (the intrinsics of every sequence are read);
- pose files that do not parse or have fewer lines than the frames need;
- missing or unreadable depth maps (datasets with depth);
- sequences too short for one clip of ``data.seq_len`` frames plus the frame before.

Problems are ``(path, what is wrong)``; a split without any clip is a problem for train
and a warning for val. The report prints a summary (sequences, frames, clips per split).
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

from savo.config import Config
from savo.data.base import SPLITS, SequenceDataset
from savo.data.factory import build_dataset
from savo.errors import DataError, SavoError
from savo.io.kitti import image_colour

__all__ = ["DataReport", "check_dataset", "check_split"]

MAX_LISTED_PER_SEQUENCE = 20


@dataclass
class DataReport:
    kind: str
    root: str | None
    problems: list[tuple[str, str]] = field(default_factory=list)
    warnings: list[tuple[str, str]] = field(default_factory=list)
    splits: dict[str, dict[str, int]] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return not self.problems

    def problem(self, path, what: str) -> None:
        entry = (str(path) if path is not None else "-", what)
        if entry not in self.problems:  # the same root / calib problem shows once, not per split
            self.problems.append(entry)

    def warning(self, path, what: str) -> None:
        entry = (str(path) if path is not None else "-", what)
        if entry not in self.warnings:
            self.warnings.append(entry)

    def error(self, e: SavoError) -> None:
        if isinstance(e, DataError):
            self.problem(e.path, e.problem)
        else:
            self.problem(None, str(e))

    def format(self) -> str:
        lines = [f"dataset {self.kind} at {self.root}"]
        for split, s in self.splits.items():
            lines.append(f"  {split}: {s['sequences']} sequences, {s['frames']} frames, {s['clips']} clips")
        for path, what in self.warnings:
            lines.append(f"warning: {path}: {what}")
        if self.problems:
            lines.append(f"{len(self.problems)} problem(s):")
            lines.extend(f"  {path}: {what}" for path, what in self.problems)
        else:
            lines.append("no problems found")
        return "\n".join(lines)

    def raise_if_problems(self) -> None:
        """DataError naming the first problems (for a trainer that refuses broken data)."""
        if self.problems:
            shown = "; ".join(f"{p}: {w}" for p, w in self.problems[:5])
            more = f" (and {len(self.problems) - 5} more; run savo check-data)" if len(self.problems) > 5 else ""
            raise DataError(None, f"{len(self.problems)} dataset problem(s): {shown}{more}")


def _check_frame(ds: SequenceDataset, seq: str, fid: int, quick: bool):
    """None if fine, else (path, problem); or the frame's (h, w) when decoded."""
    try:
        if quick:
            p = ds.image_path(seq, fid)
            if p is not None and not p.is_file():
                return ("missing", (str(p), "frame not found"))
            if ds.has_depth and hasattr(ds, "depth_path"):
                dp = ds.depth_path(seq, fid)
                if not dp.is_file():
                    return ("missing", (str(dp), "depth map not found"))
            return None
        img = ds.load_frames(seq, [fid])[0]
        if ds.has_depth:
            ds.load_depth(seq, fid)
        p = ds.image_path(seq, fid)
        colour = image_colour(p) if p is not None else None
        return ("size", (tuple(img.shape[:2]), colour))
    except DataError as e:
        return ("missing", (str(e.path) if e.path is not None else ds.frame_name(seq, fid), e.problem))


def check_split(
    ds: SequenceDataset, report: DataReport, quick: bool = False, workers: int | None = None, bar=None
) -> None:
    """Add the problems of every sequence of ``ds`` to ``report``."""
    span = ds.seq_len * ds.frame_step + 1
    # Video frames decode in order from one reader; image files decode in parallel threads
    # (OpenCV releases the GIL while decoding).
    sequential = getattr(ds, "sequential_reads", False)
    pool = None if sequential else ThreadPoolExecutor(max(1, workers or os.cpu_count() or 1))
    try:
        for seq in ds.sequences:
            ids = [int(i) for i in ds.frame_ids(seq)]
            seq_path = ds.sequence_path(seq) or seq
            try:
                ds.intrinsics_cached(seq)
            except SavoError as e:
                report.error(e)
            pose_path = ds.pose_path(seq)
            if pose_path is not None and pose_path.is_file():
                try:
                    poses = ds.load_poses(seq)
                    if ids and len(poses) < ids[-1] + 1:
                        report.problem(
                            pose_path,
                            f"{len(poses)} poses, but the frames of {seq} go up to {ids[-1]} "
                            f"(needs {ids[-1] + 1} lines)",
                        )
                except SavoError as e:
                    report.error(e)
            try:
                expected = ds.expected_frame_count(seq)
            except SavoError as e:
                report.error(e)
                expected = None
            if not ids:
                where = ds.image_path(seq, 0)
                report.problem(where.parent if where is not None else seq_path, "no frames found")
                continue
            if expected is not None:
                n, source = expected
                wanted = range(n)
                why = f"listed in {source}, not on disk"
                if ids[-1] >= n:
                    report.problem(source, f"lists {n} frames but {seq} has frames up to {ids[-1]}")
            else:
                wanted = range(ids[0], ids[-1] + 1)
                why = "missing (gap in the frame numbering)"
            present = set(ids)
            missing = [f for f in wanted if f not in present]
            for f in missing[:MAX_LISTED_PER_SEQUENCE]:
                report.problem(ds.image_path(seq, f) or ds.frame_name(seq, f), f"frame {why}")
            if len(missing) > MAX_LISTED_PER_SEQUENCE:
                report.problem(seq_path, f"... and {len(missing) - MAX_LISTED_PER_SEQUENCE} more missing frames")
            if len(ids) < span:
                report.problem(
                    seq_path,
                    f"only {len(ids)} frames: too short for one clip of data.seq_len={ds.seq_len} "
                    f"(needs {span} frames with the one before, at data.frame_step={ds.frame_step})",
                )
            results = (
                pool.map(lambda f: _check_frame(ds, seq, f, quick), ids)
                if pool is not None
                else (_check_frame(ds, seq, f, quick) for f in ids)
            )
            first_size = None
            first_colour = None  # (kind, frame name) of the first frame whose header says
            for fid, r in zip(ids, results):
                if bar is not None:
                    bar.update(1)
                if r is None:
                    continue
                tag, value = r
                if tag == "missing":
                    report.problem(*value)
                    continue
                size, colour = value
                if first_size is None:
                    first_size = size
                elif size != first_size:
                    report.problem(
                        ds.frame_name(seq, fid),
                        f"frame size {size[1]}x{size[0]} differs from the sequence's {first_size[1]}x{first_size[0]}",
                    )
                if colour is not None:
                    if first_colour is None:
                        first_colour = (colour, ds.frame_name(seq, fid))
                    elif colour != first_colour[0]:
                        report.problem(
                            ds.frame_name(seq, fid),
                            f"{colour} image in a sequence that starts with {first_colour[0]} ones "
                            f"({Path(first_colour[1]).name}); all frames must be colour or all grey",
                        )
    finally:
        if pool is not None:
            pool.shutdown()


def check_dataset(
    cfg: Config, quick: bool = False, workers: int | None = None, progress: bool | None = None
) -> DataReport:
    """Check the train and val splits of ``cfg.data``; see the module docstring.

    ``workers`` threads decode images (default: all cores); ``progress``: None shows a
    tqdm bar on a terminal only.
    """
    from tqdm import tqdm

    report = DataReport(kind=cfg.data.kind, root=cfg.data.root)
    for split in SPLITS:
        try:
            ds = build_dataset(cfg, split, with_flow=False, augment=False, allow_empty=True)
        except DataError as e:  # config errors propagate: the CLI reports them and exits 2
            report.error(e)
            continue
        if report.root is None and getattr(ds, "root", None) is not None:
            report.root = str(ds.root)
        report.splits[split] = ds.summary()
        for seq in getattr(ds, "missing_sequences", []):
            report.warning(ds.sequence_path(seq), f"sequence {seq} of the standard {split} split is not present")
        if split == "val" and getattr(ds, "held_out", True) is False:
            report.warning(
                ds.sequence_path(ds.sequences[0]), "too short to hold frames out: val uses the training frames"
            )
        total = ds.summary()["frames"]
        disable = None if progress is None else not progress
        with tqdm(total=total, unit="frame", desc=f"check {split}", disable=disable) as bar:
            check_split(ds, report, quick=quick, workers=workers, bar=bar)
        if len(ds) == 0:
            where = getattr(ds, "root", None)
            if split == "train":
                report.problem(where, "the train split has no clip of data.seq_len frames")
            else:
                report.warning(where, "the val split has no clip (set data.val_sequences to hold some out)")
    return report
