"""The pipeline's configuration in the library (pilefit.workflow_config), without Snakemake runs.

* the schema check reports every problem at once and fills in the same defaults as Snakemake's
  own ``snakemake.utils.validate`` (the oracle);
* the options of each stage: the NDF maps read exactly the knobs ``NDF_KNOBS`` names (the keys
  ``estimate_ndf`` reads are recorded), and the speed knobs change no result bit;
* jobs rebuild the resolved options from their params; the tile grid and its errors.

The two tests that run the fit's kernels are marked slow: with a cold numba cache they take
about 80 s (12 s of synthesis, the rest compilation), warm about 6 s.

The dry runs and re-runs of the workflow itself are in tests/test_workflow.py and
tests/test_workflow_run.py.
"""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pytest
import yaml

from pilefit.fit import estimate_ndf, fit_block, resolve_options
from pilefit.fit.options import DEFAULTS, NDF_KNOBS, SPEED_KNOBS
from pilefit.config_schema import ConfigError, check_schema
from pilefit.workflow_config import job_options, load_config, plain

ROOT = Path(__file__).resolve().parents[1]
SCHEMA = ROOT / "workflow" / "schemas" / "config.schema.yaml"
TINY = ROOT / "tests" / "data" / "tiny.yaml"


def _tiny():
    return yaml.safe_load(TINY.read_text())


@pytest.mark.parametrize("path", [TINY, ROOT / "config" / "config.yaml"])
def test_defaults_are_those_snakemake_fills_in(path):
    from snakemake.utils import validate

    ours, theirs = yaml.safe_load(path.read_text()), yaml.safe_load(path.read_text())
    check_schema(ours, yaml.safe_load(SCHEMA.read_text()))
    validate(theirs, str(SCHEMA))
    assert ours == theirs
    assert ours["diagnostics"]["ndf_maps"] is False and ours["export"]["formats"] == ["mitsuba", "gltf", "renderers"]


def test_every_schema_problem_at_once():
    conf = {**_tiny(), "tile_size": 0, "fit": {"n_pair": 1, "mode": "grey"}, "outputs": ["texture"]}
    with pytest.raises(ConfigError) as exc:
        check_schema(conf, yaml.safe_load(SCHEMA.read_text()), name="the schema")
    lines = str(exc.value).splitlines()
    assert lines[0] == "invalid config (schema the schema):"
    assert [ln.split(":")[0].strip() for ln in lines[1:]] == ["fit", "fit.mode", "outputs.0", "tile_size"]
    assert isinstance(exc.value, ValueError)


def test_load_config_resolves_once():
    conf = _tiny()
    conf["states"] = ["top_right", "center_left"]  # any order: the authors' order is kept
    pc = load_config(conf, SCHEMA)
    assert pc.config is conf and conf["post"]["method"] == "tree"  # defaults filled in place
    assert pc.states == ("center_left", "top_right")
    # only the keys written under fit: override the preset (not the schema's defaults)
    assert pc.options == resolve_options("fast", {"n_pairs": 256, "max_iterations": 20})
    assert pc.sampling == {"synthetic": (16, 16, 151, 151)}
    assert pc.state_direction("synthetic", "center_left") == pytest.approx([-1.0, 0.0])


def test_bad_option_is_named():
    conf = {**_tiny(), "fit": {"solver": "nlopt:NO_SUCH_ALGO"}}
    with pytest.raises(ConfigError, match="invalid config: fit: .*NO_SUCH_ALGO"):
        load_config(conf, SCHEMA)


def test_stage_options_split_by_what_reads_them():
    pc = load_config(_tiny(), SCHEMA)
    fit, ndf = pc.stage_options("fit"), pc.stage_options("ndf")
    assert list(fit) == sorted(set(DEFAULTS) - set(SPEED_KNOBS))
    assert list(ndf) == sorted(NDF_KNOBS)
    assert fit["sigma_bounds"] == [1e-3, 1e3] and fit == plain(fit)  # plain values, as params compare
    with pytest.raises(ValueError, match="unknown stage"):
        pc.stage_options("merge")
    # a job gets the resolved options back, speed knobs at the library defaults, its own threads
    opts = job_options(fit, 3)
    assert opts == {**pc.options, "threads": 3, "chunk_texels": DEFAULTS["chunk_texels"]}
    assert isinstance(opts["sigma_bounds"], tuple)
    with pytest.raises(ValueError, match="unknown option 'n_pair'"):
        job_options({"n_pair": 1}, 1)


def test_tile_grid_and_its_errors():
    pc = load_config({**_tiny(), "tile_size": 5}, SCHEMA)  # 16 x 16 texels: tiles of 5, 5, 5, 1
    grid = pc.tile_grid("synthetic")
    assert len(grid) == 16 and grid["x0015y0015w1h1"] == (15, 15, 1, 1)
    assert pc.tiles_overlapping("synthetic", "x0004y0000w2h1") == ["x0000y0000w5h5", "x0005y0000w5h5"]
    with pytest.raises(ValueError, match="outside the 16x16 texels"):
        pc.tiles_overlapping("synthetic", "x0012y0000w8h8")
    with pytest.raises(ValueError, match="not in the grid"):
        pc.tile_box("synthetic", "x0000y0000w8h8")
    # resources grow with the tile and the pairs
    small, big = pc.tile_mem_mb("synthetic", (15, 15, 1, 1)), pc.tile_mem_mb("synthetic", (0, 0, 5, 5))
    assert 0 < small <= big and small % 100 == 0
    assert pc.tile_runtime_min("synthetic", (0, 0, 5, 5)) >= 10
    # a synthesis job: the library's estimate of one state, more on a retry
    from pilefit.btf import dome1_directions
    from pilefit.btf.synth import synth_memory
    from pilefit.btf.effects import resolve_effects

    one, two = pc.synth_mem_mb("synthetic"), pc.synth_mem_mb("synthetic", attempt=2)
    eff, d = resolve_effects(None), dome1_directions()  # the tiny config: the default effects
    need = synth_memory(16, 16, 151, 151, eff["compression"], views=d, parallax=eff["parallax"])[0]
    assert 1.25 * need <= one * 1e6 <= 1.25 * need + 1e6 and 2 * one - 2 <= two <= 2 * one
    # a register job: the parallax estimate of the state plus the subsample fit, at least 4000 MB;
    # a 1024 x 1024 dataset's estimate (151 views, 61 candidate heights: 7.5 kB per texel) is more
    from pilefit.parallax import estimate_memory

    assert pc.register_mem_mb("synthetic") == 4000
    big_pc = load_config({**_tiny(), "tile_size": 256,
                         "datasets": {"synthetic": {"synthetic": {"width": 1024, "height": 1024}}}},
                         SCHEMA)
    need = estimate_memory(1024, 1024, 151) * 1.25 / 1e6
    assert need + big_pc.tile_mem_mb("synthetic", (0, 0, 8, 8)) <= big_pc.register_mem_mb("synthetic") <= need + 5000
    assert big_pc.register_mem_mb("synthetic", attempt=2) >= 2 * need


# ------------------------------------------------------------------- the knobs each stage reads


@pytest.fixture(scope="module")
def btf(tmp_path_factory):
    from pilefit.btf import read_btf, synthesize_dataset

    d = tmp_path_factory.mktemp("workflow_config")
    synthesize_dataset(d, width=5, height=4, states=["top_left"], seed=2, effects={"noise": 0.01})
    return read_btf(d / "top_left.btf")


class _Recording(dict):
    """An options dict that records the keys read from it."""

    def __init__(self, *a):
        super().__init__(*a)
        self.read = set()

    def __getitem__(self, key):
        self.read.add(key)
        return super().__getitem__(key)

    def get(self, key, default=None):
        self.read.add(key)
        return super().get(key, default)

    def __deepcopy__(self, memo):  # a copy keeps recording into the same set
        new = _Recording(copy.deepcopy(dict(self), memo))
        new.read = self.read
        return new


@pytest.mark.slow  # compiles the fit's kernels: about a minute with a cold numba cache
def test_ndf_maps_read_only_their_knobs(btf):
    opts = _Recording(resolve_options("fast", {"ndf_resolution": 8}))
    estimate_ndf(btf, 0, 0, 5, 4, opts)
    assert opts.read <= set(NDF_KNOBS) | set(SPEED_KNOBS), opts.read - set(NDF_KNOBS) - set(SPEED_KNOBS)
    assert set(NDF_KNOBS) <= opts.read  # and every knob NDF_KNOBS names is read


@pytest.mark.slow  # compiles the fit's kernels: about a minute with a cold numba cache
def test_speed_knobs_change_no_result(btf):
    base = resolve_options("fast", {"n_pairs": 64, "ndf_resolution": 8, "max_iterations": 8})
    ref = fit_block(btf, 0, 0, 5, 4, {**base, "chunk_texels": 1024, "threads": 1})
    ref_ndf = estimate_ndf(btf, 0, 0, 5, 4, {**base, "chunk_texels": 1024, "threads": 1})
    for speed in ({"chunk_texels": 3}, {"threads": 2}):
        out = fit_block(btf, 0, 0, 5, 4, {**base, **speed})
        assert sorted(out) == sorted(ref)
        for k in ref:
            np.testing.assert_array_equal(out[k], ref[k], err_msg=f"{speed} {k}")
        np.testing.assert_array_equal(estimate_ndf(btf, 0, 0, 5, 4, {**base, **speed}), ref_ndf, err_msg=str(speed))
