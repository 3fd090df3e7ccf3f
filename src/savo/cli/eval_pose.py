"""``savo eval-pose``: evaluate a trajectory against the ground truth.

Protocols: ``kitti`` (KITTI odometry devkit t_err / r_err, ATE, RPE, as kitti-odom-eval)
and ``snippet`` (SfMLearner's 5-frame ATE of the paper's Table 2). Trajectories are KITTI
(12 numbers a line), indexed KITTI (frame index + 12: only those frames are evaluated)
or TUM files.

Both protocols also print the rotation error in degrees and how the motion is off
(:mod:`savo.eval.motion_diagnostics`: yaw gain and correlation against the ground truth,
translation-direction error and its signed lean sideways and up, step-size spread), computed over the frames both
trajectories have; ``--json`` stores them under ``"motion"``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

# The alignment modes of savo.geometry.alignment.ALIGNMENT_MODES (listed here so that
# building the parser does not import torch).
ALIGN_CHOICES = ("none", "scale", "scale_7dof", "6dof", "7dof")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--gt", required=True, type=Path, metavar="FILE", help="ground-truth trajectory")
    parser.add_argument("--pred", required=True, type=Path, metavar="FILE", help="predicted trajectory")
    parser.add_argument("--protocol", default="kitti", choices=["kitti", "snippet"],
                        help="kitti: devkit segment errors + ATE + RPE; snippet: 5-frame ATE (default: kitti)")
    parser.add_argument("--align", choices=ALIGN_CHOICES, default=None,
                        help="kitti protocol alignment (default: scale); the snippet protocol fits its own scale")
    parser.add_argument("--snippet-length", type=int, default=5, metavar="L", help="frames per snippet (default 5)")
    parser.add_argument("--json", type=Path, metavar="OUT", help="write the metrics as JSON")
    parser.add_argument("--plot", type=Path, metavar="DIR", help="write figures (trajectory, errors) into DIR")
    parser.add_argument("--refined", type=Path, metavar="FILE",
                        help="a refined trajectory drawn beside --pred in the --plot top view, its t_err / r_err "
                             "printed (default: savo infer's trajectory_refined_kitti.txt beside a --pred "
                             "trajectory_kitti.txt, where it exists)")


def _fmt(v, digits: int = 4) -> str:
    return "-" if v is None else f"{v:.{digits}f}"


def run(args: argparse.Namespace) -> int:
    from savo.eval.pose_metrics import evaluate_pose
    from savo.eval.tables import Table, to_text
    from savo.io.poses import read_trajectory
    from savo.utils.atomic import atomic_write_json

    gt = read_trajectory(args.gt)
    pred = read_trajectory(args.pred)
    result = evaluate_pose(gt, pred, protocol=args.protocol, align=args.align,
                           snippet_length=args.snippet_length, pred_name=str(args.pred), details=True)
    details = result.pop("details")
    result["motion"] = _motion(gt, pred, str(args.pred))

    if args.protocol == "snippet":
        table = Table(
            title=f"Snippet ATE ({args.snippet_length} frames, {result['n']} snippets) of {args.pred}",
            headers=["ATE (m)", "RE (rad)", "RE (deg)", "snippets"],
            rows=[[f"{_fmt(result['ate_mean'])} ± {_fmt(result['ate_std'])}",
                   f"{_fmt(result['re_mean'])} ± {_fmt(result['re_std'])}",
                   f"{_fmt(result['re_mean_deg'], 3)} ± {_fmt(result['re_std_deg'], 3)}", str(result["n"])]],
        )
    else:
        table = Table(
            title=f"KITTI odometry metrics of {args.pred} (alignment: {args.align or 'scale'})",
            headers=["t_err (%)", "r_err (deg/100m)", "ATE (m)", "RPE trans (m)", "RPE rot (deg)"],
            rows=[[_fmt(result["t_err"], 3), _fmt(result["r_err"], 3), _fmt(result["ate"], 3),
                   _fmt(result["rpe_trans"], 4), _fmt(result["rpe_rot"], 4)]],
        )
    print(to_text(table), end="")
    m = result["motion"]
    print(to_text(Table(
        title=f"Frame-to-frame motion against the ground truth ({m['frames']} steps, {m['moving_frames']} moving)",
        headers=["rot. err. (deg, median)", "yaw gain", "yaw corr.", "direction err. (deg, median)",
                 "lean right (deg)", "lean up (deg)", "step-size spread"],
        rows=[[_fmt(m["rotation_error_deg"], 3), _fmt(m["yaw_gain"], 3), _fmt(m["yaw_corr"], 3),
               _fmt(m["direction_error_deg"], 2), _fmt(m["lateral_lean_deg"], 2), _fmt(m["vertical_lean_deg"], 2),
               _fmt(m["step_spread"], 3)]],
    )), end="")
    if args.protocol == "kitti" and result["t_err"] is None:
        print("note: the ground truth is shorter than 100 m, so there is no devkit segment (t_err, r_err)")

    if args.json:
        atomic_write_json(args.json, result)
        print(f"wrote {args.json}")
    refined = _refined(args, gt)
    if args.plot:
        _plots(args, gt, pred, details, refined)
    return 0


def _refined(args: argparse.Namespace, gt) -> dict | None:
    """The refined trajectory's devkit errors and positions (aligned as --pred's top view:
    the kitti protocol's alignment), printed; None without one."""
    from savo.eval.kitti_odometry_metrics import kitti_odometry_errors
    from savo.io.poses import read_trajectory

    path = args.refined
    if path is None and args.pred.name == "trajectory_kitti.txt":
        sibling = args.pred.with_name("trajectory_refined_kitti.txt")
        path = sibling if sibling.is_file() and sibling.stat().st_size else None
    if path is None:
        return None
    ref = read_trajectory(path)
    align = "scale" if args.protocol == "snippet" or args.align is None else args.align
    out = kitti_odometry_errors(gt.poses, gt.indices, ref.poses, ref.indices, align=align, details=True)
    print(f"refined {path}: t_err {_fmt(out['t_err'], 3)} %, r_err {_fmt(out['r_err'], 3)} deg/100m "
          f"(alignment: {align})")
    return {"name": path.stem, "positions": out["details"]["pred_positions"]}


def _motion(gt, pred, pred_name: str) -> dict:
    """Motion decomposition over the predicted frames that have ground truth."""
    from savo.eval.motion_diagnostics import motion_diagnostics
    from savo.eval.pose_metrics import match_trajectories

    matched = match_trajectories(gt.poses, gt.indices, pred.poses, pred.indices, pred_name)
    return motion_diagnostics(matched.gt, matched.pred)


def _plots(args: argparse.Namespace, gt, pred, details: dict, refined: dict | None = None) -> None:
    from savo.eval import plots

    out: Path = args.plot
    if args.protocol == "snippet":
        from savo.eval.kitti_odometry_metrics import kitti_odometry_errors

        plots.plot_snippet_errors(details["first_frame"], details["ate"], out / "snippet_ate.png")
        # The full trajectories for the top view, scale-aligned as the kitti protocol does.
        details = kitti_odometry_errors(gt.poses, gt.indices, pred.poses, pred.indices,
                                        align="scale", details=True)["details"]
    else:
        if len(details["segments"]):
            plots.plot_errors_vs_length(details["segments"], out / "t_err_vs_length.png", out / "r_err_vs_length.png")
    preds, labels = [details["pred_positions"]], [args.pred.stem]
    if refined is not None:
        preds.append(refined["positions"])
        labels.append(refined["name"])
    plots.plot_trajectory(details["gt_positions"], preds, out / "trajectory.png",
                          labels=labels, title=f"{args.pred.name} against {args.gt.name}")
    print(f"wrote figures to {out}")
