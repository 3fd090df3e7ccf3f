"""The paper's tables from result JSON files (``savo report``).

Result JSON schema (one object per method; a file may hold one object or a list of them)::

    {
      "name": "Ours",              # required: the row name ("Baseline+code", ...)
      "dataset": "K",              # optional, default "K" ("CS+K": pre-trained on Cityscapes)
      "supervision": "-",          # optional, Table 1's Supervision column, default "-"
      "ablation": false,           # optional: true puts the rows into Tables 3 and 4
      "depth": {                   # optional: metrics per cap (metres), as eval-depth writes
        "80": {"abs_rel": 0.150, "sq_rel": 1.127, "rmse": 5.564, "rmse_log": 0.229,
               "a1": 0.823, "a2": 0.936, "a3": 0.974},
        "50": {...}
      },
      "pose": {                    # optional: snippet ATE per KITTI odometry sequence
        "09": {"ate_mean": 0.0030, "ate_std": 0.0014},
        "10": {"ate_mean": 0.0029, "ate_std": 0.0012}
      }
    }

``depth`` may also be one flat ``savo eval-depth --json`` result (metric keys plus
``cap``) or a list of them. Tables:

- Table 1 (depth): Method, Supervision, Dataset, Cap, the seven metrics; one block per
  cap, largest cap first, rows in input order;
- Table 2 (pose): Method, Seq.09, Seq.10 as ``mean ± std``;
- Tables 3 and 4: the same for the ``ablation`` results (Table 3 without Supervision).

Depth metrics are printed with 3 decimals, ATE with 4; a missing value is ``-``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Sequence

from savo.errors import DataError
from savo.eval.depth_metrics import DEPTH_METRIC_KEYS, DEPTH_METRIC_TITLES
from savo.eval.tables import Math, Table, to_latex, to_markdown

__all__ = ["MethodResult", "load_results", "parse_result", "build_tables", "render_report", "POSE_SEQUENCES"]

POSE_SEQUENCES = ("09", "10")
_DEPTH_LATEX = ["Abs Rel", "Sq Rel", "RMSE", "RMSE log", r"$\delta<1.25$", r"$\delta<1.25^{2}$", r"$\delta<1.25^{3}$"]
MISSING = "-"


@dataclass
class MethodResult:
    name: str
    dataset: str = "K"
    supervision: str = "-"
    ablation: bool = False
    depth: dict[float, dict[str, float]] = field(default_factory=dict)  # cap -> metrics
    pose: dict[str, dict[str, float]] = field(default_factory=dict)  # sequence -> ate_mean/ate_std


def _cap(value: Any, source: str) -> float:
    try:
        cap = float(str(value).rstrip("m"))
    except ValueError:
        raise DataError(source, f"depth cap {value!r} is not a number of metres") from None
    return cap


def _number(value: Any, where: str, source: str) -> float | None:
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise DataError(source, f"{where} must be a number, got {value!r}")
    return float(value)


def parse_result(obj: Any, source: str = "<result>") -> MethodResult:
    """Validate one result object of the module's schema."""
    if not isinstance(obj, dict):
        raise DataError(source, f"a result must be a JSON object, got {type(obj).__name__}")
    name = obj.get("name")
    if not isinstance(name, str) or not name:
        raise DataError(source, "a result needs a non-empty string 'name'")
    res = MethodResult(
        name=name,
        dataset=str(obj.get("dataset", "K")),
        supervision=str(obj.get("supervision", "-")),
        ablation=bool(obj.get("ablation", False)),
    )
    depth = obj.get("depth")
    if depth is not None:
        if isinstance(depth, dict) and "cap" in depth:
            depth = [depth]
        if isinstance(depth, list):
            items = [(d.get("cap") if isinstance(d, dict) else None, d) for d in depth]
        elif isinstance(depth, dict):
            items = list(depth.items())
        else:
            raise DataError(source, f"{name}: 'depth' must be an object keyed by cap or a list")
        for cap, metrics in items:
            if cap is None or not isinstance(metrics, dict):
                raise DataError(source, f"{name}: each depth entry needs a cap and an object of metrics")
            c = _cap(cap, source)
            res.depth[c] = {
                k: _number(metrics.get(k), f"{name}: depth[{cap}].{k}", source) for k in DEPTH_METRIC_KEYS
            }
    pose = obj.get("pose")
    if pose is not None:
        if not isinstance(pose, dict):
            raise DataError(source, f"{name}: 'pose' must be an object keyed by sequence")
        for seq, m in pose.items():
            if not isinstance(m, dict):
                raise DataError(source, f"{name}: pose[{seq}] must be an object")
            res.pose[f"{int(seq):02d}" if str(seq).isdigit() else str(seq)] = {
                k: _number(m.get(k), f"{name}: pose[{seq}].{k}", source) for k in ("ate_mean", "ate_std")
            }
    return res


def load_results(paths: Iterable[str | Path]) -> list[MethodResult]:
    """Read result JSON files (each one object or a list of objects), in order."""
    results: list[MethodResult] = []
    for p in paths:
        p = Path(p)
        if not p.is_file():
            raise DataError(p, "result file not found")
        try:
            obj = json.loads(p.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
            raise DataError(p, f"not a JSON file ({e})") from None
        for item in obj if isinstance(obj, list) else [obj]:
            results.append(parse_result(item, str(p)))
    return results


def _fmt(v: float | None, digits: int) -> str:
    return MISSING if v is None else f"{v:.{digits}f}"


def _cap_text(cap: float) -> str:
    return f"{cap:g}m"


def _ate_cell(m: dict[str, float | None] | None) -> str:
    if not m or m.get("ate_mean") is None:
        return MISSING
    mean = _fmt(m["ate_mean"], 4)
    if m.get("ate_std") is None:
        return mean
    std = _fmt(m["ate_std"], 4)
    return Math(f"{mean} ± {std}", f"{mean}$\\pm${std}")


def _depth_table(results: Sequence[MethodResult], title: str, label: str, supervision: bool) -> Table | None:
    caps = sorted({c for r in results for c in r.depth}, reverse=True)
    rows, groups = [], []
    for cap in caps:
        block = 0
        for r in results:
            if cap not in r.depth:
                continue
            m = r.depth[cap]
            lead = [r.name] + ([r.supervision] if supervision else []) + [r.dataset, _cap_text(cap)]
            rows.append(lead + [_fmt(m[k], 3) for k in DEPTH_METRIC_KEYS])
            block += 1
        groups.append(block)
    if not rows:
        return None
    head = ["Method"] + (["Supervision"] if supervision else []) + ["Dataset", "Cap"]
    return Table(
        title=title,
        headers=head + list(DEPTH_METRIC_TITLES),
        latex_headers=head + _DEPTH_LATEX,
        rows=rows,
        groups=groups,
        label=label,
    )


def _pose_table(results: Sequence[MethodResult], title: str, label: str) -> Table | None:
    rows = [[r.name] + [_ate_cell(r.pose.get(s)) for s in POSE_SEQUENCES] for r in results if r.pose]
    if not rows:
        return None
    head = ["Method"] + [f"Seq.{s}" for s in POSE_SEQUENCES]
    return Table(title=title, headers=head, rows=rows, label=label)


def build_tables(results: Sequence[MethodResult]) -> list[Table]:
    """Tables 1-4 of the paper that the results fill (empty ones are left out)."""
    main = [r for r in results if not r.ablation]
    abl = [r for r in results if r.ablation]
    tables = [
        _depth_table(main, "Table 1: Monocular depth on the Eigen split of KITTI", "deptheval", supervision=True),
        _pose_table(main, "Table 2: Absolute Trajectory Error (ATE) on KITTI odometry sequences 09 and 10", "ATE"),
        _depth_table(abl, "Table 3: Ablation study on depth estimation", "ablation_depth_table", supervision=False),
        _pose_table(abl, "Table 4: Ablation study on pose estimation (ATE)", "ablation_ATE"),
    ]
    return [t for t in tables if t is not None]


def render_report(results: Sequence[MethodResult], fmt: str = "markdown") -> str:
    """The tables as ``markdown``, ``latex`` or ``both`` (Markdown first)."""
    if fmt not in ("markdown", "latex", "both"):
        raise ValueError(f"unknown format {fmt!r}")
    tables = build_tables(results)
    if not tables:
        raise DataError(None, "the results hold no depth or pose metrics: nothing to report")
    parts = []
    if fmt in ("markdown", "both"):
        parts.append("\n".join(to_markdown(t) for t in tables))
    if fmt in ("latex", "both"):
        parts.append("\n".join(to_latex(t) for t in tables))
    return "\n".join(parts)
