"""The pipeline's one per-tile stage (:func:`pilefit.fit.fit_block`) against the three stages it replaced.

The old rules ran ``estimate_ndf`` -> ``.ndf.npz`` -> ``initial_guess`` -> ``.init.npz`` ->
``fit_tile``; the one stage keeps the maps and the initial axes in memory and skips the linear
ks, kd that the fit never read. The fitted parameters must be the same bit for bit, on noisy,
DFMF-compressed data, with and without model selection, and for a chunk size that cuts
the tile. The NDF maps diagnostic is float32 and compressed.
"""

import numpy as np
import pytest

from pilefit.fit import estimate_ndf, fit_block, fit_tile, initial_guess, resolve_options
from pilefit.fit.ndf import load_ndf_maps, save_ndf_maps
from pilefit.textures import load_params, save_params


@pytest.fixture(scope="module")
def btf(tmp_path_factory):
    from pilefit.btf import read_btf, synthesize_dataset

    d = tmp_path_factory.mktemp("fit_block")
    # noisy and DFMF-compressed (decoded by a matrix product, the likeliest place for a
    # batch-size-dependent last bit)
    synthesize_dataset(d, width=7, height=5, states=["top_left"], seed=3, effects={"noise": 0.01, "compression": 16})
    return read_btf(d / "top_left.btf")


def _three_stages(btf, box, opts, tmp_path):
    """The old rules: each stage's result written to .npz and read back by the next."""
    x0, y0, w, h = box
    save_params(tmp_path / "t.ndf.npz", {"ndf": estimate_ndf(btf, x0, y0, w, h, opts)})
    nd = load_params(tmp_path / "t.ndf.npz")["ndf"]
    save_params(tmp_path / "t.init.npz", initial_guess(nd, btf, x0, y0, w, h, opts))
    return fit_tile(btf, x0, y0, w, h, load_params(tmp_path / "t.init.npz"), opts)


@pytest.mark.parametrize("overrides", [
    {"n_pairs": 256, "ndf_resolution": 16, "max_iterations": 15},
    {"n_pairs": 300, "ndf_resolution": 24, "max_iterations": 10, "model_selection": "bic", "chunk_texels": 8},
])
def test_one_stage_equals_the_three_stages_bit_for_bit(btf, overrides, tmp_path):
    opts = resolve_options("fast", overrides)
    box = (1, 1, 6, 4)
    old = _three_stages(btf, box, opts, tmp_path)
    timings = {}
    new = fit_block(btf, *box, opts, timings=timings)
    assert sorted(new) == sorted(old)
    for k in old:
        assert new[k].dtype == old[k].dtype and new[k].shape == old[k].shape, k
        np.testing.assert_array_equal(new[k], old[k], err_msg=k)
    assert set(timings) == {"ndf", "init", "pairs", "fit"} and all(v >= 0 for v in timings.values())


def test_ndf_maps_diagnostic_is_float32_compressed(btf, tmp_path):
    opts = resolve_options("fast", {"ndf_resolution": 32})
    nd = estimate_ndf(btf, 0, 0, 7, 5, opts)
    path = tmp_path / "maps.npz"
    save_ndf_maps(path, nd, (0, 0, 7, 5))
    maps, tile = load_ndf_maps(path)
    assert tile == (0, 0, 7, 5) and maps.dtype == np.float32
    np.testing.assert_array_equal(maps, nd.astype(np.float32))
    assert path.stat().st_size < 0.8 * maps.nbytes  # compressed (the outside of the disk is 0)
    assert not [p for p in tmp_path.iterdir() if ".tmp-" in p.name]
    with pytest.raises(ValueError, match="do not fit the tile"):
        save_ndf_maps(tmp_path / "bad.npz", nd, (0, 0, 5, 7))
    assert not (tmp_path / "bad.npz").exists()
    (tmp_path / "trunc.npz").write_bytes(path.read_bytes()[:100])
    with pytest.raises(ValueError, match="trunc.npz"):
        load_ndf_maps(tmp_path / "trunc.npz")


@pytest.mark.slow
@pytest.mark.parametrize("overrides", [{}, {"n_pairs": 8000, "chunk_texels": 16}])
def test_memory_estimate_covers_the_peak(btf, overrides):
    # the workflow asks for 1.25 x fit_memory per tile job: the estimate alone must already cover
    # the measured peak RSS of a fresh process fitting one tile (the balanced preset's 64 x 64 maps)
    import json
    import os
    import subprocess
    import sys

    from pilefit.fit.pairs import fit_memory

    code = (
        "import json, sys\n"
        "from pilefit.btf import read_btf\n"
        "from pilefit.fit import fit_block, resolve_options\n"
        "opts = resolve_options('balanced', json.loads(sys.argv[2]))\n"
        "fit_block(read_btf(sys.argv[1]), 0, 0, 7, 5, opts)\n"
        # VmHWM, not ru_maxrss: Linux carries the parent's peak across fork + exec into ru_maxrss
        "print(int(next(l for l in open('/proc/self/status') if l.startswith('VmHWM')).split()[1]) * 1024)\n"
    )
    out = subprocess.run([sys.executable, "-c", code, str(btf.path), json.dumps(overrides)], capture_output=True,
                         text=True, check=True, timeout=300, env={**os.environ, "NUMBA_NUM_THREADS": "1"})
    peak = int(out.stdout.split()[-1])
    est = fit_memory(resolve_options("balanced", overrides), 7, 5, len(btf.lights), len(btf.views), tile=7)
    assert peak < est, (peak / 1e6, est / 1e6)
