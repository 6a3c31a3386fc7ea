"""The ablation harness (benchmarks/ablation.py) in --quick mode: every row and column, finite numbers.

Checks the table's structure and that what was measured is a number, not the must-show values
(those are what docs/ablation.md reports).
"""

import csv
import math
from pathlib import Path

import pytest

from benchmarks import ablation

ROOT = Path(__file__).resolve().parents[1]


def _rows(md, section):
    """Data rows (lists of cells) of the first table after ``## section`` in a markdown text."""
    lines = md.split(f"## {section}\n", 1)[1].splitlines()
    table = [ln for ln in lines[lines.index(next(ln for ln in lines if ln.startswith("|"))):]]
    table = table[:next((i for i, ln in enumerate(table) if not ln.startswith("|")), len(table))]
    return [[c.strip() for c in ln.strip("|").split("|")] for ln in table[2:]], table[0]


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    out = tmp_path_factory.mktemp("ablation")
    doc = out / "ablation.md"
    assert ablation.main(["--quick", "--size", "4", "--out", str(out), "--docs", str(doc)]) == 0
    return out, doc.read_text()


def test_quick_table_has_every_row_and_column(quick):
    out, md = quick
    for name in ("default", "clean"):
        rows, header = _rows(md, name)
        assert [c.strip() for c in header.strip("|").split("|")] == ablation.HEADERS
        labels = [r[0] for r in rows]
        assert len(labels) == len(ablation.CONFIGS)
        for cfg, lab in zip(ablation.CONFIGS, labels):
            assert lab.startswith(cfg["label"])
    assert "## Must-show (everything on)" in md and "## Clean data: accuracy kept" in md


def test_quick_numbers_are_finite(quick):
    out, md = quick
    with open(out / "ablation.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    measured = [r for r in rows if r["available"] == "True"]
    assert {r["dataset"] for r in rows} == {"default", "clean"}
    assert len(rows) == 2 * len(ablation.CONFIGS)
    # the rows the fit options allow were all measured (today and + registration always)
    assert {r["label"] for r in measured} == {c["label"] for c in ablation.CONFIGS if ablation.available(c)}
    assert {"today", "+ registration"} <= {r["label"] for r in measured}
    for r in measured:
        assert r.get("height_err_median", "") == ""  # no pile height field in these data: no height error
        for col in ablation.COLUMNS[1:]:
            if col == "height_err_median":
                continue
            if col.startswith(("masking", "multiscatter", "lobe2")):
                if "terms" not in next(c for c in ablation.CONFIGS if c["label"] == r["label"])["overrides"]:
                    assert r[col] == "", (r["label"], col)  # not fitted: empty
                    continue
                if col.endswith("_median"):  # NaN where no texel kept the term
                    assert r[col] != ""
                    continue
            v = float(r[col])
            assert math.isfinite(v), (r["dataset"], r["label"], col, v)
        assert float(r["finite_share"]) == 1.0
        assert float(r["ms_per_texel"]) > 0
        assert 0 <= float(r["holdout_20db_share"]) <= 1
    # registration adds its own time; the rows without it have none
    for r in measured:
        reg = float(r["register_ms_per_texel"])
        assert (reg > 0) == next(c for c in ablation.CONFIGS if c["label"] == r["label"])["register"]
        assert reg <= float(r["ms_per_texel"])


def test_verdicts_on_synthetic_rows():
    """The must-show and clean-data rules on hand-made rows (no fit)."""
    base = {k: 1.0 for k in ablation.COLUMNS[1:]}
    good = dict(base, normal_deg_median=1.0, tangent_deg_median=2.0, sigma_rel_median=0.01, ks_rel_median=0.05,
                kd_rel_median=0.2, psnr_holdout_median=30.0, holdout_20db_share=0.995, ms_per_texel=3.0)
    today = dict(base, ms_per_texel=2.0, psnr_holdout_median=25.0)
    rows = [dict(today, dataset="default", label="today", available=True),
            dict(good, dataset="default", label=ablation.CONFIGS[-1]["label"], available=True)]
    clean_ref = dict(base, normal_deg_median=0.01, tangent_deg_median=0.01, sigma_rel_median=1e-3,
                     ks_rel_median=1e-3, kd_rel_median=5e-3, psnr_holdout_median=54.0)
    rows += [dict(clean_ref, dataset="clean", label="today", available=True),
             dict(clean_ref, dataset="clean", label="+ registration", available=True),
             dict(clean_ref, dataset="clean", label="+ masking", available=True, normal_deg_median=0.5,
                  psnr_holdout_median=52.0)]
    must, clean, pile = ablation.verdicts(rows)
    assert list(must) == ["default"] and pile == []  # no pile height field data: its targets not measured
    assert all(ok for _, _, ok in must["default"])
    assert dict((t, v) for t, v, _ in must["default"])[ablation.MUST_SHOW[-1][3]] == pytest.approx(1.5)
    rows[1]["ms_per_texel"] = 5.0  # 2.5x today: the cost target fails, nothing else
    must, _, _ = ablation.verdicts(rows)
    assert [ok for _, _, ok in must["default"]] == [True] * (len(ablation.MUST_SHOW) - 1) + [False]
    assert clean == [("+ registration", "-", True), ("+ masking", "normal_deg, held-out PSNR", False)]


def test_pile_verdicts_judge_the_height_too():
    """The targets for a pile above the plane: each on its own bound, the height estimate's error
    among them; a row without a height error fails that target instead of passing it."""
    base = {k: 1.0 for k in ablation.COLUMNS[1:]}
    good = dict(base, normal_deg_median=1.9, tangent_deg_median=2.9, sigma_rel_median=0.059, ks_rel_median=0.119,
                psnr_holdout_median=30.1, holdout_20db_share=0.991, height_err_median=0.149, ms_per_texel=3.9)
    today = dict(base, ms_per_texel=2.0)
    name, top = ablation.PILE_DATA, ablation.CONFIGS[-1]["label"]
    rows = [dict(today, dataset=name, label="today", available=True), dict(good, dataset=name, label=top, available=True)]
    _, _, pile = ablation.verdicts(rows)
    assert [t for t, _, _ in pile] == [m[3] for m in ablation.MUST_SHOW_PILE] and all(ok for _, _, ok in pile)
    for key, _, bound, _ in ablation.MUST_SHOW_PILE:
        if key == "cost_ratio":
            continue
        bad = dict(good, **{key: bound * (0.9 if key.startswith(("psnr", "holdout")) else 1.1)})
        _, _, pile = ablation.verdicts([rows[0], dict(bad, dataset=name, label=top, available=True)])
        assert [t for t, _, ok in pile if not ok] == [next(m[3] for m in ablation.MUST_SHOW_PILE if m[0] == key)]
    del good["height_err_median"]
    _, _, pile = ablation.verdicts([rows[0], dict(good, dataset=name, label=top, available=True)])
    assert [t for t, _, ok in pile if not ok] == ["height error median <= 0.15 texel"]


def test_unknown_datasets_are_refused(capsys):
    with pytest.raises(SystemExit):
        ablation.main(["--quick", "--datasets", "default,velvet"])
    assert "velvet" in capsys.readouterr().err
