"""``savo ablate`` on a tiny world: each preset trains with its own switches on the same
world, the tables hold every row, and a rerun reuses finished runs."""

from __future__ import annotations

import json

import pytest
import yaml

from savo.demo.ablate import (
    ABLATION_PRESETS,
    COMPONENT_PAIRS,
    AblateOptions,
    component_pairs,
    preset_switches,
    render_ablation,
    run_ablation,
)
from savo.demo.pipeline import DemoWorld
from savo.errors import ArgumentError
from test_demo_pipeline import TINY  # the same tiny networks as the demo test


def test_every_preset_has_the_papers_switches():
    assert preset_switches("baseline") == {"use_code": False, "use_lstm": False, "use_gan": False, "use_tc": False}
    assert preset_switches("code_gan") == {"use_code": True, "use_lstm": False, "use_gan": True, "use_tc": False}
    assert preset_switches("full") == {"use_code": True, "use_lstm": True, "use_gan": True, "use_tc": True}
    assert len({tuple(preset_switches(n).values()) for n in ABLATION_PRESETS}) == 6


@pytest.fixture(scope="module")
def ablation(tmp_path_factory):
    import torch

    out = tmp_path_factory.mktemp("ablate") / "out"
    opts = AblateOptions(
        out=out, minutes=5, presets=["baseline", "full"], seeds=1, config="cpu", overrides=TINY,
        device="cpu", progress=False, world=DemoWorld(sequences=4, frames=40), max_steps=2,
    )
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        results = run_ablation(opts)
    finally:
        torch.set_num_threads(threads)
    return out, opts, results


def test_runs_use_their_switches_and_one_world(ablation):
    out, _, results = ablation
    for name in ("baseline", "full"):
        cfg = yaml.safe_load((out / "runs" / name / "seed_0" / "train" / "config.yaml").read_text())
        assert {k: cfg["model"][k] for k in preset_switches(name)} == preset_switches(name)
        assert cfg["data"]["cache_dir"] == str((out / "data").resolve())
    assert len(list((out / "data").glob("synth-*"))) == 1  # rendered once, shared
    # Each run's report says which model it trained.
    assert "The baseline model (no codes, LSTM, GAN or trajectory consistency)" in (
        out / "runs" / "baseline" / "seed_0" / "report.md"
    ).read_text()
    assert "The full model" in (out / "runs" / "full" / "seed_0" / "report.md").read_text()


def test_json_and_markdown_hold_every_row(ablation):
    out, _, _ = ablation
    data = json.loads((out / "ablation.json").read_text())
    assert list(data["presets"]) == ["baseline", "full"]
    seqs = data["info"]["test_sequences"]
    assert len(seqs) == 2
    for row in data["presets"].values():
        (run,) = row["runs"]
        assert run["steps"] == 2
        assert run["abs_rel_80"] > 0
        assert set(run["ate"]) == set(seqs) and set(run["re"]) == set(seqs)
        assert row["mean"]["abs_rel_80"] == pytest.approx(run["abs_rel_80"])
    assert data["info"]["max_steps"] == 2
    md = (out / "ablation.md").read_text()
    assert "the same cap of 2 training steps" in md  # a reader sees that the rows trained equal steps
    assert "Baseline+code+GAN+LSTM+TC" in md and "| Baseline |" in md
    assert "Table 3 format" in md and "Table 4 format" in md
    assert md == render_ablation(data)


def test_each_component_pair_differs_by_that_component_alone():
    # COMPONENT_PAIRS is written out as data; the presets' YAML switches must agree with it.
    switch_of = {"code": "use_code", "LSTM": "use_lstm", "GAN": "use_gan", "TC": "use_tc"}
    for component, with_name, without_name in COMPONENT_PAIRS:
        with_it, without_it = preset_switches(with_name), preset_switches(without_name)
        differing = {k for k in with_it if with_it[k] != without_it[k]}
        assert differing == {switch_of[component.split()[0]]}, component
        assert with_it[switch_of[component.split()[0]]] is True


def _fake_results(rows: dict[str, list[tuple[int, float, float, int]]]) -> dict:
    """Ablation results of (seed, abs_rel, ATE of sequence 05 (06's is twice it), steps) runs."""
    from savo.demo.ablate import ABLATION_LABELS, _mean_std

    presets = {}
    for name, runs in rows.items():
        summaries = [
            {"seed": seed, "steps": steps, "abs_rel_80": abs_rel,
             "depth_80": {k: 0.0 for k in ("sq_rel", "rmse", "rmse_log", "a1", "a2", "a3")},
             "ate": {"05": ate, "06": ate * 2}, "re": {"05": 0.01, "06": 0.02}, "yaw_gain": {"05": 1.0, "06": 1.0}}
            for seed, abs_rel, ate, steps in runs
        ]
        mean, std = _mean_std(summaries)
        presets[name] = {"label": ABLATION_LABELS[name], "runs": summaries, "mean": mean, "std": std}
    info = {"test_sequences": ["05", "06"], "seeds": 2, "minutes": 1.0, "config": "cpu", "overrides": []}
    return {"presets": presets, "info": info}


def test_component_pairs_compare_seed_against_seed():
    # code is better than baseline on seed 0 only; seed 2 of code has no baseline partner.
    results = _fake_results({
        "baseline": [(0, 0.30, 0.10, 100), (1, 0.20, 0.05, 100)],
        "code": [(1, 0.25, 0.07, 80), (0, 0.26, 0.08, 90), (2, 0.01, 0.01, 90)],
    })
    (pair,) = component_pairs(results)  # only the pair whose two rows ran
    assert (pair["component"], pair["with"], pair["without"]) == ("code", "code", "baseline")
    assert pair["seeds"] == [1, 0]
    assert pair["abs_rel_80"] == pytest.approx(((0.25 - 0.20) + (0.26 - 0.30)) / 2)
    assert pair["ate"]["05"] == pytest.approx(((0.07 - 0.05) + (0.08 - 0.10)) / 2)
    assert pair["ate"]["06"] == pytest.approx(2 * pair["ate"]["05"])
    assert pair["re"]["06"] == pytest.approx(0.0)
    assert pair["better"] == {"abs_rel_80": 1, "ate": {"05": 1, "06": 1}}
    assert pair["steps_ratio"] == pytest.approx((0.8 + 0.9) / 2)


def test_markdown_has_the_pairs_table_only_when_a_pair_ran(ablation):
    _, _, results = ablation  # baseline and full differ by every component: no pair
    assert results["pairs"] == []
    assert "same seed against same seed" not in render_ablation(results)
    md = render_ablation(_fake_results({"baseline": [(0, 0.3, 0.1, 100)], "code": [(0, 0.2, 0.1, 120)]}))
    assert "same seed against same seed" in md
    assert "| code (Baseline+code − Baseline) | -0.100 |" in md
    assert "| 1/1; 0/1, 0/1 | x1.20 |" in md  # an equal ATE is not better


def test_the_shared_world_is_rendered_before_the_first_run(tmp_path, monkeypatch):
    # Were the first run to render it, that row would train for less of its budget.
    import savo.demo.pipeline as pipeline

    out = tmp_path / "out"
    world_at_start = []

    class Stop(Exception):
        pass

    def first_run(demo_opts):
        world_at_start.append(sorted(p.name for p in (out / "data").glob("synth-*/sequences/*")))
        raise Stop

    monkeypatch.setattr(pipeline, "run_demo", first_run)
    opts = AblateOptions(
        out=out, minutes=5, presets=["baseline"], seeds=1, config="cpu", overrides=TINY,
        device="cpu", progress=False, world=DemoWorld(sequences=4, frames=12), max_steps=2,
    )
    with pytest.raises(Stop):
        run_ablation(opts)
    assert world_at_start == [["00", "01", "02", "03"]]


def test_rerun_reuses_finished_runs(ablation):
    out, opts, _ = ablation
    report = out / "runs" / "full" / "seed_0" / "report.json"
    before = report.stat().st_mtime_ns
    run_ablation(opts)
    assert report.stat().st_mtime_ns == before


@pytest.mark.parametrize(
    "change, message",
    [({"presets": ["nope"]}, "unknown preset"), ({"seeds": 0}, "--seeds"), ({"minutes": -1.0}, "--minutes"),
     ({"max_steps": 0}, "--max-steps")],
)
def test_bad_arguments_are_named(tmp_path, change, message):
    opts = AblateOptions(out=tmp_path / "o", **change)
    with pytest.raises(ArgumentError, match=message):
        run_ablation(opts)
