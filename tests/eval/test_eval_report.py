"""`savo report`: known result JSONs render the right numbers in the right columns."""

from __future__ import annotations

import json

import pytest

from savo.cli.main import main
from savo.errors import DataError
from savo.eval.report import MethodResult, build_tables, load_results, render_report

OURS = {
    "name": "Ours",
    "dataset": "K",
    "depth": {
        "50": {"abs_rel": 0.146, "sq_rel": 0.927, "rmse": 4.107, "rmse_log": 0.216, "a1": 0.819, "a2": 0.943, "a3": 0.981},
        "80": {"abs_rel": 0.150, "sq_rel": 1.127, "rmse": 5.564, "rmse_log": 0.229, "a1": 0.823, "a2": 0.936, "a3": 0.974},
    },
    "pose": {"09": {"ate_mean": 0.0030, "ate_std": 0.0014}, "10": {"ate_mean": 0.0029, "ate_std": 0.0012}},
}
GEONET = {
    "name": "GeoNet",
    "depth": {"80": {"abs_rel": 0.155, "sq_rel": 1.296, "rmse": 5.857, "rmse_log": 0.233, "a1": 0.793, "a2": 0.931, "a3": 0.973}},
    "pose": {"09": {"ate_mean": 0.012, "ate_std": 0.007}},
}
BASELINE = {
    "name": "Baseline",
    "ablation": True,
    # a flat `savo eval-depth --json` result is accepted as the depth entry
    "depth": {"abs_rel": 0.218, "sq_rel": 1.462, "rmse": 5.837, "rmse_log": 0.275, "a1": 0.723, "a2": 0.908, "a3": 0.967, "n": 697, "cap": 50.0},
    "pose": {"9": {"ate_mean": 0.0072, "ate_std": 0.0025}, "10": {"ate_mean": 0.0070, "ate_std": 0.0023}},
}


def _md_rows(text: str, title_start: str) -> list[dict[str, str]]:
    """Rows of the Markdown table whose title starts with ``title_start``, as header -> cell."""
    lines = text.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith(f"**{title_start}"))
    table = []
    for line in lines[start + 2 :]:
        if not line.startswith("|"):
            break
        table.append([c.strip() for c in line.strip("|").split(" | ")])
    header, rows = table[0], table[2:]
    return [dict(zip(header, r)) for r in rows]


@pytest.fixture
def results_file(tmp_path):
    path = tmp_path / "results.json"
    path.write_text(json.dumps([OURS, GEONET]))
    abl = tmp_path / "baseline.json"
    abl.write_text(json.dumps(BASELINE))
    return path, abl


def test_markdown_tables_put_numbers_in_the_paper_columns(results_file):
    text = render_report(load_results(results_file), "markdown")
    t1 = _md_rows(text, "Table 1")
    assert [(r["Method"], r["Cap"]) for r in t1] == [("Ours", "80m"), ("GeoNet", "80m"), ("Ours", "50m")]
    ours80 = t1[0]
    assert (ours80["Supervision"], ours80["Dataset"]) == ("-", "K")
    assert [ours80[k] for k in ("Abs Rel", "Sq Rel", "RMSE", "RMSE log", "δ<1.25", "δ<1.25²", "δ<1.25³")] == [
        "0.150", "1.127", "5.564", "0.229", "0.823", "0.936", "0.974",
    ]
    assert t1[2]["RMSE"] == "4.107" and t1[2]["δ<1.25³"] == "0.981"
    t2 = _md_rows(text, "Table 2")
    assert t2 == [
        {"Method": "Ours", "Seq.09": "0.0030 ± 0.0014", "Seq.10": "0.0029 ± 0.0012"},
        {"Method": "GeoNet", "Seq.09": "0.0120 ± 0.0070", "Seq.10": "-"},
    ]
    # ablation rows go to Tables 3 and 4 only (Table 3 has no Supervision column)
    t3 = _md_rows(text, "Table 3")
    assert t3 == [{"Method": "Baseline", "Dataset": "K", "Cap": "50m", "Abs Rel": "0.218", "Sq Rel": "1.462",
                   "RMSE": "5.837", "RMSE log": "0.275", "δ<1.25": "0.723", "δ<1.25²": "0.908", "δ<1.25³": "0.967"}]
    t4 = _md_rows(text, "Table 4")
    assert t4 == [{"Method": "Baseline", "Seq.09": "0.0072 ± 0.0025", "Seq.10": "0.0070 ± 0.0023"}]
    assert all(r["Method"] != "Baseline" for r in t1 + t2)


def test_latex_tables(results_file):
    text = render_report(load_results(results_file), "latex")
    assert r"Ours & - & K & 80m & 0.150 & 1.127 & 5.564 & 0.229 & 0.823 & 0.936 & 0.974 \\" in text
    assert r"Ours & 0.0030$\pm$0.0014 & 0.0029$\pm$0.0012 \\" in text
    assert r"$\delta<1.25^{2}$" in text and r"\label{deptheval}" in text
    # the 80 m and 50 m blocks are separated by a rule, as in the paper
    lines = text.splitlines()
    i = lines.index(r"GeoNet & - & K & 80m & 0.155 & 1.296 & 5.857 & 0.233 & 0.793 & 0.931 & 0.973 \\")
    assert lines[i + 1] == r"\hline" and lines[i + 2].startswith("Ours & - & K & 50m")
    both = render_report(load_results(results_file), "both")
    assert "**Table 1" in both and r"\begin{tabular}" in both
    # names are escaped for LaTeX
    odd = MethodResult(name="B+code_x & 50%", pose={"09": {"ate_mean": 1.0, "ate_std": 0.5}})
    assert r"B+code\_x \& 50\% & 1.0000$\pm$0.5000 & - \\" in render_report([odd], "latex")
    assert len(build_tables([odd])) == 1  # only the pose table has rows


def test_cli_writes_the_report_atomically(results_file, tmp_path, capsys):
    out = tmp_path / "tables.md"
    assert main(["report", *map(str, results_file), "--out", str(out)]) == 0
    assert "| Ours | - | K | 80m | 0.150 |" in out.read_text()
    assert main(["report", str(results_file[0]), "--format", "latex"]) == 0
    assert r"\begin{tabular}" in capsys.readouterr().out


def test_malformed_results_name_the_file(tmp_path, capsys):
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(DataError, match="bad.json"):
        load_results([bad])
    bad.write_text(json.dumps({"name": "X", "depth": {"80": {"abs_rel": "high"}}}))
    with pytest.raises(DataError, match=r"bad.json.*abs_rel"):
        load_results([bad])
    bad.write_text(json.dumps({"dataset": "K"}))
    assert main(["report", str(bad)]) == 2
    assert "bad.json" in capsys.readouterr().err
