"""End-to-end runs of the workflow on the tiny config (slow: each run fits 2 states of 16 x 16).

* a full run (textures, previews, diagnostics, renders, the HTML report);
* the same textures for another tile size (seam-free merge);
* changing a fitting knob re-runs only the jobs that read it;
* SIGKILL in the middle, then a rerun: only unfinished jobs rerun, identical outputs;
* a newer BTF reaches the merge through the temporary tile fits; the opt-in NDF maps.
"""

from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from test_workflow import SNAKEFILE, SNAKEMAKE, TINY, job_counts, snakemake, write_config

pytestmark = pytest.mark.slow

STATES = ("center_left", "top_right")


def textures(workdir):
    from pilefit.textures import read_texture

    out = {}
    for s in STATES:
        t = read_texture(Path(workdir) / "results" / "synthetic" / "svbrdf" / f"{s}.exr")
        t.pop("_attributes", None)
        out[s] = t
    return out


def assert_same_textures(a, b, rtol=0.0):
    """Same channels; values equal (bit for bit unless ``rtol``)."""
    for s in STATES:
        assert sorted(a[s]) == sorted(b[s])
        for key in a[s]:
            if rtol:
                np.testing.assert_allclose(a[s][key], b[s][key], rtol=rtol, atol=1e-7, err_msg=f"{s} {key}")
            else:
                np.testing.assert_array_equal(a[s][key], b[s][key], err_msg=f"{s} {key}")


#: The channels of a fitted texture without light-transport terms (docs/textures.md), with their
#: number of components.
FIT_CHANNELS = {"kd": 3, "ks": 3, "basis": 4, "sigma": 2, "psnr": 1, "psnr_holdout": 1, "rmse": 1,
                "iterations": 1, "converged": 1, "valid": 1, "invalid_reason": 1, "model": 1,
                "stderr_kd": 3, "stderr_ks": 3, "stderr_sigma": 2, "stderr_angle": 3}

#: Floors of the tiny run (fast preset, 256 pairs, 20 iterations; measured on the two states:
#: PSNR medians 22.8 / 23.0 dB, held-out 23.2 / 22.8 dB, every texel valid).
PSNR_FLOOR_DB, HOLDOUT_FLOOR_DB, VALID_FLOOR = 20.0, 18.0, 0.95


def _read_tsv(path):
    import csv

    with open(path, newline="") as f:
        return list(csv.DictReader(f, delimiter="\t"))


def distinct_colours(img):
    """Number of distinct RGB colours of an 8-bit image (H, W, 3): packed into one integer per
    pixel, so the count is one 1-D sort (``np.unique(axis=0)`` on a 1440 x 760 figure takes ~3 s)."""
    rgb = img.reshape(-1, 3).astype(np.uint32)
    return len(np.unique(rgb[:, 0] << 16 | rgb[:, 1] << 8 | rgb[:, 2]))


def test_full_run_outputs(full_run):
    import json

    from PIL import Image

    from pilefit.model import quat_to_matrix
    from pilefit.textures import read_texture

    d, _ = full_run
    res = d / "results" / "synthetic"
    tex = textures(d)
    summary = {row["state"]: row for row in _read_tsv(res / "diagnostics" / "summary.tsv")}
    assert sorted(summary) == sorted(STATES)
    for s in STATES:
        t = tex[s]
        # the documented channels, 16 x 16 texels (tiny.yaml), float32
        assert sorted(t) == sorted(FIT_CHANNELS), s
        for key, n in FIT_CHANNELS.items():
            assert t[key].shape == ((16, 16, n) if n > 1 else (16, 16)) and t[key].dtype == np.float32, key
        for key in ("kd", "ks", "basis", "sigma", "psnr", "psnr_holdout", "rmse"):
            assert np.isfinite(t[key]).all(), key
        opts = json.loads(read_texture(res / "svbrdf" / f"{s}.exr")["_attributes"]["pilefit.options"])
        valid = t["valid"] == 1
        assert np.all((t["valid"] == 0) | valid)
        assert valid.mean() >= VALID_FLOOR, valid.mean()
        np.testing.assert_array_equal(t["invalid_reason"][valid], 0)
        assert np.all(t["invalid_reason"][~valid] > 0)
        assert np.all((t["converged"] == 0) | (t["converged"] == 1))
        it = t["iterations"][valid]
        assert np.all((it >= 1) & (it <= opts["max_iterations"]) & (it == np.round(it)))
        if opts["model_selection"] == "none":  # every valid texel gets the full, anisotropic eq. 5
            assert np.all(t["model"][valid] == 2)
        assert (t["kd"] >= 0).all() and (t["ks"] >= 0).all()
        # (the canonical relabelling (sx, sy) -> (sy/sx, 1/sx) may leave the fit's sigma_bounds)
        assert (t["sigma"] > 0).all()
        np.testing.assert_allclose(np.linalg.norm(t["basis"], axis=-1), 1.0, atol=1e-5)
        assert (t["sigma"][..., 0] <= t["sigma"][..., 1] + 1e-6).all()  # sorted by post-processing
        assert (quat_to_matrix(t["basis"].astype(np.float64))[..., 2, 2] >= -1e-6).all()  # canonical: n.z >= 0
        assert (t["rmse"][valid] > 0).all()
        # PSNR, fit and held-out (the synthetic data follow the model), and the summary says the same
        psnr, held = np.median(t["psnr"][valid]), np.median(t["psnr_holdout"][valid])
        assert psnr > PSNR_FLOOR_DB and held > HOLDOUT_FLOOR_DB, (s, psnr, held)
        row = summary[s]
        assert int(row["texels"]) == 256
        assert float(row["psnr_median_db"]) == pytest.approx(np.median(t["psnr"]), abs=1e-3)
        assert float(row["psnr_holdout_median_db"]) == pytest.approx(np.median(t["psnr_holdout"]), abs=1e-3)
        assert float(row["valid_share"]) == pytest.approx(valid.mean())
        # the errors against the ground truth: the five quantities, finite, as in the summary
        errors = {r["quantity"]: r for r in _read_tsv(res / "diagnostics" / s / "errors.tsv")}
        assert sorted(errors) == ["kd_rel", "ks_rel", "normal_deg", "sigma_rel", "tangent_deg"]
        for q, r in errors.items():
            assert all(np.isfinite(float(r[c])) for c in ("median", "p95", "max")), q
            assert float(r["median"]) <= float(r["p95"]) <= float(r["max"]), q
        assert float(summary[s]["normal_deg_median"]) == pytest.approx(float(errors["normal_deg"]["median"]), rel=1e-5)
        assert 0 <= float(errors["normal_deg"]["max"]) <= 90 and 0 <= float(errors["tangent_deg"]["max"]) <= 90
        # post-processing made the bases agree: fewer neighbour pairs disagree after than before
        post = json.loads((res / "post" / f"{s}.json").read_text())
        assert post["after"]["disagree_share"] < post["before"]["disagree_share"]
        # the images: readable, not blank, the documented window sizes of the scenes
        for f in ("svbrdf/{s}.png", "diagnostics/{s}/psnr.png", "diagnostics/{s}/glyphs.png",
                  "diagnostics/{s}/tangents.png", "diagnostics/{s}/before_after.png", "diagnostics/{s}/histograms.png",
                  "diagnostics/{s}/errors.png", "diagnostics/{s}/render.png"):
            p = res / f.format(s=s)
            assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", p
            img = np.asarray(Image.open(p).convert("RGB"))
            assert min(img.shape[:2]) >= 300 and distinct_colours(img) > 100, p
        for name, size in (("psnr", (1440, 760)), ("glyphs", (900, 800)), ("tangents", (860, 800))):
            assert Image.open(res / "diagnostics" / s / f"{name}.png").size == size, name
    # the per-tile fits are temporary and nothing else is kept per tile (no NDF maps unless
    # asked for); nothing half-written is left behind
    assert not [p for p in (res / "tiles").rglob("*") if p.is_file()]
    assert not (res / "diagnostics" / STATES[0] / "ndf").exists()
    assert not [p for p in res.rglob("*") if ".tmp-" in p.name]
    report = (d / "results" / "report.html").read_text(errors="replace")
    for word in ("PSNR maps", "SGGX ellipsoid glyphs", "Tangent fields", "Textures", "Renders"):
        assert word in report


def test_rerun_is_a_no_op(full_run):
    d, cfg = full_run
    proc = snakemake(d, "-n", "--cores", "2", configfile=cfg)
    assert "Nothing to be done" in proc.stdout + proc.stderr


def test_same_textures_for_another_tile_size(full_run, tmp_path):
    # every texel is fitted on its own, seeded by its position: the merge has no seams and the
    # textures are the same bit for bit whatever the tile size
    d, _ = full_run
    cfg = write_config(tmp_path / "config.yaml", tile_size=16, outputs=["textures"])
    snakemake(tmp_path, "--cores", "2", configfile=cfg)
    assert_same_textures(textures(d), textures(tmp_path))


def test_changing_a_knob_reruns_only_what_reads_it(full_run, tmp_path):
    # one per-tile stage reads every fitting knob (NDF, initial guess, least squares): any of them
    # re-fits the tiles, nothing upstream; a knob read after the merge re-fits no tile
    d, _ = full_run
    conf = yaml.safe_load(TINY.read_text())
    for knob in ({"max_iterations": 7}, {"ndf_samples": 3}):
        cfg = tmp_path / "fit.yaml"
        cfg.write_text(yaml.safe_dump({**conf, "fit": {**conf["fit"], **knob}}))
        counts = job_counts(snakemake(d, "-n", "--cores", "2", configfile=cfg).stdout)
        assert counts["fit_tile"] == 8 and counts["merge"] == 2 and counts["export_texture"] == 2, knob
        assert "synthesize" not in counts and "ndf_maps" not in counts, knob
    # a post-processing knob: the merged fits are kept, no tile is fitted again
    cfg = tmp_path / "post.yaml"
    cfg.write_text(yaml.safe_dump({**conf, "post": {"method": "regions"}}))
    counts = job_counts(snakemake(d, "-n", "--cores", "2", configfile=cfg).stdout)
    assert counts["postprocess"] == 1 and counts["export_texture"] == 2
    assert "fit_tile" not in counts and "merge" not in counts
    # a diagnostics knob: only the figures that read it
    cfg = tmp_path / "diag.yaml"
    cfg.write_text(yaml.safe_dump({**conf, "diagnostics": {"glyph_stride": 2}}))
    counts = job_counts(snakemake(d, "-n", "--cores", "2", configfile=cfg).stdout)
    assert set(counts) == {"ellipsoid_glyphs", "tangent_field", "all"}
    # the NDF maps diagnostic: its own jobs only, the fit is kept
    cfg = tmp_path / "maps.yaml"
    cfg.write_text(yaml.safe_dump({**conf, "diagnostics": {**conf["diagnostics"], "ndf_maps": True}}))
    counts = job_counts(snakemake(d, "-n", "--cores", "2", configfile=cfg).stdout)
    assert set(counts) == {"ndf_maps", "all"} and counts["ndf_maps"] == 8
    # a speed knob: nothing
    cfg = tmp_path / "speed.yaml"
    cfg.write_text(yaml.safe_dump({**conf, "fit": {**conf["fit"], "chunk_texels": 7}}))
    assert "Nothing to be done" in snakemake(d, "-n", "--cores", "2", configfile=cfg).stdout


def test_sigkill_then_rerun(full_run, tmp_path):
    d, _ = full_run
    cfg = write_config(tmp_path / "config.yaml", outputs=["textures"])
    cmd = [str(SNAKEMAKE), "--snakefile", str(SNAKEFILE), "--directory", str(tmp_path), "--configfile",
           str(cfg), "--cores", "2"]
    log = open(tmp_path / "first.log", "w")
    proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    done = tmp_path / "results" / "synthetic" / "benchmarks" / "fit"  # written when a tile is done
    deadline = time.time() + 300
    try:  # wait until some tiles are done and others are not
        while time.time() < deadline and proc.poll() is None:
            if len(list(done.rglob("*.tsv"))) >= 3:
                break
            time.sleep(0.2)
        assert proc.poll() is None, "the run ended before it could be killed"
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        log.close()
    done_before = {p.name for p in done.rglob("*.tsv")}
    assert done_before
    snakemake(tmp_path, "--unlock", configfile=cfg)
    second = snakemake(tmp_path, "--cores", "2", "--rerun-incomplete", configfile=cfg)
    counts = job_counts(second.stdout + second.stderr)
    assert "synthesize" not in counts  # finished before the kill
    assert counts.get("fit_tile", 0) <= 8 - len(done_before) + 2  # only unfinished ones (plus those killed mid-write)
    assert not [p for p in (tmp_path / "results").rglob("*") if ".tmp-" in p.name]
    assert_same_textures(textures(d), textures(tmp_path))


def test_upstream_change_reaches_the_merge_through_temporary_tiles(full_run):
    # the tile fits are temporary (deleted after the merge): a newer BTF must still make the
    # merged state out of date, and re-fit exactly that state's tiles
    d, cfg = full_run
    btf = d / "results" / "synthetic" / "btf" / "top_right.btf"
    st = btf.stat()
    try:
        os.utime(btf, (st.st_atime, time.time() + 5))
        counts = job_counts(snakemake(d, "-n", "--cores", "2", configfile=cfg).stdout)
        assert counts["fit_tile"] == 4 and counts["merge"] == 1 and counts["postprocess"] == 1
        assert "synthesize" not in counts
    finally:
        os.utime(btf, (st.st_atime, st.st_mtime))
    assert "Nothing to be done" in snakemake(d, "-n", "--cores", "2", configfile=cfg).stdout


def test_ndf_maps_diagnostic_run(full_run, tmp_path):
    # switched on after the fit: only the maps are computed; they equal the library's, in float32
    from pilefit.btf import read_btf
    from pilefit.fit import estimate_ndf, resolve_options
    from pilefit.fit.ndf import load_ndf_maps

    d, cfg = full_run
    conf = yaml.safe_load(cfg.read_text())
    maps_cfg = tmp_path / "maps.yaml"
    maps_cfg.write_text(yaml.safe_dump({**conf, "diagnostics": {**conf["diagnostics"], "ndf_maps": True}}))
    target = "results/synthetic/diagnostics/top_right/ndf/x0008y0000w8h8.npz"
    proc = snakemake(d, "--cores", "2", target, configfile=maps_cfg)
    counts = job_counts(proc.stdout + proc.stderr)
    path = d / target
    try:
        assert counts == {"ndf_maps": 1}
        maps, tile = load_ndf_maps(path)
        assert tile == (8, 0, 8, 8) and maps.dtype == np.float32
        opts = resolve_options(conf["preset"], conf["fit"])
        ref = estimate_ndf(read_btf(d / "results" / "synthetic" / "btf" / "top_right.btf"), 8, 0, 8, 8, opts)
        np.testing.assert_array_equal(maps, ref.astype(np.float32))
    finally:
        path.unlink(missing_ok=True)
