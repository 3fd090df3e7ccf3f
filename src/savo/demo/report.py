"""The demo's outputs: ``report.json``, ``report.md`` (tables in the paper's format and a
verdict computed from the numbers), trajectory / depth / training-curve figures.

``report.json``::

    {
      "trained" | "untrained": {"depth": {...}, "pose": {...}},
      "trained_geometric": {"pose": {...}},               # savo infer's default geometric pose
      "train_mean_depth": {"depth": {...}},             # depth only
      "zero_motion" | "constant_velocity": {"pose": {...}},   # pose only
      "verdict": {"learned": bool, "summary": str, "checks": [...]},
      "info": {...}                                     # split, steps, phases, figures
    }

with ``depth = {"80": {abs_rel, sq_rel, rmse, rmse_log, a1, a2, a3, n, cap}, "50": {...}}``
(:func:`savo.eval.depth_metrics.evaluate_depth`) and ``pose = {SEQ: {"snippet": {ate_mean,
ate_std, re_mean, re_std, n}, "kitti": {t_err, r_err, ate, rpe_trans, rpe_rot, align}}}``
(:func:`savo.eval.pose_metrics.evaluate_pose`; ``t_err``/``r_err`` are null for a sequence
shorter than the devkit's 100 m segments).

The verdict's *required* checks are, on each test sequence: trained abs_rel below the
untrained network's and the training-set mean's at both caps; trained snippet ATE below
zero motion's; trained snippet RE at most half of zero motion's (:data:`MAX_RE_RATIO`:
rotation is learned, not just the mean forward motion); and the turns followed, a yaw
gain in [:data:`YAW_GAIN_RANGE`] with a yaw correlation of at least
:data:`MIN_YAW_CORR` (:mod:`savo.eval.motion_diagnostics`). "Below" means by at least
:data:`MIN_RELATIVE_GAIN` (1 %). Comparisons with constant velocity and the untrained
network's ATE are reported but not required (constant velocity, the training set's mean
step, is a strong baseline for a car on a road); the summary says whether it was beaten.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Sequence

import numpy as np

__all__ = ["LABELS", "MIN_RELATIVE_GAIN", "jsonable", "MAX_RE_RATIO", "YAW_GAIN_RANGE", "MIN_YAW_CORR", "compute_verdict", "assemble", "render_markdown", "write_report", "write_figures", "write_trajectories"]

#: Row names of the tables.
LABELS = {
    "trained": "Trained (ours)",
    "trained_geometric": "Trained, geometric pose",
    "untrained": "Untrained network",
    "train_mean_depth": "Train set mean",
    "zero_motion": "Zero motion",
    "constant_velocity": "Constant velocity (train mean)",
}
# The paper marks self-supervised rows "-"; the train-set mean uses the training GT depth.
_SUPERVISION = {"trained": "-", "untrained": "-", "train_mean_depth": "Depth (train mean)"}
_DEPTH_ROWS = ("train_mean_depth", "untrained", "trained")
_POSE_ROWS = ("zero_motion", "constant_velocity", "untrained", "trained", "trained_geometric")


# ---------------------------------------------------------------------------- verdict
#: A comparison is won when the trained model's error is lower by at least this fraction:
#: a difference in the third digit is noise, not learning.
MIN_RELATIVE_GAIN = 0.01
#: Rotation is learned when the snippet RE is at most this fraction of zero motion's: the
#: model then explains most of the turning, not just the mean forward motion.
MAX_RE_RATIO = 0.5
#: Training steps the CPU preset needs before its rotation and depth can pass the verdict (the
#: demos' step counts are in the README); a failed verdict with fewer steps is a machine too
#: slow for the budget, not a failure to learn, and it says how many minutes would give about
#: STEPS_TO_SUGGEST steps here (a margin above the need).
STEPS_SEEN_TO_LEARN = 800
STEPS_TO_SUGGEST = 1000
#: The turns are followed when the per-frame yaw gain lies in this range (the predicted turns
#: neither less than half nor more than one and a half times the true ones) ...
YAW_GAIN_RANGE = (0.5, 1.5)
#: ... and the predicted yaw correlates with the ground truth's at least this much (the turns
#: come at the right frames, not only in the right amount overall).
MIN_YAW_CORR = 0.7

_UNITS = {"abs_rel": "abs_rel", "ate_mean": "snippet ATE", "re_mean": "snippet RE"}


def _check(
    kind: str, metric: str, where: str, baseline: str, trained: float, other: float, required: bool, ratio: float | None = None
) -> dict:
    """trained < other by MIN_RELATIVE_GAIN, or (with ``ratio``) trained <= ratio * other."""
    threshold = (1.0 - MIN_RELATIVE_GAIN) * other if ratio is None else ratio * other
    passed = bool(trained < threshold) if ratio is None else bool(trained <= threshold)
    unit = _UNITS[metric]
    change = 100.0 * (trained - other) / other if other > 0 else float("nan")
    if ratio is None:
        verb = "beats" if passed else "does NOT beat"
        text = (
            f"{where}: the trained model's {unit} {trained:.4f} {verb} the {LABELS[baseline].lower()}'s {other:.4f} "
            f"({change:+.1f} %)"
        )
    else:
        verb = "is" if passed else "is NOT"
        text = (
            f"{where}: the trained model's {unit} {trained:.4f} {verb} at most {ratio:g}x the "
            f"{LABELS[baseline].lower()}'s {other:.4f} ({trained / other if other > 0 else float('nan'):.2f}x)"
        )
    return {
        "kind": kind,
        "metric": metric,
        "where": where,
        "baseline": baseline,
        "trained": float(trained),
        "other": float(other),
        "passed": passed,
        "required": required,
        "text": text,
    }


def compute_verdict(
    results: dict[str, dict], test_sequences: Sequence[str], train_steps: int, minutes: float, train_s: float | None = None
) -> dict:
    """Checks of the trained model against the baselines (lower is better for both metrics).

    ``train_s``: seconds the training loop ran; with it, a failed verdict of a run that trained
    fewer than :data:`STEPS_SEEN_TO_LEARN` steps suggests a ``--minutes`` for this machine."""
    checks = []
    for cap, m in results["trained"]["depth"].items():
        for base in ("untrained", "train_mean_depth"):
            other = results[base]["depth"][cap]["abs_rel"]
            checks.append(_check("depth", "abs_rel", f"Depth, cap {cap} m", base, m["abs_rel"], other, True))
    for seq in test_sequences:
        t = results["trained"]["pose"][seq]["snippet"]["ate_mean"]
        for base, required in (("zero_motion", True), ("untrained", False), ("constant_velocity", False)):
            other = results[base]["pose"][seq]["snippet"]["ate_mean"]
            checks.append(_check("pose", "ate_mean", f"Pose, sequence {seq}", base, t, other, required))
        re_t = results["trained"]["pose"][seq]["snippet"]["re_mean"]
        re_zero = results["zero_motion"]["pose"][seq]["snippet"]["re_mean"]
        checks.append(
            _check("pose", "re_mean", f"Rotation, sequence {seq}", "zero_motion", re_t, re_zero, True, ratio=MAX_RE_RATIO)
        )
        motion = results["trained"]["pose"][seq].get("motion")
        if motion is not None:
            checks.append(_turn_check(seq, motion))
    failed = [c for c in checks if c["required"] and not c["passed"]]
    learned = not failed
    if learned:
        summary = (
            f"The model learned depth and odometry: after {train_steps} training steps it beats the untrained network "
            f"and the training-set mean depth in abs_rel (caps {', '.join(results['trained']['depth'])} m), beats "
            f"zero motion in snippet ATE, has at most {MAX_RE_RATIO:g}x zero motion's snippet RE and follows the "
            "turns (yaw gain and correlation) on every test sequence."
        )
    else:
        summary = (
            f"No clear learning in this run: after {train_steps} training steps the trained model fails "
            f"{len(failed)} of the {sum(c['required'] for c in checks)} required comparisons ("
            + "; ".join(c["text"] for c in failed)
            + ")."
        )
        if minutes < 5:
            summary += (
                f" A {minutes:g}-minute demo is a quick look at the pipeline and trains too little to learn much;"
                " the default 10-minute run is the one meant to show learning."
            )
        elif train_s and 0 < train_steps < STEPS_SEEN_TO_LEARN:
            summary += _slow_machine_hint(train_steps, minutes, train_s)
    extra = [c for c in checks if not c["required"]]
    beaten_cv = [c for c in extra if c["baseline"] == "constant_velocity" and c["passed"]]
    n_cv = sum(c["baseline"] == "constant_velocity" for c in extra)
    summary += f" Against constant velocity (not required) it wins on {len(beaten_cv)} of {n_cv} test sequences"
    geometric = results.get("trained_geometric", {}).get("pose")
    if geometric:
        n_geo = sum(
            _check("pose", "ate_mean", "", "constant_velocity", geometric[seq]["snippet"]["ate_mean"],
                   results["constant_velocity"]["pose"][seq]["snippet"]["ate_mean"], False)["passed"]
            for seq in test_sequences
        )
        summary += f" ({n_geo} of {len(test_sequences)} with savo infer's default geometric pose)"
    summary += "."
    return {"learned": learned, "summary": summary, "checks": checks}


def _slow_machine_hint(train_steps: int, minutes: float, train_s: float) -> str:
    """What a run too short for the verdict tells the user: the pace, and the budget that
    would give about STEPS_TO_SUGGEST steps at it (the rest of the budget taken as it was)."""
    pace = train_steps / train_s
    other_s = max(60.0 * minutes - train_s, 0.0)
    suggest = max(math.ceil((STEPS_TO_SUGGEST / pace + other_s) / 60.0 / 5.0) * 5, math.ceil(minutes) + 5)
    return (
        f" This machine trained {pace:.2f} steps a second, so the budget held only {train_steps} steps;"
        f" the CPU preset needs about {STEPS_SEEN_TO_LEARN} or more to learn."
        f" For about {STEPS_TO_SUGGEST} steps here, rerun with --minutes {suggest}."
    )


def _turn_check(seq: str, motion: dict) -> dict:
    gain, corr = motion.get("yaw_gain"), motion.get("yaw_corr")
    lo, hi = YAW_GAIN_RANGE
    passed = gain is not None and corr is not None and lo <= gain <= hi and corr >= MIN_YAW_CORR
    shown = "undefined" if gain is None or corr is None else f"{gain:.2f} (correlation {corr:.2f})"
    text = (
        f"Turns, sequence {seq}: the trained model's yaw gain {shown} "
        f"{'is' if passed else 'is NOT'} within {lo:g}-{hi:g} with correlation >= {MIN_YAW_CORR:g}"
    )
    return {
        "kind": "pose",
        "metric": "yaw_gain",
        "where": f"Turns, sequence {seq}",
        "baseline": "ground_truth",
        "trained": None if gain is None else float(gain),
        "other": 1.0,
        "passed": bool(passed),
        "required": True,
        "text": text,
    }


# ---------------------------------------------------------------------------- tables
def _fmt(v: Any, digits: int) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    return f"{v:.{digits}f}"


def _depth_table(results: dict) -> str:
    from savo.eval.depth_metrics import DEPTH_METRIC_KEYS, DEPTH_METRIC_TITLES
    from savo.eval.tables import Table, to_markdown

    rows, groups = [], []
    caps = list(results["trained"]["depth"])
    for cap in caps:
        for method in _DEPTH_ROWS:
            m = results[method]["depth"][cap]
            rows.append([LABELS[method], _SUPERVISION[method], "S", f"{cap}m"] + [_fmt(m[k], 3) for k in DEPTH_METRIC_KEYS])
        groups.append(len(_DEPTH_ROWS))
    table = Table(
        title="Table 1 format: monocular depth on the test sequences (per-image median scaling, no Garg crop)",
        headers=["Method", "Supervision", "Dataset", "Cap"] + list(DEPTH_METRIC_TITLES),
        rows=rows,
        groups=groups,
    )
    return to_markdown(table)


def _pose_rows(results: dict, methods: Sequence[str] = _POSE_ROWS) -> list[str]:
    """Those of ``methods`` that have pose results here (an older report has no ``trained_geometric``)."""
    return [m for m in methods if "pose" in results.get(m, {})]


def _ate_table(results: dict, seqs: Sequence[str]) -> str:
    from savo.eval.tables import Table, to_markdown

    rows = []
    for method in _pose_rows(results):
        cells = [LABELS[method]]
        for s in seqs:
            m = results[method]["pose"][s]["snippet"]
            cells.append(f"{_fmt(m['ate_mean'], 4)} ± {_fmt(m['ate_std'], 4)}")
        rows.append(cells)
    table = Table(
        title="Table 2 format: snippet ATE (m, 5 frames, least-squares scale per snippet) on the test sequences",
        headers=["Method"] + [f"Seq.{s}" for s in seqs],
        rows=rows,
    )
    return to_markdown(table)


def _kitti_table(results: dict, seqs: Sequence[str]) -> str:
    from savo.eval.tables import Table, to_markdown

    rows = []
    for s in seqs:
        for method in _pose_rows(results):
            k = results[method]["pose"][s]["kitti"]
            sn = results[method]["pose"][s]["snippet"]
            rows.append(
                [LABELS[method], s, _fmt(k["t_err"], 2), _fmt(k["r_err"], 2), _fmt(k["ate"], 3),
                 _fmt(k["rpe_trans"], 4), _fmt(k["rpe_rot"], 4), _fmt(sn["re_mean"], 5)]
            )
    table = Table(
        title="KITTI odometry metrics of the full trajectories (least-squares scale) and snippet RE",
        headers=["Method", "Seq", "t_err (%)", "r_err (°/100m)", "ATE (m)", "RPE trans (m)", "RPE rot (°)", "Snippet RE (rad)"],
        rows=rows,
    )
    return to_markdown(table)


def motion_table(
    results: dict, seqs: Sequence[str], methods: Sequence[str] = ("trained", "trained_geometric", "untrained")
) -> str:
    """Snippet RE in degrees and the motion decomposition (:mod:`savo.eval.motion_diagnostics`);
    methods the results do not have are left out."""
    from savo.eval.tables import Table, to_markdown

    rows = []
    for s in seqs:
        for method in _pose_rows(results, methods):
            pose = results[method]["pose"][s]
            m, sn = pose.get("motion") or {}, pose["snippet"]
            rows.append(
                [LABELS.get(method, method), s, _fmt(sn.get("re_mean_deg"), 3), _fmt(m.get("rotation_error_deg"), 3),
                 _fmt(m.get("yaw_gain"), 2), _fmt(m.get("yaw_corr"), 2), _fmt(m.get("direction_error_deg"), 2),
                 _fmt(m.get("lateral_lean_deg"), 2), _fmt(m.get("vertical_lean_deg"), 2), _fmt(m.get("step_spread"), 3)]
            )
    table = Table(
        title="How the motion is off: rotation in degrees and the frame-to-frame decomposition against the ground truth",
        headers=["Method", "Seq", "Snippet RE (°)", "Frame rot. err. (°, median)", "Yaw gain", "Yaw corr.",
                 "Transl. direction err. (°, median)", "Lean right (°)", "Lean up (°)", "Step-size spread"],
        rows=rows,
    )
    return to_markdown(table)


def turning_table(
    results: dict, seqs: Sequence[str], methods: Sequence[str] = ("trained", "trained_geometric", "constant_velocity")
) -> str:
    """Snippet ATE over the turning and over the straight snippets (:func:`savo.eval.snippet.split_by_turning`),
    with a line on how to read it; "" for a report without the split."""
    from savo.eval.tables import Table, to_markdown

    rows, turn_deg = [], None
    for s in seqs:
        for method in _pose_rows(results, methods):
            split = results[method]["pose"][s]["snippet"].get("by_turning")
            if not split:
                continue
            turn_deg = split["turn_deg"]
            rows.append(
                [LABELS.get(method, method), s, f"{_fmt(split['turning']['ate_mean'], 4)} ({split['turning']['n']})",
                 f"{_fmt(split['straight']['ate_mean'], 4)} ({split['straight']['n']})"]
            )
    if not rows:
        return ""
    table = Table(
        title=f"Snippet ATE (m) where the ground truth turns (by more than {turn_deg:g}° over the snippet) and where it "
        "goes straight (number of snippets)",
        headers=["Method", "Seq", "Turning", "Straight"],
        rows=rows,
    )
    return to_markdown(table) + (
        "\nConstant velocity has no turn in it: on straight road it is nearly exact, in turns it is off by the turn. "
        "A model that follows the turns wins there and must keep its steps straight to win on the straights.\n"
    )


_COMPONENT_NAMES = {"code": "codes", "lstm": "LSTM", "gan": "GAN", "tc": "trajectory consistency"}


def describe_model(components: dict[str, bool] | None) -> str:
    """"The full model" when every component of the paper is on, else which are on and off.

    >>> describe_model({"code": True, "lstm": False, "gan": True, "tc": False})
    'The model with codes and GAN, without LSTM and trajectory consistency'
    >>> describe_model({"code": True, "lstm": True, "gan": True, "tc": False})
    'The model with codes, LSTM and GAN, without trajectory consistency'
    >>> describe_model({"code": False, "lstm": False, "gan": False, "tc": False})
    'The baseline model (no codes, LSTM, GAN or trajectory consistency)'
    """
    if not components or all(components.values()):
        return "The full model"
    def listed(names: list[str], last: str) -> str:
        return names[0] if len(names) == 1 else f"{', '.join(names[:-1])} {last} {names[-1]}"

    on = [_COMPONENT_NAMES[k] for k, v in components.items() if v]
    off = [_COMPONENT_NAMES[k] for k, v in components.items() if not v]
    if not on:
        return f"The baseline model (no {listed(off, 'or')})"
    return f"The model with {listed(on, 'and')}, without {listed(off, 'and')}"


def render_markdown(report: dict) -> str:
    info = report["info"]
    verdict = report["verdict"]
    seqs = info["test_sequences"]
    phases = info["phases_s"]
    lines = [
        "# savo demo: self-supervised depth and odometry on the synthetic world",
        "",
        f"{describe_model(info.get('components'))} (config `{info['config']}`, {info['image_size'][0]}x{info['image_size'][1]} images) was trained "
        f"for **{info['train_steps']} steps** on {len(info['train_sequences'])} rendered sequence(s) "
        f"({info['train_frames']} frames; validation on sequence {info['val_sequence']}) and evaluated on the "
        f"held-out sequences {' and '.join(seqs)}, which neither training nor validation saw, with the checkpoint "
        f"of step {info['checkpoint_step']} ({info['checkpoint_selected_by']}). Budget "
        f"{info['minutes']:g} min, used {info['total_s'] / 60:.1f} min on {info['device']} (seed {info['seed']}).",
        "",
        "## Verdict",
        "",
        f"**{'LEARNED' if verdict['learned'] else 'NOT LEARNED'}.** {verdict['summary']}",
        "",
    ]
    for c in verdict["checks"]:
        mark = "✔" if c["passed"] else "✘"
        lines.append(f"- {mark} {c['text']}{'' if c['required'] else ' (not required)'}")
    lines.append(
        f"\nA comparison is won when the trained model's error is at least {100 * MIN_RELATIVE_GAIN:g} % lower "
        "(lower is better for both metrics)."
    )
    lines += ["", "## Depth", "", _depth_table(report)]
    lines += [
        f"S = the synthetic world. Frames: {report['trained']['depth']['80']['n']} (every frame of both test sequences); "
        "ground truth = the renderer's exact depth (sky has none).",
        "",
        "## Pose",
        "",
        _ate_table(report, seqs),
        _kitti_table(report, seqs),
        motion_table(report, seqs),
        "Yaw gain: least-squares slope of the predicted per-frame yaw on the ground truth's (1 = turns right, "
        "0 = turns missed); yaw corr.: their correlation; translation direction: median angle between the predicted "
        "and true step directions; lean: the mean signed part of that angle, sideways and vertical (a lean that "
        "stays on one side bends a straight drive); step-size spread: std/mean of the predicted/true step-length "
        "ratio (0 = the speed profile is right up to one scale).",
        "",
        turning_table(report, seqs),
        "",
        "Test sequences: "
        + ", ".join(
            f"{s}: {info['test_frames'][s]} frames, {info['test_path_length_m'][s]:.0f} m" for s in seqs
        )
        + ". t_err / r_err need 100 m segments (`-` where a sequence is shorter).",
        "",
        "## Baselines",
        "",
        "- **Untrained network**: the same architecture with the initial weights of this run "
        f"(same seed; `{info['untrained_checkpoint']}`), evaluated exactly as the trained one.",
        f"- **Train set mean** (the paper's Table 1 first row): every pixel predicted as the mean ground-truth depth "
        f"of the training frames ({info['train_mean_depth_m']:.2f} m). After the per-image median scaling every "
        "method gets, any constant scores the same: this is the constant-depth baseline.",
        "- **Zero motion**: every relative pose is the identity, the camera stays at the origin. Its positions are "
        "all 0, so the least-squares scale is undefined (p·p = 0); any scale gives the same positions, so its "
        "errors are those of scale 0: the snippet ATE is sqrt(Σ‖g‖²)/5 and the KITTI metrics use no alignment.",
        "- **Constant velocity**: every relative pose is the mean ground-truth frame-to-frame motion of the "
        "*training* sequences (mean translation, mean axis-angle rotation), so no test-sequence statistic leaks "
        f"into it; step translation {np.round(np.asarray(info['constant_velocity_step'])[:3, 3], 3).tolist()} m.",
        "",
        "Online inference: each test sequence is processed frame by frame from its first frame with the LSTM state "
        "carried along (`savo.infer.predict_sequence`), as `savo infer` does. *Trained* is the network's own pose "
        "(`savo infer --pose network`), which the verdict judges; *Trained, geometric pose* is the same pass with "
        "`savo infer`'s default pose: rotation and direction from the essential matrix of a dense flow, each step's "
        "length from the network's depth (`savo.infer.engine.geometric_pose`); it is not part of the verdict.",
        "",
        "## Figures",
        "",
    ]
    for key, path in info["figures"].items():
        lines.append(f"![{key}]({path})")
        lines.append("")
    lines += ["## Phases (wall time)", "", "| Phase | Seconds |", "|:---|---:|"]
    for name, seconds in phases.items():
        lines.append(f"| {name} | {seconds:.1f} |")
    lines.append(f"| **total** | {info['total_s']:.1f} |")
    lines += [
        "",
        "## Files",
        "",
        f"- `{info['checkpoint']}`: the trained checkpoint (`savo infer --checkpoint ...`); `train/config.yaml`",
        "- `train/metrics.jsonl`, `train/tb/` (TensorBoard: `tensorboard --logdir " + "train/tb`)",
        "- `trajectories/<method>_<seq>.txt`: predicted trajectories (KITTI format) for `savo eval-pose`",
        "- `report.json`: every number of this report",
        "",
    ]
    return "\n".join(lines)


def assemble(results: dict[str, dict], info: dict[str, Any]) -> dict:
    report = {m: results[m] for m in results}
    train_s = (info.get("phases_s") or {}).get("train")
    report["verdict"] = compute_verdict(results, info["test_sequences"], info["train_steps"], info["minutes"], train_s)
    report["info"] = info
    return report


def jsonable(value: Any) -> Any:
    """``value`` with numpy arrays/scalars as lists/numbers, keys as strings and non-finite floats as None."""
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist())
    if isinstance(value, (np.floating, np.integer, np.bool_)):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def write_report(out: Path, report: dict) -> None:
    from savo.utils.atomic import atomic_write_json, atomic_write_text

    atomic_write_json(out / "report.json", jsonable(report))
    atomic_write_text(out / "report.md", render_markdown(report))


# ---------------------------------------------------------------------------- files and figures
def write_trajectories(out: Path, trajectories: dict[str, dict[str, np.ndarray]]) -> None:
    from savo.io.poses import write_kitti_poses

    for seq, by_method in trajectories.items():
        for method, poses in by_method.items():
            write_kitti_poses(out / "trajectories" / f"{method}_{seq}.txt", poses)


def _depth_figure(path: Path, tests, trained_pred, untrained_pred, mean_depth: float, count: int) -> None:
    from matplotlib.figure import Figure

    from savo.eval.plots import colorize_depth, save_figure
    from savo.io.kitti import read_image

    count = max(1, count)
    per_sequence = -(-count // len(tests))
    picks = []  # frames spread evenly over the test sequences, alternating between them
    for i in range(count):
        t = tests[i % len(tests)]
        k = (i // len(tests) + 1) * len(t) // (per_sequence + 1)
        picks.append((t, min(k, len(t) - 1)))
    cols = ("Image", "Ground truth", "Trained", "Untrained", "Train set mean")
    h, w = picks[0][0].depths[0].shape
    fig = Figure(figsize=(2.6 * len(cols), 2.6 * len(picks) * h / w + 0.5))
    for r, (t, k) in enumerate(picks):
        gt = t.depths[k].astype(np.float64)
        valid = gt > 0
        gt_disp = 1.0 / gt[valid] if valid.any() else np.array([1.0 / mean_depth])
        lo, hi = float(gt_disp.min()), float(np.percentile(gt_disp, 95))
        depths = [gt]
        for pred in (trained_pred, untrained_pred):
            depth = 1.0 / np.maximum(pred[t.name][0][k].astype(np.float64), 1e-9)
            if valid.any():  # the same median scaling as the evaluation, so colours compare
                depth = depth * np.median(gt[valid]) / np.median(depth[valid])
            depths.append(depth)
        depths.append(np.full_like(gt, mean_depth))
        panels = [read_image(t.images[k])] + [colorize_depth(d, vmin=lo, vmax=hi) for d in depths]
        for c, (title, img) in enumerate(zip(cols, panels)):
            ax = fig.add_subplot(len(picks), len(cols), r * len(cols) + c + 1)
            ax.imshow(img)
            ax.set_xticks([])
            ax.set_yticks([])
            if r == 0:
                ax.set_title(title, fontsize=9)
            if c == 0:
                ax.set_ylabel(f"seq {t.name} #{k}", fontsize=8)
    fig.subplots_adjust(wspace=0.03, hspace=0.05)
    save_figure(fig, path)


def _training_curve(path: Path, metrics_path: Path) -> bool:
    from matplotlib.figure import Figure

    from savo.eval.plots import save_figure
    from savo.train.logging import read_metrics

    records = read_metrics(metrics_path)
    train = [(r["step"], r["total"]) for r in records if r.get("total") is not None and r.get("step", 0) > 0]
    val = [(r["step"], r["val"]["abs_rel"]) for r in records if isinstance(r.get("val"), dict) and r["val"].get("abs_rel") is not None]
    fig = Figure(figsize=(9.0, 3.5))
    ax = fig.add_subplot(1, 2, 1)
    if train:
        s, v = np.array(train, dtype=np.float64).T
        ax.plot(s, v, lw=0.6, alpha=0.5, label="per step")
        k = max(1, len(v) // 30)
        if len(v) >= k:
            smooth = np.convolve(v, np.ones(k) / k, mode="valid")
            ax.plot(s[k - 1 :], smooth, lw=1.5, label=f"mean of {k}")
        ax.legend(fontsize=8)
    ax.set_xlabel("step")
    ax.set_ylabel("training loss (total)")
    ax.grid(True, alpha=0.3)
    ax = fig.add_subplot(1, 2, 2)
    if val:
        s, v = np.array(val, dtype=np.float64).T
        ax.plot(s, v, "o-")
    ax.set_xlabel("step")
    ax.set_ylabel("validation abs_rel (cap 80 m)")
    ax.grid(True, alpha=0.3)
    fig.subplots_adjust(wspace=0.35)
    save_figure(fig, path)
    return bool(train)


def write_figures(out: Path, tests, trained_pred, untrained_pred, positions, mean_depth: float, depth_examples: int) -> dict[str, str]:
    """Trajectory top views per test sequence, depth examples, the training curve; returns
    ``{figure: path relative to out}``."""
    from savo.eval.plots import plot_trajectory

    figures: dict[str, str] = {}
    order = ("trained", "untrained", "constant_velocity", "zero_motion")
    for t in tests:
        pos = positions[t.name]
        name = f"trajectory_{t.name}.png"
        plot_trajectory(
            pos["ground_truth"],
            [pos[m] for m in order],
            out / name,
            labels=[LABELS[m] for m in order],
            title=f"Test sequence {t.name} (top view, least-squares scale)",
        )
        figures[f"trajectory {t.name}"] = name
    _depth_figure(out / "depth_examples.png", tests, trained_pred, untrained_pred, mean_depth, depth_examples)
    figures["depth examples"] = "depth_examples.png"
    _training_curve(out / "training_curve.png", out / "train" / "metrics.jsonl")
    figures["training curve"] = "training_curve.png"
    return figures
