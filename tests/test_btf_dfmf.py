"""Bonn DFMF reader and writer (SPEC 3): round trips, an independent decoder, bad files, fuzzing."""

import math
import struct

import numpy as np
import pytest

from pilefit.btf import BTFError, dome1_directions, read_btf, to_brdf, write_btf
from tests.fuzzing import read_corrupted

# --------------------------------------------------------------------------- helpers

def small_dirs():
    """25 directions: the first three Dome 1 rings plus six of the fourth (a small, valid set)."""
    return dome1_directions()[:25]


def smooth_values(H, W, L, V, seed=0, hdr=False):
    """Positive BTF-like values: a low-rank smooth part plus a little full-rank texture."""
    rng = np.random.default_rng(seed)
    a = rng.random((H, W, 1, 1, 3)) + 0.2
    b = rng.random((1, 1, V, L, 3)) + 0.1
    c = 0.05 * rng.random((H, W, V, L, 3))
    v = a * b + c
    if hdr:
        v = v * np.exp(4 * rng.random((1, 1, V, L, 1)))  # highlights well above 1: never clamped
    return v.astype(np.float32)


def spec_decode(path):
    """A DFMF decoder written straight from SPEC 3, sharing no code with pilefit.btf.

    Returns (lights (L, 3), views (V, 3), width, height, values (H, W, V, L, 3) float64, cosine flag).
    """
    data = open(path, "rb").read()
    pos = 0

    def take(fmt):
        nonlocal pos
        out = struct.unpack_from("<" + fmt, data, pos)
        pos += struct.calcsize("<" + fmt)
        return out

    assert data[:9] == b"!DFMF08FC"
    pos = 9
    rot = data[9:10] == b"R"
    pos += 1 if rot else 0
    start = pos
    size, version = take("II")
    pos += 240
    take("f3f")
    cos_flag = take("I")[0] if version > 1 else 0
    if version > 2:
        n = take("I")[0]
        pos += n
    n_ch = 3
    if version > 3:
        n_ch = take("I")[0]
        for _ in range(n_ch):
            n = take("I")[0]
            pos += n
    assert pos - start == size
    n_views = take("I")[0]
    views, lights = [], None
    for _ in range(n_views):
        views.append(take("2f"))
        nl = take("I")[0]
        ll = [take("2f") for _ in range(nl)]
        lights = lights or ll
    W, H = take("II")
    if rot:
        nrot = take("I")[0]
        pos = pos + 36 * nrot
    K, model = take("Ii")
    take("3f")
    take("9f")
    chans = []
    for _ in range(n_ch):
        scalar = take("B")[0]
        k, rows, cols = take("III")
        dt = {2: "<f2", 4: "<f4", 8: "<f8"}[scalar]
        s = np.frombuffer(data, dt, k, pos)
        pos += k * scalar
        U = np.frombuffer(data, dt, rows * k, pos).reshape(rows, k).astype(np.float64)
        pos += rows * k * scalar
        SxV = np.frombuffer(data, dt, cols * k, pos).reshape(cols, k).astype(np.float64)
        pos += cols * k * scalar
        chans.append(SxV @ U.T)  # (cols = y W + x, rows = v L + l)
        del s
    assert pos == len(data)
    L = len(lights)
    c = np.stack(chans, -1).reshape(H, W, n_views, L, n_ch)
    if model == 11:
        e = np.exp(c[..., 0])
        Y = e - 1e-5
        U_ = c[..., 1] * e  # btflib's (Y + 1e-5); SPEC writes c1 Y (differs by 1e-5 c1)
        V_ = c[..., 2] * e
        c = np.stack([Y + 1.13983 * V_, Y - 0.39465 * U_ - 0.5806 * V_, Y + 2.03211 * U_], -1)
    sph = lambda a: np.array([[math.sin(t) * math.cos(p), math.sin(t) * math.sin(p), math.cos(t)]
                              for t, p in a])  # noqa: E731
    return sph(lights), sph(views), W, H, c, cos_flag


# --------------------------------------------------------------------------- round trips


@pytest.mark.parametrize("model", [0, 11])
@pytest.mark.parametrize("scalar,tol", [("half", 3e-3), ("float", 2e-6), ("double", 2e-6)])
def test_round_trip_full_rank(tmp_path, model, scalar, tol):
    d = small_dirs()
    v = smooth_values(5, 7, len(d), len(d), hdr=True)
    p = tmp_path / "a.btf"
    write_btf(p, v, d, d, colour_model=model, scalar=scalar)
    b = read_btf(p)
    assert (b.width, b.height, b.n_channels, b.colour_model) == (7, 5, 3, model)
    assert b.scalar_size == {"half": 2, "float": 4, "double": 8}[scalar]
    np.testing.assert_allclose(b.lights, d, atol=1e-6)
    np.testing.assert_allclose(b.views, d, atol=1e-6)
    got = b.block(0, 0, 7, 5)
    assert got.dtype == np.float32 and got.shape == (5, 7, 25, 25, 3)
    err = np.abs(got - v) / np.abs(v).max()
    assert err.max() < tol
    assert got.max() > 10  # HDR kept: nothing clamped to [0, 1]
    # the independent decoder agrees with the reader
    l2, v2, W, H, ref, cos_flag = spec_decode(p)
    assert (W, H, cos_flag) == (7, 5, 0)
    np.testing.assert_allclose(l2, b.lights, atol=1e-12)
    np.testing.assert_allclose(got, ref, rtol=1e-4, atol=1e-5 * np.abs(ref).max())


def test_truncated_svd_is_near_optimal(tmp_path):
    """Randomised SVD error within a few percent of the Eckart-Young optimum for the same K."""
    d = small_dirs()
    v = smooth_values(12, 10, 25, 25, seed=3)
    v = v + 0.02 * np.random.default_rng(5).random(v.shape).astype(np.float32)
    K = 8
    p = tmp_path / "k.btf"
    write_btf(p, v, d, d, n_components=K, power_iterations=2)
    b = read_btf(p)
    assert b.components == [K, K, K]
    got = b.block(0, 0, 10, 12)
    for c in range(3):
        B = v[..., c].reshape(120, 625).astype(np.float64)
        lam = np.sort(np.linalg.eigvalsh(B @ B.T))[::-1]  # squared singular values
        best = np.sqrt(np.sum(np.clip(lam[K:], 0, None)))
        err = np.linalg.norm(got[..., c].reshape(120, 625) - B)
        assert err <= 1.05 * best + 1e-4 * np.linalg.norm(B)
    # the independent decoder reads the truncated file too
    ref = spec_decode(p)[4]
    np.testing.assert_allclose(got, ref, rtol=1e-4, atol=1e-6)


def test_truncated_texels_keep_their_own_values(tmp_path):
    """Each texel's coefficients are its own values projected on the file's pair basis (B U U^T),
    as an exact truncated SVD's are: no texel's values leak into another's. The range finder's
    own coefficients (Q Q^T B U) mix them: in a texture that is half one BRDF, half another,
    a texel of one half would carry the other half's values."""
    d = small_dirs()
    v = smooth_values(12, 10, 25, 25, seed=3)
    v = v + 0.05 * np.random.default_rng(5).random(v.shape).astype(np.float32)  # full rank
    K = 6
    p = tmp_path / "k.btf"
    write_btf(p, v, d, d, n_components=K, power_iterations=0, oversample=2)
    b = read_btf(p)
    got = b.block(0, 0, 10, 12)
    U = b._u32().astype(np.float64)
    for c in range(3):
        B = v[..., c].reshape(120, 625).astype(np.float64)
        Uc = U[c][:, :K]
        np.testing.assert_allclose(Uc.T @ Uc, np.eye(K), atol=1e-5)
        np.testing.assert_allclose(got[..., c].reshape(120, 625), (B @ Uc) @ Uc.T, rtol=0,
                                   atol=2e-5 * np.abs(B).max())
        # the closest texel-by-texel approximation with that basis: a perturbed coefficient
        # vector of any texel is farther from the texel's values
        e0 = np.linalg.norm(got[..., c].reshape(120, 625) - B, axis=1)
        e1 = np.linalg.norm((B @ Uc + 1e-3 * np.abs(B).max()) @ Uc.T - B, axis=1)
        assert np.all(e0 <= e1 + 1e-6)


def test_callable_and_iterator_values(tmp_path):
    d = small_dirs()
    v = smooth_values(9, 11, 25, 25, seed=7)
    calls = []

    def f(x0, y0, w, h):
        calls.append((x0, y0, w, h))
        return v[y0:y0 + h, x0:x0 + w]

    write_btf(tmp_path / "a.btf", v, d, d, n_components=6, seed=1)
    write_btf(tmp_path / "c.btf", f, d, d, n_components=6, width=11, height=9, block_size=4, seed=1)
    assert len(calls) > 9 and max(c[2] for c in calls) == 4
    a = read_btf(tmp_path / "a.btf").block(0, 0, 11, 9)
    c = read_btf(tmp_path / "c.btf").block(0, 0, 11, 9)
    np.testing.assert_allclose(c, a, rtol=1e-4, atol=1e-5)  # same algorithm, same seed
    # one pass over an iterator: less accurate, still close to the data
    blocks = ((x0, y0, v[y0:y0 + 3, x0:x0 + 4]) for y0 in range(0, 9, 3) for x0 in range(0, 11, 4))
    write_btf(tmp_path / "i.btf", blocks, d, d, n_components=6, width=11, height=9)
    i = read_btf(tmp_path / "i.btf").block(0, 0, 11, 9)
    rel = np.linalg.norm(i - v) / np.linalg.norm(v)
    best = np.linalg.norm(a - v) / np.linalg.norm(v)
    assert rel < 3 * best + 1e-3
    # incomplete coverage is an error
    with pytest.raises(BTFError, match="cover"):
        write_btf(tmp_path / "j.btf", iter([(0, 0, v[:3, :4])]), d, d, n_components=2, width=11, height=9)
    assert not (tmp_path / "j.btf").exists()


def test_decoders_agree_and_pairs_are_seeded_by_texel(tmp_path):
    d = small_dirs()
    v = smooth_values(8, 9, 25, 25, seed=2)
    p = tmp_path / "a.btf"
    write_btf(p, v, d, d, cosine_divided=False)
    b = read_btf(p)
    full = b.block(0, 0, 9, 8)
    np.testing.assert_allclose(b.block(3, 2, 4, 5), full[2:7, 3:7], rtol=1e-6)
    np.testing.assert_allclose(b.image(4, 11), full[:, :, 4, 11], rtol=1e-5, atol=1e-7)
    wi, wo, val = b.pairs(2, 1, 5, 6, n_pairs=50, seed=9)
    assert wi.shape == wo.shape == (6, 5, 50, 3) and val.shape == (6, 5, 50, 3)
    wi2, wo2, val2 = b.pairs(0, 0, 9, 8, n_pairs=50, seed=9)
    np.testing.assert_array_equal(val, val2[1:7, 2:7])  # independent of the tile
    np.testing.assert_array_equal(wi, wi2[1:7, 2:7])
    assert not np.array_equal(b.pairs(2, 1, 5, 6, 50, seed=10)[2], val)
    # the pairs are the values of the block at those directions
    rows = b.pair_indices(4, 3, 50, 9)
    assert len(set(rows)) == 50
    np.testing.assert_allclose(val[2, 2], full[3, 4].reshape(-1, 3)[rows], rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(wi[2, 2], b.lights[rows % 25], atol=1e-6)
    np.testing.assert_allclose(wo[2, 2], b.views[rows // 25], atol=1e-6)
    # all pairs, in the fixed order v L + l
    wi, wo, val = b.pairs(0, 0, 2, 2, n_pairs=None)
    np.testing.assert_allclose(val, full[:2, :2].reshape(2, 2, 625, 3), rtol=1e-5, atol=1e-7)
    # f from f cos_i: divided by the light's cosine, 0 below the horizon
    f = b.block(0, 0, 2, 2, brdf=True)
    np.testing.assert_allclose(f * b.lights[:, 2][None, None, None, :, None], full[:2, :2], rtol=1e-5)
    assert to_brdf(np.ones((1, 3)), np.array([[1.0, 0, -0.1]]), False).max() == 0
    with pytest.raises(ValueError):
        b.block(5, 0, 5, 1)


def test_rotations_cosine_flag_and_header(tmp_path):
    d = small_dirs()
    v = smooth_values(2, 3, 25, 25)
    rot = np.stack([np.eye(3), np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1.0]])])
    p = tmp_path / "r.btf"
    write_btf(p, v, d, d, cosine_divided=True, rotations=rot,
              metadata={"measurement_setup": "dome", "xml": "<a/>", "ppmm": 12.5})
    b = read_btf(p)
    np.testing.assert_allclose(b.rotations, rot)
    assert b.cosine_divided and b.signature == "!DFMF08FCR"
    info = b.info()
    assert info["measurement_setup"] == "dome" and info["xml"] == "<a/>" and info["ppmm"] == 12.5
    assert info["n_lights"] == info["n_views"] == 25 and info["cosine_flag"] == 1
    f = b.block(0, 0, 3, 2, brdf=True)
    np.testing.assert_array_equal(f, b.block(0, 0, 3, 2))  # already f


def test_cli_info(tmp_path, capsys):
    import json

    from pilefit.cli import main

    d = small_dirs()
    write_btf(tmp_path / "a.btf", smooth_values(2, 2, 25, 25), d, d, n_components=3)
    assert main(["info", str(tmp_path / "a.btf")]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["width"] == 2 and info["n_components"] == 3 and info["colour_model"] == 0
    assert main(["info", str(tmp_path / "missing.btf")]) == 2
    assert "missing.btf" in capsys.readouterr().err


# --------------------------------------------------------------------------- bad files


@pytest.fixture(scope="module")
def good_file(tmp_path_factory):
    d = small_dirs()[:7]
    p = tmp_path_factory.mktemp("good") / "g.btf"
    write_btf(p, smooth_values(3, 4, 7, 7), d, d, n_components=2, rotations=np.eye(3)[None])
    return p, p.read_bytes()


def _section_offsets(data):
    """Offsets where each section of the layout starts (computed from the layout, not the reader)."""
    pos = 10
    offs = {"signature": 1, "header": pos}
    size = struct.unpack_from("<I", data, pos)[0]
    pos += size
    offs["views"] = pos
    nv = struct.unpack_from("<I", data, pos)[0]
    pos += 4
    for _ in range(nv):
        nl = struct.unpack_from("<I", data, pos + 8)[0]
        pos += 12 + 8 * nl
    offs["size"] = pos
    pos += 8
    offs["rotations"] = pos
    pos += 4 + 36 * struct.unpack_from("<I", data, pos)[0]
    offs["dfmf header"] = pos
    pos += 4 + 4 + 12 + 36
    offs["channel 0"] = pos
    offs["channel 0 data"] = pos + 13
    return offs


def _write(tmp_path, name, data):
    p = tmp_path / name
    p.write_bytes(data)
    return p


def test_missing_empty_signature(tmp_path, good_file):
    with pytest.raises(BTFError, match="no such"):
        read_btf(tmp_path / "nope.btf")
    with pytest.raises(BTFError, match="empty"):
        read_btf(_write(tmp_path, "e.btf", b""))
    with pytest.raises(BTFError, match="signature"):
        read_btf(_write(tmp_path, "s.btf", b"!PVF06FC" + good_file[1][9:]))
    with pytest.raises(BTFError, match="signature"):
        read_btf(_write(tmp_path, "t.btf", b"GIF89a"))
    with pytest.raises(BTFError, match="regular file"):
        read_btf(tmp_path)


def test_truncated_at_every_section(tmp_path, good_file):
    path, data = good_file
    offs = _section_offsets(data)
    cuts = sorted(set(list(offs.values()) + [o + 3 for o in offs.values()] + [len(data) - 1, len(data) - 100]))
    for cut in cuts:
        p = _write(tmp_path, f"c{cut}.btf", data[:cut])
        with pytest.raises(BTFError) as e:
            read_btf(p)
        assert str(p) in str(e.value)
        assert any(w in str(e.value) for w in ("truncated", "signature", "length", "empty")), str(e.value)


def test_header_size_and_count_mismatch(tmp_path, good_file):
    path, data = good_file
    offs = _section_offsets(data)
    b = bytearray(data)
    struct.pack_into("<I", b, offs["header"], struct.unpack_from("<I", data, offs["header"])[0] + 4)
    with pytest.raises(BTFError, match="header size mismatch"):
        read_btf(_write(tmp_path, "h.btf", bytes(b)))
    # K larger than the file holds
    b = bytearray(data)
    struct.pack_into("<I", b, offs["channel 0"] + 1, 10 ** 9)
    with pytest.raises(BTFError, match="file length"):
        read_btf(_write(tmp_path, "k.btf", bytes(b)))
    # rows that do not match lights x views
    b = bytearray(data)
    struct.pack_into("<I", b, offs["channel 0"] + 5, 48)
    with pytest.raises(BTFError, match="rows"):
        read_btf(_write(tmp_path, "r.btf", bytes(b)))
    # width x height not matching the columns
    b = bytearray(data)
    struct.pack_into("<I", b, offs["size"], 5)
    with pytest.raises(BTFError, match="columns"):
        read_btf(_write(tmp_path, "w.btf", bytes(b)))
    # trailing bytes
    with pytest.raises(BTFError, match="trailing"):
        read_btf(_write(tmp_path, "x.btf", data + b"\0" * 8))
    # huge view count: caught before any loop or allocation
    b = bytearray(data)
    struct.pack_into("<I", b, offs["views"], 2 ** 32 - 1)
    with pytest.raises(BTFError, match="truncated"):
        read_btf(_write(tmp_path, "v.btf", bytes(b)))
    # scalar size not 2, 4, 8
    b = bytearray(data)
    b[offs["channel 0"]] = 3
    with pytest.raises(BTFError, match="scalar size"):
        read_btf(_write(tmp_path, "z.btf", bytes(b)))


def test_nan_inf_and_disagreeing_views(tmp_path, good_file):
    path, data = good_file
    offs = _section_offsets(data)
    for bad in (np.nan, np.inf):
        b = bytearray(data)
        struct.pack_into("<f", b, offs["channel 0 data"] + 4 * 3, bad)  # inside U
        with pytest.raises(BTFError, match="NaN or Inf"):
            read_btf(_write(tmp_path, "n.btf", bytes(b)))
    b = bytearray(data)
    struct.pack_into("<f", b, offs["views"] + 4, np.nan)  # a view theta
    with pytest.raises(BTFError, match="NaN or Inf"):
        read_btf(_write(tmp_path, "nv.btf", bytes(b)))
    # the second view lists a different light direction
    b = bytearray(data)
    nl = struct.unpack_from("<I", data, offs["views"] + 12)[0]
    second = offs["views"] + 4 + 12 + 8 * nl
    struct.pack_into("<f", b, second + 12, 0.123)
    with pytest.raises(BTFError, match="disagrees"):
        read_btf(_write(tmp_path, "d.btf", bytes(b)))
    # NaN values are refused by the writer, and nothing is left behind
    d = small_dirs()[:7]
    v = smooth_values(2, 2, 7, 7)
    v[0, 0, 0, 0, 0] = np.nan
    with pytest.raises(BTFError, match="NaN"):
        write_btf(tmp_path / "w.btf", v, d, d)
    assert not any(tmp_path.glob("w.btf*"))


def test_fuzz_truncated_and_bit_flipped(tmp_path, good_file):
    """Random truncations and bit flips: either a valid BTF or a BTFError, never anything else."""
    path, data = good_file
    outcomes = {"ok": 0, "error": 0}
    for _, btf in read_corrupted(tmp_path / "f.btf", data, read_btf, BTFError, 300, seed=12345, flip_bits=True):
        if btf is None:
            outcomes["error"] += 1
            continue
        try:
            blk = btf.block(0, 0, btf.width, btf.height)
            assert np.all(np.isfinite(blk))
        except BTFError:
            pass
        btf.close()
        outcomes["ok"] += 1
    assert outcomes["error"] > 100 and outcomes["ok"] > 10


def test_fmf_variant(tmp_path):
    """An FMF06FC file (one matrix, rows = channel-fastest C L V) built by hand from the layout."""
    d = small_dirs()[:7]
    L = V = 7
    W, H, K = 3, 2, 4
    rng = np.random.default_rng(8)
    U = rng.random((3 * L * V, K)).astype("<f4")
    SxV = rng.random((W * H, K)).astype("<f4")
    good = tmp_path / "g.btf"
    write_btf(good, smooth_values(H, W, L, V), d, d, rotations=None)
    data = good.read_bytes()
    head_end = _section_offsets(data)["dfmf header"]
    body = data[10:head_end]  # common header, directions, size, rotation count
    fmf = (b"!FMF06FCR" + body + struct.pack("<IBIII", K, 4, K, 3 * L * V, W * H)
           + np.ones(K, "<f4").tobytes() + U.tobytes() + SxV.tobytes())
    p = _write(tmp_path, "f.btf", fmf)
    b = read_btf(p)
    assert b.format == "FMF" and b.components == [K]
    ref = (SxV.astype(np.float64) @ U.T.astype(np.float64)).reshape(H, W, V, L, 3)
    np.testing.assert_allclose(b.block(0, 0, W, H), ref, rtol=1e-5)
    np.testing.assert_allclose(b.image(3, 5), ref[:, :, 3, 5], rtol=1e-5)
    wi, wo, val = b.pairs(0, 0, W, H, n_pairs=10, seed=0)
    rows = b.pair_indices(1, 1, 10, 0)
    np.testing.assert_allclose(val[1, 1], ref[1, 1].reshape(-1, 3)[rows], rtol=1e-5)
    with pytest.raises(BTFError, match="truncated|length"):
        read_btf(_write(tmp_path, "t.btf", fmf[:-5]))


@pytest.mark.parametrize("hw", [(2, 3), (6, 9)])  # cols < rows and cols > rows (25 lights x 1 view)
def test_lossless_without_svd(tmp_path, monkeypatch, hw):
    import pilefit.btf.dfmf_write as dfmf

    monkeypatch.setattr(dfmf, "EXACT_SVD_MAX", 2)  # force the trivial exact factorisation
    d = small_dirs()
    H, W = hw
    v = smooth_values(H, W, 25, 1, hdr=True)
    write_btf(tmp_path / "l.btf", v, d, d[:1])
    b = read_btf(tmp_path / "l.btf")
    assert b.components == [min(H * W, 25)] * 3
    np.testing.assert_allclose(b.block(0, 0, W, H), v, rtol=1e-6)
    np.testing.assert_allclose(spec_decode(tmp_path / "l.btf")[4], v, rtol=1e-6)

