"""Results that do not depend on the tile, the chunk, the thread count or the batch, by construction.

Checked bit for bit (``assert_array_equal``, every output channel): the DFMF decode kernels
against a scalar float32 reference that adds the products one at a time in the documented order;
the readers (pairs, blocks, images, subsets of texels) against each other; ``fit_btf`` across tile
sizes, chunk sizes and numba thread counts, including the light-transport terms and the
view-noise pairs; the per-texel reductions against a loop. In a subprocess: the decode under
numba's ``generic`` CPU target (no AVX) and ``OPENBLAS_NUM_THREADS=1`` against the host's.
Where results are not promised to be the same bit for bit (another CPU type), the stated bound is
checked in ``docs/developing.md`` ("Reproducible results").
"""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from pilefit.btf import read_btf, synthesize_dataset
from pilefit.btf.dfmf_decode import _decode_dense, _gather_pairs
from pilefit.fit import fit_btf, resolve_options
from pilefit.reduce import pair_sums, texel_sums


def _reference_dot(u, s):
    """float32 ``sum_k u[k] s[k]``, each product and sum rounded, k = 0, 1, ... in order."""
    acc = np.float32(0.0)
    for a, b in zip(u.astype(np.float32), s.astype(np.float32)):
        acc = np.float32(acc + np.float32(a * b))
    return acc


@pytest.fixture(scope="module")
def btf12(tmp_path_factory):
    d = tmp_path_factory.mktemp("inv")
    synthesize_dataset(d, width=12, height=12, states=["center_right"], seed=3, effects={"noise": 0.02})
    return read_btf(d / "center_right.btf")


def test_decode_kernels_are_the_scalar_order_bit_for_bit():
    rng = np.random.default_rng(0)
    C, R, K, M = 2, 37, 19, 5  # K and R not multiples of any vector width
    U = rng.normal(size=(C, R, K)).astype(np.float32)
    S = rng.normal(size=(C, M, K)).astype(np.float32)
    rows = rng.integers(0, R, size=(3, 11))
    src = rng.integers(0, M, size=(3, 11))
    got = _gather_pairs(U, S, rows, src)
    want = np.array([[[_reference_dot(U[c, rows[n, p]], S[c, src[n, p]]) for c in range(C)]
                      for p in range(11)] for n in range(3)], np.float32)
    np.testing.assert_array_equal(got, want)
    dense = _decode_dense(np.ascontiguousarray(np.swapaxes(U, 1, 2)), S)
    want = np.array([[[_reference_dot(U[c, r], S[c, m]) for c in range(C)] for r in range(R)]
                     for m in range(M)], np.float32)
    np.testing.assert_array_equal(dense, want)
    # BLAS would not pass this: its order differs from the scalar one (the check can fail)
    assert not np.array_equal(want[..., 0], S[0] @ U[0].T) or K < 8


def test_every_reader_decodes_the_same_value(btf12):
    b = btf12
    L, V = len(b.lights), len(b.views)
    blk = b.block(0, 0, 12, 12).reshape(144, V * L, -1)
    _, _, pv = b.pairs(0, 0, 12, 12, n_pairs=97, seed=5)
    for y, x in ((0, 0), (7, 3), (11, 11)):
        rows = b.pair_indices(x, y, 97, 5)
        np.testing.assert_array_equal(pv[y, x], blk[y * 12 + x, rows])
    sub = b.block(3, 5, 4, 2).reshape(2, 4, V * L, -1)  # another batch: the same texels' values
    np.testing.assert_array_equal(sub, blk.reshape(12, 12, V * L, -1)[5:7, 3:7])
    for v, l in ((0, 0), (V - 1, L // 2)):
        img = b.image(v, l).reshape(144, -1)
        np.testing.assert_array_equal(img, blk[:, v * L + l])


def test_reductions_are_sequential_and_batch_free():
    rng = np.random.default_rng(1)
    x = rng.normal(size=(7, 53, 3)) * 10.0 ** rng.integers(-8, 8, size=(7, 53, 3))
    want = np.zeros((7, 3))
    for n in range(7):
        for p in range(53):
            want[n] += x[n, p]
    np.testing.assert_array_equal(pair_sums(x), want)
    tot = texel_sums(x)
    for n in range(7):
        acc = 0.0
        for v in x[n].ravel():
            acc += v
        assert tot[n] == acc
    # a texel's sum is the same alone, at an odd offset, or in a larger batch
    big = np.concatenate([x[:1], x, x], axis=0)[1:]
    np.testing.assert_array_equal(texel_sums(big[2:3]), tot[2:3])
    np.testing.assert_array_equal(texel_sums(big)[:7], tot)


def _fit(b, tile, **kw):
    opts = resolve_options("fast", {"n_pairs": 300, "ndf_resolution": 16, "holdout": 0.1, **kw})
    return fit_btf(b, opts, tile=tile)[0]


def _assert_same(a, b, what):
    assert a.keys() == b.keys()
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=f"{what}: channel {k}")


def test_fit_is_the_same_for_every_tile_chunk_and_thread_count(btf12):
    ref = _fit(btf12, 12)
    for tile in (5, 8):
        _assert_same(_fit(btf12, tile), ref, f"tile {tile}")
    _assert_same(_fit(btf12, 12, chunk_texels=7), ref, "chunk_texels 7")
    _assert_same(_fit(btf12, 12, threads=1), ref, "threads 1")
    _assert_same(_fit(btf12, 5, threads=2), ref, "threads 2, tile 5")
    kw = dict(mode="luminance", model_selection="bic")  # the other per-texel paths
    _assert_same(_fit(btf12, 5, **kw), _fit(btf12, 12, **kw), "luminance + bic, tile 5")


@pytest.mark.slow
def test_terms_and_view_noise_fit_is_the_same_for_every_tile(btf12):
    kw = dict(terms="all", pair_weights="view_noise")
    ref = _fit(btf12, 12, **kw)
    _assert_same(_fit(btf12, 5, **kw), ref, "terms, tile 5")
    _assert_same(_fit(btf12, 8, threads=1, **kw), ref, "terms, tile 8, threads 1")


_CHILD = r"""
import json, sys
import numpy as np
from pilefit.btf import read_btf
b = read_btf(sys.argv[1])
_, _, v = b.pairs(0, 0, 6, 6, n_pairs=50, seed=2)
blk = b.block(1, 2, 3, 3)
print(json.dumps({"pairs": v.tobytes().hex(), "block": blk.tobytes().hex()}))
"""


@pytest.mark.slow
@pytest.mark.parametrize("env", [{"NUMBA_CPU_NAME": "generic"}, {"OPENBLAS_NUM_THREADS": "1"},
                                 {"OPENBLAS_NUM_THREADS": "2", "NUMBA_NUM_THREADS": "1"}])
def test_decode_is_the_same_under_another_cpu_target_and_thread_count(btf12, tmp_path, env):
    """The decode has no FMA and no reassociation: numba's generic target (SSE2 only) gives
    the host's values bit for bit, and so do other BLAS and numba thread counts."""
    # the host's kernels come from the run's cache (compiled for this CPU); another CPU target
    # compiles its own into a folder of its own, so nothing compiled for it is loaded elsewhere
    other_env = dict(os.environ, **env)
    if "NUMBA_CPU_NAME" in env:
        other_env["NUMBA_CACHE_DIR"] = str(tmp_path / "cache")
    host = subprocess.run([sys.executable, "-c", _CHILD, str(btf12.path)], capture_output=True, text=True, check=True)
    other = subprocess.run([sys.executable, "-c", _CHILD, str(btf12.path)], env=other_env,
                           capture_output=True, text=True, check=True)
    assert json.loads(other.stdout) == json.loads(host.stdout)
