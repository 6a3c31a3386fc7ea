"""The Snakemake workflow: config schema, DAG shape (dry runs), lint, bad configs.

Every test runs Snakemake in a temporary working directory with a tiny config
(tests/data/tiny.yaml: 2 states of 16 x 16 texels, tiles of 8), so nothing is written to the
checkout. The runs that fit are in tests/test_workflow_run.py (marked slow).
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
SNAKEFILE = ROOT / "Snakefile"
SCHEMA = ROOT / "workflow" / "schemas" / "config.schema.yaml"
TINY = ROOT / "tests" / "data" / "tiny.yaml"
SNAKEMAKE = Path(sys.executable).parent / "snakemake"


def snakemake(workdir, *args, configfile=None, check=True, timeout=600):
    """Run Snakemake on the project's Snakefile in ``workdir``; returns the CompletedProcess."""
    cmd = [str(SNAKEMAKE), "--snakefile", str(SNAKEFILE), "--directory", str(workdir)]
    if configfile is not None:
        cmd += ["--configfile", str(configfile)]
    cmd += list(args)
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    if check and proc.returncode != 0:
        raise AssertionError(f"{' '.join(cmd)} failed ({proc.returncode}):\n{proc.stdout}\n{proc.stderr}")
    return proc


def write_config(path, **changes):
    """The tiny config with top-level keys replaced (``None`` removes a key)."""
    conf = yaml.safe_load(TINY.read_text())
    for k, v in changes.items():
        if v is None:
            conf.pop(k, None)
        else:
            conf[k] = v
    path.write_text(yaml.safe_dump(conf, sort_keys=False))
    return path


def job_counts(output):
    """{rule: count} from the 'Job stats' table Snakemake prints."""
    m = re.search(r"Job stats:\n.*?\n-+\s+-+\n(.*?)\ntotal\s+(\d+)", output, re.S)
    if not m:
        return {}
    out = {}
    for line in m.group(1).splitlines():
        parts = line.split()
        if len(parts) == 2:
            out[parts[0]] = int(parts[1])
    return out


def dry_run(workdir, *targets, configfile=TINY, extra=()):
    proc = snakemake(workdir, "-n", "--cores", "2", *extra, *targets, configfile=configfile)
    return job_counts(proc.stdout + proc.stderr)


# --------------------------------------------------------------------------------- the schema


def test_schema_fit_defaults_are_the_library_defaults():
    """The library's defaults, under the detection defaults the pipeline and pilefit fit put over them."""
    from pilefit.fit.options import DEFAULTS, DETECT_DEFAULTS

    fit = yaml.safe_load(SCHEMA.read_text())["properties"]["fit"]["properties"]
    schema_defaults = {k: v["default"] for k, v in fit.items()}
    lib = {k: list(v) if isinstance(v, tuple) else v for k, v in {**DEFAULTS, **DETECT_DEFAULTS}.items()}
    assert schema_defaults == lib


def test_default_config_is_valid_and_complete():
    import jsonschema

    schema = yaml.safe_load(SCHEMA.read_text())
    conf = yaml.safe_load((ROOT / "config" / "config.yaml").read_text())
    jsonschema.validate(conf, schema)
    assert conf["datasets"]["synthetic"]["synthetic"]["width"] == 64
    assert len(conf["states"]) == 8


# --------------------------------------------------------------------------------- DAG shape


def test_dry_run_dag_shape(tmp_path):
    counts = dry_run(tmp_path)
    tiles = 2 * 2 * 2  # 2 states x (16/8)^2 tiles
    core = {"synthesize": 2, "fit_tile": tiles, "merge": 2, "postprocess": 1, "export_texture": 2, "preview": 2,
            "all": 1}
    assert {k: v for k, v in counts.items() if k in core} == core
    # the other jobs are figures (workflow/rules/diagnostics.smk), one per state at least for these
    for rule in ("psnr_map", "ellipsoid_glyphs", "tangent_field", "before_after", "error_maps", "render", "histograms"):
        assert counts[rule] == 2, rule
    assert not (tmp_path / "results").exists()


@pytest.mark.slow
def test_dry_run_targets_for_parts(tmp_path):
    # one output kind
    counts = dry_run(tmp_path, "textures")
    assert counts["export_texture"] == 2 and "preview" not in counts and "render" not in counts
    # one state
    counts = dry_run(tmp_path, extra=["--config", "states=[top_right]"])
    assert counts["merge"] == 1 and counts["fit_tile"] == 4 and counts["export_texture"] == 1
    # a region: texels 4..11 touch the four 8 x 8 tiles, texels 0..7 only one
    counts = dry_run(tmp_path, "results/synthetic/region/top_right/x0004y0004w8h8.exr")
    assert counts == {"synthesize": 1, "fit_tile": 4, "region": 1}
    counts = dry_run(tmp_path, "results/synthetic/region/top_right/x0000y0000w8h8.exr")
    assert counts["fit_tile"] == 1 and "merge" not in counts
    # the tile size changes the grid only
    cfg = write_config(tmp_path / "big.yaml", tile_size=16)
    counts = dry_run(tmp_path, configfile=cfg)
    assert counts["fit_tile"] == 2 and counts["merge"] == 2
    cfg = write_config(tmp_path / "odd.yaml", tile_size=5)  # 4 x 4 tiles, edge tiles of 1 texel
    assert dry_run(tmp_path, configfile=cfg)["fit_tile"] == 2 * 16


def test_ndf_maps_are_an_opt_in_diagnostic(tmp_path):
    cfg = write_config(tmp_path / "c.yaml", diagnostics={"glyph_stride": 4, "ndf_maps": True})
    counts = dry_run(tmp_path, "diagnostics", configfile=cfg)
    assert counts["ndf_maps"] == 8 and counts["fit_tile"] == 8  # one map file per tile
    assert "ndf_maps" not in dry_run(tmp_path, "diagnostics")  # off by default
    assert "ndf_maps" not in dry_run(tmp_path, "textures", configfile=cfg)  # a diagnostic only


def _job_resources(output, rule):
    """[{resource: value}] of the jobs of ``rule`` in a dry run's output."""
    out = []
    for block in re.split(r"\n(?=rule \w+:)", output):
        m = re.match(r"rule (\w+):", block)
        if m and m.group(1) == rule:
            res = re.search(r"resources: (.*)", block)
            out.append(dict(kv.split("=", 1) for kv in res.group(1).split(", ")) if res else {})
    return out


def test_tile_resources_follow_the_tile_and_the_options(tmp_path):
    def fit_jobs(**changes):
        cfg = write_config(tmp_path / "c.yaml", outputs=["textures"], **changes)
        proc = snakemake(tmp_path, "-n", "--cores", "2", "textures", configfile=cfg)
        return _job_resources(proc.stdout + proc.stderr, "fit_tile")

    small = fit_jobs()
    assert len(small) == 8
    mem = {int(j["mem_mb"]) for j in small}
    assert len(mem) == 1
    big = fit_jobs(tile_size=16, fit={"n_pairs": 4096})
    assert min(int(j["mem_mb"]) for j in big) > max(mem)  # more texels and pairs: more memory
    # threads of the tile jobs come from the config
    cfg = write_config(tmp_path / "t.yaml", outputs=["textures"], threads={"tile": 2, "other": 1})
    proc = snakemake(tmp_path, "-n", "--cores", "2", "textures", configfile=cfg)
    assert re.search(r"rule fit_tile:(?:(?!\nrule ).)*?threads: 2", proc.stdout, re.S)


def test_region_outside_the_image_is_refused(tmp_path):
    proc = snakemake(tmp_path, "-n", "results/synthetic/region/top_right/x0012y0000w8h8.exr",
                     configfile=TINY, check=False)
    assert proc.returncode != 0
    assert "outside the 16x16 texels" in proc.stdout + proc.stderr


def test_lint_is_clean(tmp_path):
    proc = snakemake(tmp_path, "--lint", configfile=TINY, check=False)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, out
    assert "Congratulations, your workflow is in a good condition!" in out


# --------------------------------------------------------------------------------- bad configs


def _fails(tmp_path, cfg, *needles):
    """A real (not dry) run must stop at parse time, before any job, naming ``needles``."""
    proc = snakemake(tmp_path, "--cores", "1", configfile=cfg, check=False, timeout=120)
    out = proc.stdout + proc.stderr
    assert proc.returncode != 0, out
    for needle in needles:
        assert needle in out, f"{needle!r} not in:\n{out}"
    assert not (tmp_path / "results").exists(), "a job ran"
    return out


def test_unknown_keys_and_wrong_types_are_named(tmp_path):
    # every problem is reported at once, each with the key it is under
    cfg = write_config(tmp_path / "c.yaml", tile_sise=8, tile_size="big", fit={"n_pair": 10, "max_iterations": "many"},
                       states=["center_left", "sideways"])
    out = _fails(tmp_path, cfg, "tile_sise", "tile_size: 'big' is not of type 'integer'", "n_pair",
                 "fit.max_iterations: 'many'", "sideways")
    assert "states.1" in out


def test_bad_fit_value_caught_by_the_library_is_named(tmp_path):
    # the schema allows any nlopt name; pilefit.fit.options.resolve_options knows the algorithms
    _fails(tmp_path, write_config(tmp_path / "c.yaml", fit={"solver": "nlopt:NO_SUCH_ALGO"}), "solver",
           "NO_SUCH_ALGO")


def _btf_dataset(tmp_path, files):
    return {"measured": {"btf": {s: {"path": str(p)} for s, p in files.items()}}}


def test_missing_btf_file_is_named(tmp_path):
    missing = tmp_path / "nowhere" / "center_left.btf"
    cfg = write_config(tmp_path / "c.yaml", datasets=_btf_dataset(
        tmp_path, {"center_left": missing, "top_right": missing}))
    _fails(tmp_path, cfg, str(missing), "datasets.measured.btf.center_left.path")


def test_missing_state_file_is_named(tmp_path):
    cfg = write_config(tmp_path / "c.yaml", datasets=_btf_dataset(tmp_path, {"center_left": tmp_path / "a.btf"}))
    _fails(tmp_path, cfg, "datasets.measured.btf", "top_right")


def _write_btf(path, lights, views, width=2, height=2):
    from pilefit.btf import write_btf

    rng = np.random.default_rng(0)
    values = rng.uniform(0.1, 1.0, (height, width, len(views), len(lights), 3))
    write_btf(path, values, lights, views)
    return path


def _dirs(thetas_deg):
    t = np.radians(np.asarray(thetas_deg, dtype=float))
    return np.stack([np.sin(t), np.zeros_like(t), np.cos(t)], axis=-1)


def test_btf_files_with_different_directions_are_refused(tmp_path):
    a = _write_btf(tmp_path / "a.btf", _dirs([0, 30, 60]), _dirs([0, 30, 60]))
    b = _write_btf(tmp_path / "b.btf", _dirs([0, 30, 61]), _dirs([0, 30, 60]))
    cfg = write_config(tmp_path / "c.yaml", datasets=_btf_dataset(tmp_path, {"center_left": a, "top_right": b}))
    out = _fails(tmp_path, cfg, str(b), "directions")
    assert "top_right" in out
    # the same directions are accepted: the tile grid comes from the headers (2 x 2 texels, 1 tile)
    c = _write_btf(tmp_path / "c.btf", _dirs([0, 30, 60]), _dirs([0, 30, 60]))
    cfg = write_config(tmp_path / "ok.yaml", datasets=_btf_dataset(tmp_path, {"center_left": a, "top_right": c}))
    counts = dry_run(tmp_path, "textures", configfile=cfg)
    assert counts["import_btf"] == 2 and counts["fit_tile"] == 2 and counts["merge"] == 2


def test_corrupt_btf_file_is_named(tmp_path):
    bad = tmp_path / "bad.btf"
    bad.write_bytes(b"!DFMF08FC" + b"\0" * 7)
    cfg = write_config(tmp_path / "c.yaml", datasets=_btf_dataset(tmp_path, {"center_left": bad, "top_right": bad}))
    _fails(tmp_path, cfg, str(bad))
