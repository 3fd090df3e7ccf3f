"""``savo ablate``: the ablations of the paper's Tables 3-4, trained and measured alike.

Each preset of ``configs/ablation/`` (``baseline``, ``code``, ``code_gan``, ``code_lstm``,
``code_gan_lstm``, ``full``) contributes its component switches (``model.use_code``,
``use_lstm``, ``use_gan``, ``use_tc``); they are applied on top of one base config (the
demo's ``cpu`` preset by default), so the rows differ only in the components the paper
ablates. Every row and seed is one :func:`savo.demo.pipeline.run_demo` with the same
wall-clock budget (``--minutes``), the same rendered world (world seed 0, rendered once
into ``OUT/data``), the same split and the same evaluation as ``savo demo``; seed ``k``
seeds the training of every row alike.

Outputs: ``OUT/runs/<preset>/seed_<k>/`` (a full demo folder each: report, checkpoints,
figures), ``OUT/ablation.json`` and ``OUT/ablation.md``. A run whose ``report.json``
exists is not run again, so an interrupted ablation resumes where it stopped.

``ablation.json``::

    {"presets": {NAME: {"label": str, "switches": {...}, "runs": [RUN, ...],
                        "mean": {...}, "std": {...}}},
     "info": {"minutes", "max_steps", "seeds", "config", "overrides", "test_sequences"}}

with ``RUN = {"seed", "steps", "abs_rel_80", "depth_80": {...}, "ate": {SEQ: m},
"re": {SEQ: rad}, "yaw_gain": {SEQ: g}}`` and ``mean``/``std`` over the seeds of the
same scalar keys, and ``"pairs"``: each component read from the two rows that differ by it
alone, seed against seed (:func:`component_pairs`), also a table of ``ablation.md``.
"""

from __future__ import annotations

import json
import logging
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from savo.demo.report import jsonable
from savo.errors import ArgumentError, SavoError

__all__ = [
    "ABLATION_PRESETS", "ABLATION_LABELS", "COMPONENT_PAIRS", "SWITCHES", "AblateOptions",
    "component_pairs", "preset_switches", "run_ablation", "render_ablation",
]

log = logging.getLogger(__name__)

#: The rows of Tables 3-4, in the paper's order.
ABLATION_PRESETS = ("baseline", "code", "code_gan", "code_lstm", "code_gan_lstm", "full")
ABLATION_LABELS = {
    "baseline": "Baseline",
    "code": "Baseline+code",
    "code_gan": "Baseline+code+GAN",
    "code_lstm": "Baseline+code+LSTM",
    "code_gan_lstm": "Baseline+code+GAN+LSTM",
    "full": "Baseline+code+GAN+LSTM+TC",
}
#: The component switches an ablation preset sets.
SWITCHES = ("use_code", "use_lstm", "use_gan", "use_tc")
#: Each component read from two rows that differ by it alone: (component, row with it, row without).
#: Seed spread is often as large as a row difference, so the rows are compared seed by seed.
COMPONENT_PAIRS = (
    ("code", "code", "baseline"),
    ("LSTM", "code_lstm", "code"),
    ("LSTM beside the GAN", "code_gan_lstm", "code_gan"),
    ("GAN", "code_gan", "code"),
    ("GAN beside the LSTM", "code_gan_lstm", "code_lstm"),
    ("TC", "full", "code_gan_lstm"),
)


@dataclass
class AblateOptions:
    out: str | Path
    minutes: float = 5.0
    presets: list[str] = field(default_factory=lambda: list(ABLATION_PRESETS))
    seeds: int = 1
    config: str | Path = "cpu"
    overrides: list[str] = field(default_factory=list)
    device: str = "auto"
    progress: bool = True
    # a savo.demo.pipeline.DemoWorld; None: the full demo world (7 sequences of 200 frames)
    # whatever the budget: below 5 minutes the demo's quick-look world has one training sequence.
    world: Any = None
    max_steps: int | None = None  # cap of each run's training steps (None: the config's)


def preset_switches(name: str) -> dict[str, bool]:
    """The component switches of ``configs/ablation/<name>.yaml``."""
    from savo.config import load_config

    cfg = load_config(f"ablation/{name}")
    return {k: bool(getattr(cfg.model, k)) for k in SWITCHES}


def _check(opts: AblateOptions) -> None:
    if not (math.isfinite(opts.minutes) and opts.minutes > 0):
        raise ArgumentError(f"--minutes must be a positive number, got {opts.minutes}")
    if opts.seeds < 1:
        raise ArgumentError(f"--seeds must be at least 1, got {opts.seeds}")
    if opts.max_steps is not None and opts.max_steps < 1:
        raise ArgumentError(f"--max-steps must be at least 1, got {opts.max_steps}")
    unknown = [p for p in opts.presets if p not in ABLATION_PRESETS]
    if unknown or not opts.presets:
        raise ArgumentError(
            f"--presets: unknown preset(s) {', '.join(unknown) or '(none given)'}; choose from {', '.join(ABLATION_PRESETS)}"
        )
    out = Path(opts.out)
    if out.exists() and not out.is_dir():
        raise ArgumentError(f"--out {out}: exists and is not a folder")


def _run_summary(report: dict, seed: int) -> dict[str, Any]:
    info = report["info"]
    seqs = info["test_sequences"]
    pose = report["trained"]["pose"]
    return {
        "seed": seed,
        "steps": int(info["train_steps"]),
        "abs_rel_80": float(report["trained"]["depth"]["80"]["abs_rel"]),
        "depth_80": report["trained"]["depth"]["80"],
        "ate": {s: float(pose[s]["snippet"]["ate_mean"]) for s in seqs},
        "re": {s: float(pose[s]["snippet"]["re_mean"]) for s in seqs},
        "yaw_gain": {s: (pose[s].get("motion") or {}).get("yaw_gain") for s in seqs},
        "learned": bool(report["verdict"]["learned"]),
    }


def _flat(run: dict) -> dict[str, float]:
    """Scalar figures of a run summary, keyed ``abs_rel_80``, ``ate/05``, ..."""
    flat = {"steps": float(run["steps"]), "abs_rel_80": run["abs_rel_80"]}
    for k in ("sq_rel", "rmse", "rmse_log", "a1", "a2", "a3"):
        flat[f"depth_80/{k}"] = float(run["depth_80"][k])
    for key in ("ate", "re", "yaw_gain"):
        for s, v in run[key].items():
            flat[f"{key}/{s}"] = float("nan") if v is None else float(v)
    return flat


def _mean_std(runs: list[dict]) -> tuple[dict[str, float], dict[str, float]]:
    flats = [_flat(r) for r in runs]
    keys = flats[0].keys()
    mean = {k: float(np.mean([f[k] for f in flats])) for k in keys}
    std = {k: float(np.std([f[k] for f in flats])) for k in keys}
    return mean, std


def component_pairs(results: dict) -> list[dict[str, Any]]:
    """Same-seed comparisons of :data:`COMPONENT_PAIRS` whose two rows are both in ``results``.

    Per pair: ``component``, ``with``, ``without``, ``seeds`` (those both rows ran), the mean
    over those seeds of the difference with − without of ``abs_rel_80``, ``ate`` and ``re``
    (per sequence; negative is better), ``better`` (on how many seeds the row with the
    component has the lower abs_rel_80 and ATE per sequence) and ``steps_ratio`` (mean
    with / without)."""
    presets = results["presets"]
    seqs = results["info"].get("test_sequences", [])
    pairs = []
    for component, with_name, without_name in COMPONENT_PAIRS:
        if with_name not in presets or without_name not in presets:
            continue
        by_seed = {r["seed"]: r for r in presets[without_name]["runs"]}
        matched = [(r, by_seed[r["seed"]]) for r in presets[with_name]["runs"] if r["seed"] in by_seed]
        if not matched:
            continue

        def mean_diff(get: Any) -> float:
            return float(np.mean([get(a) - get(b) for a, b in matched]))

        def wins(get: Any) -> int:
            return int(sum(get(a) < get(b) for a, b in matched))

        pairs.append({
            "component": component,
            "with": with_name,
            "without": without_name,
            "seeds": [a["seed"] for a, _ in matched],
            "abs_rel_80": mean_diff(lambda r: r["abs_rel_80"]),
            "ate": {q: mean_diff(lambda r, q=q: r["ate"][q]) for q in seqs},
            "re": {q: mean_diff(lambda r, q=q: r["re"][q]) for q in seqs},
            "better": {
                "abs_rel_80": wins(lambda r: r["abs_rel_80"]),
                "ate": {q: wins(lambda r, q=q: r["ate"][q]) for q in seqs},
            },
            "steps_ratio": float(np.mean([a["steps"] / max(b["steps"], 1) for a, b in matched])),
        })
    return pairs


def run_ablation(opts: AblateOptions) -> dict:
    """Train and evaluate every (preset, seed); write ``ablation.json`` / ``ablation.md``."""
    from savo.demo.pipeline import DemoOptions, DemoWorld, ensure_demo_world, run_demo
    from savo.utils.atomic import atomic_write_json, atomic_write_text

    _check(opts)
    out = Path(opts.out)
    out.mkdir(parents=True, exist_ok=True)
    switches = {name: preset_switches(name) for name in opts.presets}
    results: dict[str, Any] = {"presets": {}, "info": {}}
    test_sequences: list[str] = []

    def demo_options(name: str, seed: int) -> DemoOptions:
        return DemoOptions(
            out=out / "runs" / name / f"seed_{seed}",
            minutes=opts.minutes,
            seed=seed,
            world_seed=0,
            data_dir=out / "data",
            device=opts.device,
            config=opts.config,
            overrides=[f"model.{k}={str(v).lower()}" for k, v in switches[name].items()] + list(opts.overrides),
            progress=opts.progress,
            world=opts.world or DemoWorld(),
            max_steps=opts.max_steps,
        )

    # Render the shared world before the first run, or that run's budget would pay for it.
    ensure_demo_world(demo_options(opts.presets[0], 0))
    for name in opts.presets:
        runs = []
        for seed in range(opts.seeds):
            run_dir = out / "runs" / name / f"seed_{seed}"
            report_path = run_dir / "report.json"
            if report_path.is_file():
                log.info("ablate: %s seed %d already done (%s)", name, seed, report_path)
            else:
                log.info("ablate: training %s, seed %d, for %g min", name, seed, opts.minutes)
                run_demo(demo_options(name, seed))
            try:
                report = json.loads(report_path.read_text())
            except (OSError, ValueError) as e:
                raise SavoError(f"{report_path}: cannot read the run's report ({e}); delete the folder to rerun it") from None
            test_sequences = report["info"]["test_sequences"]
            runs.append(_run_summary(report, seed))
        mean, std = _mean_std(runs)
        results["presets"][name] = {
            "label": ABLATION_LABELS[name],
            "switches": switches[name],
            "runs": runs,
            "mean": mean,
            "std": std,
        }
        # Written after every preset, so a long ablation shows its progress.
        results["info"] = {
            "minutes": float(opts.minutes),
            "max_steps": None if opts.max_steps is None else int(opts.max_steps),
            "seeds": int(opts.seeds),
            "config": str(opts.config),
            "overrides": list(opts.overrides),
            "test_sequences": test_sequences,
        }
        results["pairs"] = component_pairs(results)
        atomic_write_json(out / "ablation.json", jsonable(results))
        atomic_write_text(out / "ablation.md", render_ablation(results))
    return results


def _pm(mean: float | None, std: float | None, digits: int, seeds: int) -> str:
    if mean is None or not math.isfinite(mean):
        return "-"
    return f"{mean:.{digits}f}" + (f" ± {std:.{digits}f}" if seeds > 1 and std is not None else "")


def render_ablation(results: dict) -> str:
    """``ablation.md``: Table 3 (depth) and Table 4 (snippet ATE) formats, plus RE and steps."""
    from savo.eval.tables import Table, to_markdown

    info = results["info"]
    seqs = info.get("test_sequences", [])
    seeds = int(info.get("seeds", 1))
    presets = results["presets"]
    depth_rows, pose_rows = [], []
    for name, r in presets.items():
        m, s = r["mean"], r["std"]
        depth_rows.append(
            [r["label"], "S", "80m", _pm(m["abs_rel_80"], s["abs_rel_80"], 3, seeds)]
            + [_pm(m[f"depth_80/{k}"], s[f"depth_80/{k}"], 3, seeds) for k in ("sq_rel", "rmse", "rmse_log", "a1", "a2", "a3")]
        )
        pose_rows.append(
            [r["label"]]
            + [_pm(m[f"ate/{q}"], s[f"ate/{q}"], 4, seeds) for q in seqs]
            + [_pm(math.degrees(m[f"re/{q}"]), math.degrees(s[f"re/{q}"]), 3, seeds) for q in seqs]
            + [_pm(m.get(f"yaw_gain/{q}"), s.get(f"yaw_gain/{q}"), 2, seeds) for q in seqs]
            + [f"{m['steps']:.0f}"]
        )
    depth = Table(
        title="Table 3 format: depth of each ablation on the test sequences (cap 80 m, per-image median scaling)",
        headers=["Method", "Dataset", "Cap", "Abs Rel", "Sq Rel", "RMSE", "RMSE log", "δ<1.25", "δ<1.25²", "δ<1.25³"],
        rows=depth_rows,
    )
    pose = Table(
        title="Table 4 format: snippet ATE (m, 5 frames) of each ablation, with snippet RE (°) and yaw gain",
        headers=["Method"] + [f"Seq.{q}" for q in seqs] + [f"RE Seq.{q} (°)" for q in seqs]
        + [f"Yaw gain Seq.{q}" for q in seqs] + ["Steps"],
        rows=pose_rows,
    )
    pair_rows = []
    for p in component_pairs(results):
        n = len(p["seeds"])
        label = f"{p['component']} ({ABLATION_LABELS[p['with']]} − {ABLATION_LABELS[p['without']]})"
        pair_rows.append(
            [label, f"{p['abs_rel_80']:+.3f}"]
            + [f"{p['ate'][q]:+.4f}" for q in seqs]
            + [f"{math.degrees(p['re'][q]):+.3f}" for q in seqs]
            + [f"{p['better']['abs_rel_80']}/{n}; " + ", ".join(f"{p['better']['ate'][q]}/{n}" for q in seqs)]
            + [f"x{p['steps_ratio']:.2f}"]
        )
    pairs = Table(
        title="Each component, same seed against same seed: mean difference (with − without; negative is better)",
        headers=["Component (pair)", "Abs Rel"] + [f"ATE Seq.{q}" for q in seqs] + [f"RE Seq.{q} (°)" for q in seqs]
        + ["Seeds better (Abs Rel; ATE " + ", ".join(seqs) + ")", "Steps"],
        rows=pair_rows,
    )
    seed_text = f"mean ± std over {seeds} training seeds" if seeds > 1 else "one training seed"
    cap_text = f" and the same cap of {info['max_steps']} training steps" if info.get("max_steps") else ""
    lines = [
        "# savo ablate: the paper's Tables 3-4 on the synthetic world",
        "",
        f"Every row trained with the same budget of {info.get('minutes', 0):g} min (whole run: training and evaluation)"
        f"{cap_text} "
        f"from config `{info.get('config')}`{' with ' + ' '.join(info['overrides']) if info.get('overrides') else ''}, "
        f"on the same rendered world and split, and evaluated as `savo demo` does ({seed_text}). "
        "S = the synthetic world.",
        "",
        to_markdown(depth),
        to_markdown(pose),
    ]
    if pair_rows:
        lines.append(to_markdown(pairs))
    return "\n".join(lines) + "\n"
