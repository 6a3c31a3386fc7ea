"""The register stage (on by default) in the DAG (dry runs) and one real run on a tiny synthetic dataset."""

import numpy as np
import pytest
import yaml

from test_workflow import TINY, dry_run, snakemake, write_config


def test_register_is_on_by_default_and_feeds_the_fit(tmp_path):
    assert "register" not in dry_run(tmp_path, "textures")  # tests/data/tiny.yaml switches it off
    cfg = write_config(tmp_path / "c.yaml", register=None)  # the schema's default: on
    counts = dry_run(tmp_path, "textures", configfile=cfg)
    n_states = len(yaml.safe_load(TINY.read_text())["states"])
    assert counts["register"] == n_states
    assert counts["fit_tile"] == dry_run(tmp_path, "textures")["fit_tile"]


def test_every_reader_of_the_fitted_data_reads_through_the_height_map(tmp_path):
    """The tiles and the fit-vs-BTF render take the height map as an input; nothing reads a registered copy."""
    cfg = write_config(tmp_path / "c.yaml", register={"enabled": True}, fit={"terms": "all"})
    proc = snakemake(tmp_path, "-n", "--cores", "2", "textures", "results/synthetic/diagnostics/top_right/render.png",
                     configfile=cfg)
    jobs = (proc.stdout + proc.stderr).split("\nrule ")
    inputs = {}
    for job in jobs[1:]:
        name = job.split(":", 1)[0]
        line = next((ln for ln in job.splitlines() if ln.strip().startswith("input:")), "")
        inputs.setdefault(name, []).append(line)
    for rule in ("fit_tile", "pool_state", "render"):
        assert inputs.get(rule) and all("register/" in ln and ".exr" in ln for ln in inputs[rule]), (rule, inputs)
    assert "register/top_right.btf" not in proc.stdout + proc.stderr


def test_bad_register_knob_is_named(tmp_path):
    cfg = write_config(tmp_path / "c.yaml", register={"enabled": True, "z_step": 0})
    proc = snakemake(tmp_path, "-n", "--cores", "1", "textures", configfile=cfg, check=False)
    assert proc.returncode != 0 and "z_step" in proc.stdout + proc.stderr


@pytest.mark.slow
def test_register_run_writes_the_height_and_fits_the_btf_through_it(tmp_path):
    from pilefit.textures import read_texture

    datasets = {"synthetic": {"synthetic": {"width": 16, "height": 16, "seed": 0,
                                            "effects": {"noise": 0.01, "height_field": {"amplitude": 2.0}}}}}
    cfg = write_config(tmp_path / "c.yaml", datasets=datasets, states=["top_right"],
                       register={"enabled": True}, outputs=["textures"])
    snakemake(tmp_path, "--cores", "2", "textures", configfile=cfg)
    res = tmp_path / "results" / "synthetic"
    h = read_texture(res / "register" / "top_right.exr", require=("height",))["height"]
    truth = read_texture(res / "btf" / "truth" / "top_right.exr")["height"]
    # well below the truth's own spread (the best constant map: median 0.27, mean 0.28 texels; the
    # estimate measured 0.175 / 0.20), and no texel on a search bound (-1, 5): heights 0.5-2
    err = np.abs(h - truth)
    const = np.abs(truth - np.median(truth))
    assert np.median(err) < 0.75 * np.median(const) and err.mean() < 0.8 * const.mean(), (err.mean(), const.mean())
    assert truth.min() - 0.5 < h.min() and h.max() < truth.max() + 0.5, (h.min(), h.max())
    assert not (res / "register" / "top_right.btf").exists()  # no registered copy of the BTF
    tile_logs = list((res / "logs" / "fit" / "top_right").glob("*.log"))
    assert tile_logs and all("fitting RegisteredBTF(" in f.read_text() for f in tile_logs)
    assert (res / "svbrdf" / "top_right.exr").is_file()
    log = (res / "logs" / "register" / "top_right.log").read_text()
    assert "plane offset" in log
    # what the map buys: the fit of the inner texels through it beats the fit of the BTF as it is
    from pilefit.cli import main
    from pilefit.diagnostics import parameter_errors

    full = read_texture(res / "btf" / "truth" / "top_right.exr")
    crop = {k: full[k][4:12, 4:12] for k in ("basis", "sigma", "ks", "kd")}
    med = {}
    for name, extra in (("registered", ["--height", str(res / "register" / "top_right.exr")]), ("as is", ["--no-register"])):
        out = tmp_path / f"fit_{len(extra)}.exr"
        assert main(["fit", str(res / "btf" / "top_right.btf"), "-o", str(out), "--preset", "fast", "--region",
                     "4", "4", "8", "8", "--quiet"] + extra) == 0
        fit = read_texture(out)
        e = parameter_errors({k: fit[k][4:12, 4:12] if fit[k].shape[0] == 16 else fit[k] for k in crop}, crop)
        med[name] = (np.median(e["normal_deg"]), np.median(e["tangent_deg"]))
    assert med["registered"][0] < 0.7 * med["as is"][0] and med["registered"][1] < 0.8 * med["as is"][1], med
