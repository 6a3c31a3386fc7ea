"""The DFMF writer and the synthesis block by block: same values as in memory, bounded memory,
lossless means lossless, all-zero data, full disks and truncated large files."""

import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from pilefit.btf import BTFError, dome1_directions, read_btf, write_btf, write_btf_factors
from pilefit.btf import dfmf_write
from pilefit.btf.synth import CLEAN_EFFECTS, DEFAULT_EFFECTS, synthesize_dataset, synthetic_params, \
    write_rendered_btf


def noisy_lowrank(H, W, L, V, rank=4, noise=0.02, seed=0):
    """Positive values: a rank-``rank`` part plus full-rank noise, (H, W, V, L, 3) float32."""
    rng = np.random.default_rng(seed)
    a = rng.random((H * W, rank, 3)) + 0.1
    b = rng.random((rank, V * L, 3))
    v = np.einsum("tkc,krc->trc", a, b) + noise * rng.random((H * W, V * L, 3))
    return v.reshape(H, W, V, L, 3).astype(np.float32)


def reference_rsvd(B, K, oversample, q, omega):
    """Halko, Martinsson & Tropp (2011) alg. 4.4 on a dense matrix with LAPACK QR and SVD:
    an oracle for the block-by-block writer (the same Gaussian test matrix ``omega``), each
    texel then projected on the pair basis found: ``B V_K V_K^T``."""
    B = B.astype(np.float64)
    Q = np.linalg.qr(B @ omega)[0]
    for _ in range(q):
        Q = np.linalg.qr(B @ np.linalg.qr(B.T @ Q)[0])[0]
    ub, s, vt = np.linalg.svd(Q.T @ B, full_matrices=False)
    return (B @ vt[:K].T) @ vt[:K]


def _blocks_of(v):
    calls = []

    def f(x0, y0, w, h):
        calls.append((x0, y0, w, h))
        return v[y0:y0 + h, x0:x0 + w]

    return f, calls


# --------------------------------------------------------------------------- same values


def test_blockwise_writer_matches_dense_oracle(tmp_path):
    """Rank K < full: the file written from 5 x 5 blocks (5 passes) holds the rank-K
    approximation of an independent dense randomised SVD with the same test matrix, and
    of the in-memory writer, to float32 rounding."""
    d = dome1_directions()[:20]
    H, W, K, seed = 13, 11, 6, 3
    v = noisy_lowrank(H, W, 20, 20, rank=5, noise=0.05)
    f, calls = _blocks_of(v)
    write_btf(tmp_path / "b.btf", f, d, d, n_components=K, width=W, height=H, block_size=5, seed=seed)
    write_btf(tmp_path / "a.btf", v, d, d, n_components=K, seed=seed)
    assert len(calls) == 5 * 9 and {c[2] for c in calls} == {5, 1}  # 3 + 2 q passes over 9 blocks
    got = read_btf(tmp_path / "b.btf").block(0, 0, W, H)
    dense = read_btf(tmp_path / "a.btf").block(0, 0, W, H)
    rng = np.random.default_rng(seed)
    ell = K + 10
    omegas = [rng.standard_normal((400, ell)) for _ in range(3)]
    scale = np.abs(v).max()
    for c in range(3):
        B = v[..., c].reshape(H * W, 400)
        ref = reference_rsvd(B, K, 10, 1, omegas[c])
        assert np.abs(got[..., c].reshape(H * W, 400) - ref).max() < 2e-5 * scale
    assert np.abs(got - dense).max() < 2e-6 * scale


def test_exactly_low_rank_and_full_rank_are_exact(tmp_path):
    d = dome1_directions()[:16]
    v = noisy_lowrank(9, 10, 16, 16, rank=3, noise=0.0, seed=1)
    f, _ = _blocks_of(v)
    write_btf(tmp_path / "r.btf", f, d, d, n_components=5, width=10, height=9, block_size=4)
    got = read_btf(tmp_path / "r.btf").block(0, 0, 10, 9)
    assert np.abs(got - v).max() < 2e-6 * np.abs(v).max()  # rank 3 <= K: no truncation error
    # lossless from blocks: every value is the float32 value itself
    monkey_max = dfmf_write.EXACT_SVD_MAX
    try:
        dfmf_write.EXACT_SVD_MAX = 0
        for hw in ((3, 4), (20, 30)):  # cols < rows (data in U) and cols > rows (data in SxV)
            w = noisy_lowrank(*hw, 16, 16, seed=2)
            g, _ = _blocks_of(w)
            write_btf(tmp_path / "l.btf", g, d, d, width=hw[1], height=hw[0], block_size=3)
            b = read_btf(tmp_path / "l.btf")
            assert b.components == [min(hw[0] * hw[1], 256)] * 3
            np.testing.assert_array_equal(b.block(0, 0, hw[1], hw[0]), w)
    finally:
        dfmf_write.EXACT_SVD_MAX = monkey_max


def test_blockwise_synthesis_matches_in_memory_synthesis(tmp_path):
    """The synthesis rendered and written block by block (``max_bytes=0``) against the
    in-memory path the pipeline uses for 64 x 64: same truth, same psnr, and BTF values
    equal to float32 rounding (lossy K = 12 and lossless)."""
    d = dome1_directions()[::4]
    for eff, tol in ((dict(DEFAULT_EFFECTS, compression=12), 1e-5), (CLEAN_EFFECTS, 0.0)):
        a = synthesize_dataset(tmp_path / "a", 40, 35, states=["top_left"], seed=2, effects=eff, directions=d)
        b = synthesize_dataset(tmp_path / "b", 40, 35, states=["top_left"], seed=2, effects=eff, directions=d,
                               max_bytes=0)
        va = read_btf(a["states"]["top_left"]["btf"]).block(0, 0, 40, 35)
        vb = read_btf(b["states"]["top_left"]["btf"]).block(0, 0, 40, 35)
        assert np.abs(vb - va).max() <= tol * np.abs(va).max()
        from pilefit.textures import read_texture

        ta = read_texture(a["states"]["top_left"]["truth"])
        tb = read_texture(b["states"]["top_left"]["truth"])
        for k in ("kd", "ks", "basis", "sigma", "psnr"):
            np.testing.assert_array_equal(ta[k], tb[k])


# --------------------------------------------------------------------------- defect: zeros, 1e30


@pytest.mark.parametrize("model", [0, 11])
def test_all_zero_data_is_written(tmp_path, model):
    d = dome1_directions()[:9]
    z = np.zeros((4, 5, 9, 9, 3), np.float32)
    blocks = [(x0, y0, z[y0:y0 + 2, x0:x0 + 5]) for y0 in (0, 2) for x0 in (0,)]
    cases = {"lossless": dict(values=z), "rank 3": dict(values=z, n_components=3),
             "callable": dict(values=lambda x0, y0, w, h: z[y0:y0 + h, x0:x0 + w], n_components=3,
                              width=5, height=4),
             "iterator": dict(values=iter(blocks), n_components=3, width=5, height=4)}
    for name, kw in cases.items():
        p = tmp_path / f"{name}.btf"
        write_btf(p, lights=d, views=d, colour_model=model, **kw)
        got = read_btf(p).block(0, 0, 5, 4)
        assert np.abs(got).max() < 1e-9, name  # model 11 stores log(1e-5): exp - 1e-5 ~ 0


@pytest.mark.parametrize("hw", [(4, 5), (6, 9)])  # cols < rows, cols > rows
def test_lossless_bright_texel_does_not_corrupt_neighbours(tmp_path, hw):
    """One texel at 1e30: lossless storage gives every texel back to float32 rounding of
    its own values (the SVD route had put errors of ~1e23 into the neighbours)."""
    H, W = hw
    d = dome1_directions()[:7]
    v = noisy_lowrank(H, W, 7, 7, seed=4)
    v[1, 2] *= 1e30
    for src in ("array", "callable"):
        kw = dict(values=v) if src == "array" else dict(values=_blocks_of(v)[0], width=W, height=H)
        write_btf(tmp_path / "b.btf", lights=d, views=d, **kw)
        got = read_btf(tmp_path / "b.btf").block(0, 0, W, H)
        rel = np.abs(got - v).max(axis=(2, 3, 4)) / np.abs(v).max(axis=(2, 3, 4))
        assert rel.max() < 1e-6, (src, rel.max())
    # ordinary data keep the exact SVD (ordered singular values, few components if rank-deficient)
    w = noisy_lowrank(H, W, 7, 7, rank=2, noise=0.0, seed=5)
    res = write_btf(tmp_path / "o.btf", w, d, d)
    assert len(res["singular_values"][0]) == 2
    assert np.all(np.diff(res["singular_values"][0]) <= 0)


# --------------------------------------------------------------------------- memory


_RSS_CHILD = textwrap.dedent("""
    import json, resource, sys
    import numpy as np
    from pilefit.btf import dome1_directions, write_btf
    from pilefit.btf.dfmf_write import write_memory
    H = W = int(sys.argv[2]); K = int(sys.argv[3])
    d = dome1_directions()[::3]
    rows = len(d) ** 2
    rng = np.random.default_rng(0)
    a = rng.random((H * W, 3, 3)).astype(np.float32)
    b = rng.random((3, rows, 3)).astype(np.float32)

    phase = np.arange(rows, dtype=np.float32) * np.float32(1.3)

    def values(x0, y0, w, h):  # lean: one float32 block and one (n, rows) temporary
        t = (np.arange(y0, y0 + h)[:, None] * W + np.arange(x0, x0 + w)).ravel()
        v = np.einsum("tkc,krc->trc", a[t], b)
        v += (np.float32(0.01) * np.sin(t[:, None].astype(np.float32) * np.float32(0.37) + phase))[..., None]
        return v.reshape(h, w, len(d), len(d), 3)

    values(0, 0, 2, 2)
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    write_btf(sys.argv[1], values, d, d, n_components=K, width=W, height=H, block_size=32)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    print(json.dumps({"growth": peak - before, "dense": H * W * rows * 12,
                      "estimate": write_memory(W, H, rows, K, block_texels=1024)}))
""")


@pytest.mark.slow
def test_blockwise_writer_memory_is_bounded(tmp_path):
    """A 160 x 160 x 51^2 BTF (0.8 GB dense) written from a callable: the peak RSS grows by
    a fraction of the dense size, and by no more than :func:`write_memory` estimates."""
    out = subprocess.run([sys.executable, "-c", _RSS_CHILD, str(tmp_path / "m.btf"), "160", "8"],
                         capture_output=True, text=True, timeout=600,
                         env=dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1"))
    assert out.returncode == 0, out.stderr
    r = json.loads(out.stdout.strip().splitlines()[-1])
    assert r["growth"] < 0.25 * r["dense"], r
    assert r["growth"] < r["estimate"], r
    assert read_btf(tmp_path / "m.btf").components == [5, 5, 5]  # numerical rank: 3 + 2 (the sine)


def test_memory_estimates_of_512():
    from pilefit.btf.synth import synth_memory

    d = dome1_directions()
    need, mode = synth_memory(512, 512, 151, 151, 64, views=d, parallax=0.5)
    assert mode == "blocks" and need < 4e9
    need64, mode64 = synth_memory(64, 64, 151, 151, 64, views=d, parallax=0.5)
    assert mode64 == "dense" and need64 < 4e9
    assert synth_memory(100000, 64, 151, 151, 64)[0] > 20e9  # refused by pilefit synth


# --------------------------------------------------------------------------- bad input at scale


def test_truncated_512_file_names_the_file(tmp_path):
    d = dome1_directions()[:25]
    rng = np.random.default_rng(0)
    factors = [(np.ones(1), rng.random((625, 1)), rng.random((512 * 512, 1))) for _ in range(3)]
    p = tmp_path / "big.btf"
    write_btf_factors(p, d, d, 512, 512, factors, scalar="half")
    data = p.read_bytes()
    assert read_btf(p).width == 512
    for cut in (len(data) - 1, len(data) // 2, len(data) // 5):
        q = tmp_path / f"cut{cut}.btf"
        q.write_bytes(data[:cut])
        with pytest.raises(BTFError, match="truncated|file length") as e:
            read_btf(q)
        assert str(q) in str(e.value)


def test_cli_refuses_empty_and_huge_sizes(tmp_path, capsys, monkeypatch):
    from pilefit.cli import main
    from pilefit import memory

    assert main(["synth", str(tmp_path / "z"), "--width", "0"]) == 2
    assert "--width: 0 is less than the minimum of 1" in capsys.readouterr().err
    assert main(["synth", str(tmp_path / "z"), "--height", "-3"]) == 2
    assert "--height: -3 is less than the minimum of 1" in capsys.readouterr().err
    monkeypatch.setattr(memory, "available_memory", lambda: 16e9)
    assert main(["synth", str(tmp_path / "z"), "--width", "60000"]) == 2
    err = capsys.readouterr().err
    assert "--width 60000" in err and "GB of memory" in err and "Traceback" not in err
    assert not (tmp_path / "z").exists() or not any((tmp_path / "z").iterdir())
    with pytest.raises(ValueError, match="width must be"):
        synthetic_params(0, 4)


def _mount_tmpfs(where, size="1M"):
    if os.geteuid() != 0:
        pytest.skip("mounting a tmpfs needs root")
    where.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(where)],
                       capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {r.stderr.strip()}")


def test_full_disk_gives_a_clear_error_and_no_partial_output(tmp_path, monkeypatch, capsys):
    disk = tmp_path / "disk"
    _mount_tmpfs(disk)
    try:
        d = dome1_directions()[::6]
        v = noisy_lowrank(24, 24, len(d), len(d))  # lossless 8.7 MB, K = 100: 1.5 MB
        with pytest.raises(BTFError, match="needs .* MB of disk space") as e:
            write_btf(disk / "a.btf", v, d, d)
        assert str(disk / "a.btf") in str(e.value)
        assert list(disk.iterdir()) == []
        # the space runs out while writing (the check is skipped): OSError naming the file,
        # from the streamed lossless writer and from the factor writer
        monkeypatch.setattr(dfmf_write, "check_free_space", lambda path, n: None)
        monkeypatch.setattr(dfmf_write, "EXACT_SVD_MAX", 0)
        for reserve in (True, False):  # space reserved first (posix_fallocate), or not
            if not reserve:
                monkeypatch.delattr(os, "posix_fallocate", raising=False)
            for kw in (dict(), dict(n_components=100)):
                with pytest.raises(OSError, match="No space left") as e:
                    write_btf(disk / "a.btf", v, d, d, **kw)
                assert str(disk / "a.btf") in str(e.value)
                assert list(disk.iterdir()) == []
        monkeypatch.undo()
        # the command line: one line, exit 2, nothing left
        from pilefit.cli import main

        assert main(["synth", str(disk / "ds"), "--width", "8", "--height", "8", "--states", "top_left"]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "disk space" in err
        assert not any(p.is_file() for p in disk.rglob("*"))
    finally:
        subprocess.run(["umount", str(disk)], check=False)


def test_write_rendered_btf_in_memory_equals_blocks_to_rounding(tmp_path):
    d = dome1_directions()[::5]
    p = synthetic_params(33, 20, "bottom_left", seed=4)
    eff = dict(DEFAULT_EFFECTS)
    a = write_rendered_btf(tmp_path / "a.btf", p, d, d, eff, seed=2, n_components=10)
    b = write_rendered_btf(tmp_path / "b.btf", p, d, d, eff, seed=2, n_components=10, max_bytes=0)
    np.testing.assert_array_equal(b["psnr"], a["psnr"])
    va = read_btf(tmp_path / "a.btf").block(0, 0, 33, 20)
    vb = read_btf(tmp_path / "b.btf").block(0, 0, 33, 20)
    assert np.abs(vb - va).max() < 1e-5 * np.abs(va).max()


# --------------------------------------------------------------------------- each block rendered once


@pytest.fixture
def roomy_disk(monkeypatch):
    """Plenty of free disk for the kept blocks, whatever the machine has (they are a few MB)."""
    import collections

    usage = collections.namedtuple("usage", "total used free")
    monkeypatch.setattr(dfmf_write.shutil, "disk_usage", lambda p: usage(1 << 40, 0, 1 << 40))


def _channel_major_blocks(v):
    """A callable like the renderer's: channel-major views, counting its calls."""
    calls = []

    def f(x0, y0, w, h):
        calls.append((x0, y0, w, h))
        cm = np.ascontiguousarray(np.moveaxis(v[y0:y0 + h, x0:x0 + w], -1, 0))
        return np.moveaxis(cm, 0, -1)

    return f, calls


@pytest.mark.parametrize("layout", ["channel_major", "plain"])
def test_kept_blocks_are_computed_once_and_give_the_same_file(tmp_path, layout, roomy_disk):
    """``keep_blocks``: the randomised SVD's 5 passes call the callable once per block (9, not
    45) and the file is the same bit for bit; the temporary file of the blocks has no name."""
    d = dome1_directions()[:20]
    H, W, K = 13, 11, 6
    v = noisy_lowrank(H, W, 20, 20, rank=5, noise=0.05)
    make = _channel_major_blocks if layout == "channel_major" else _blocks_of
    f, calls = make(v)
    write_btf(tmp_path / "a.btf", f, d, d, n_components=K, width=W, height=H, block_size=5, seed=3)
    assert len(calls) == 45
    g, kept_calls = make(v)
    res = write_btf(tmp_path / "out" / "b.btf", g, d, d, n_components=K, width=W, height=H, block_size=5,
                    seed=3, keep_blocks=True)
    assert len(kept_calls) == 9 and sorted(kept_calls) == sorted(set(calls))
    assert res["blocks"] == {"computed": 9, "kept": 9, "read": 36, "kept_bytes": v.nbytes}
    assert (tmp_path / "a.btf").read_bytes() == (tmp_path / "out" / "b.btf").read_bytes()
    assert [p.name for p in (tmp_path / "out").iterdir()] == ["b.btf"]


def test_kept_blocks_on_a_full_disk_are_computed_again(tmp_path, monkeypatch, roomy_disk):
    """The disk fills up while blocks are kept (the 4th write fails): the blocks kept so far
    are read back, the others computed on every pass; same file, nothing left behind."""
    d = dome1_directions()[:20]
    H, W, K = 13, 11, 6
    v = noisy_lowrank(H, W, 20, 20, rank=5, noise=0.05)
    f, calls = _channel_major_blocks(v)
    write_btf(tmp_path / "a.btf", f, d, d, n_components=K, width=W, height=H, block_size=5, seed=3)
    real, writes = os.pwrite, []

    def pwrite(fd, data, off):
        writes.append(off)
        if len(writes) == 4:
            raise OSError(28, "No space left on device")
        return real(fd, data, off)

    monkeypatch.setattr(dfmf_write.os, "pwrite", pwrite)
    g, kept_calls = _channel_major_blocks(v)
    res = write_btf(tmp_path / "out" / "b.btf", g, d, d, n_components=K, width=W, height=H, block_size=5,
                    seed=3, keep_blocks=True)
    monkeypatch.undo()
    assert res["blocks"]["kept"] == 3 and res["blocks"]["read"] == 12 and len(kept_calls) == 9 + 4 * 6
    assert (tmp_path / "a.btf").read_bytes() == (tmp_path / "out" / "b.btf").read_bytes()
    assert [p.name for p in (tmp_path / "out").iterdir()] == ["b.btf"]
    # no room at all beyond the output's reserve: nothing kept, every pass computes (as before)
    h, none_calls = _channel_major_blocks(v)
    monkeypatch.setattr(dfmf_write.KeptBlocks, "__init__",
                        lambda self, values, path, reserve, _i=dfmf_write.KeptBlocks.__init__:
                        _i(self, values, path, reserve=1 << 62))
    res = write_btf(tmp_path / "c.btf", h, d, d, n_components=K, width=W, height=H, block_size=5,
                    seed=3, keep_blocks=True)
    assert res["blocks"]["kept"] == 0 and len(none_calls) == 45
    assert (tmp_path / "a.btf").read_bytes() == (tmp_path / "c.btf").read_bytes()


def test_kept_blocks_error_leaves_nothing(tmp_path):
    """The callable fails on a later pass (all blocks kept by then: it is not called again) or
    on the first: the error reaches the caller, no output and no temporary file remain."""
    d = dome1_directions()[:20]
    v = noisy_lowrank(13, 11, 20, 20, rank=5, noise=0.05)
    n = [0]

    def f(x0, y0, w, h):
        n[0] += 1
        if n[0] == 5:
            raise RuntimeError("renderer failed")
        return v[y0:y0 + h, x0:x0 + w]

    out = tmp_path / "out"
    with pytest.raises(RuntimeError, match="renderer failed"):
        write_btf(out / "b.btf", f, d, d, n_components=6, width=11, height=13, block_size=5, keep_blocks=True)
    assert not out.exists() or list(out.iterdir()) == []


def test_synthesis_block_by_block_renders_each_block_once(tmp_path, monkeypatch, roomy_disk):
    """``write_rendered_btf`` block by block: one render per block with ``keep_blocks`` (the
    default) against five without, the same file bit for bit and the same psnr."""
    from pilefit.btf import synth

    d = dome1_directions()[::8]
    p = synthetic_params(20, 12, "bottom_left", seed=4)
    renders = []
    real = synth.render_btf_values

    def counted(*a, **k):
        renders.append(k.get("region"))
        return real(*a, **k)

    monkeypatch.setattr(synth, "render_btf_values", counted)
    monkeypatch.setattr(synth, "_BLOCK", 8)  # 3 x 2 blocks
    a = write_rendered_btf(tmp_path / "a.btf", p, d, d, DEFAULT_EFFECTS, seed=2, n_components=10, max_bytes=0,
                           keep_blocks=False)
    assert len(renders) == 5 * 6
    renders.clear()
    b = write_rendered_btf(tmp_path / "b.btf", p, d, d, DEFAULT_EFFECTS, seed=2, n_components=10, max_bytes=0)
    assert len(renders) == 6 and b["blocks"]["computed"] == 6 and b["blocks"]["read"] == 24
    np.testing.assert_array_equal(a["psnr"], b["psnr"])
    assert (tmp_path / "a.btf").read_bytes() == (tmp_path / "b.btf").read_bytes()
    assert sorted(q.name for q in tmp_path.iterdir()) == ["a.btf", "b.btf"]
