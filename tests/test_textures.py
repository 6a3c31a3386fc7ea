"""EXR texture layout (SPEC 2): round trip, half channels, attributes, errors, channel names."""

import numpy as np
import OpenEXR
import pytest

from pilefit import model as M
from pilefit.textures import TextureError, channel_names, read_texture, write_texture


def make_params(h=5, w=7, seed=0):
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(h, w, 4))
    return {
        "kd": rng.uniform(size=(h, w, 3)).astype(np.float32),
        "ks": rng.uniform(size=(h, w, 3)).astype(np.float32),
        "basis": (q / np.linalg.norm(q, axis=-1, keepdims=True)).astype(np.float32),
        "sigma": rng.uniform(0.01, 1, size=(h, w, 2)).astype(np.float32),
        "psnr": rng.uniform(10, 40, size=(h, w)).astype(np.float32),
    }


def test_round_trip_exact_float32(tmp_path):
    p = make_params()
    p["stderr_angle"] = np.arange(5 * 7 * 3, dtype=np.float32).reshape(5, 7, 3)
    p["extra"] = np.arange(5 * 7 * 2, dtype=np.float32).reshape(5, 7, 2)
    path = tmp_path / "state.exr"
    write_texture(path, p)
    back = read_texture(path)
    for k, v in p.items():
        assert back[k].dtype == np.float32
        np.testing.assert_array_equal(back[k], v, err_msg=k)
    # rows stay top to bottom: row 0 of the array is row 0 of the image
    np.testing.assert_array_equal(back["psnr"][0], p["psnr"][0])
    assert not list(tmp_path.glob("*.tmp-*"))  # no temporary left behind


def test_groups_outside_the_layout_keep_colour_and_vector_order(tmp_path):
    # an alphabetical sort would read base.R .G .B back as B, G, R (the glTF export's params.exr)
    h, w = 3, 4
    chans = {f"base.{c}": np.full((h, w), v, np.float32) for c, v in zip("RGB", (0.1, 0.2, 0.3))}
    chans.update({f"normal.{c}": np.full((h, w), v, np.float32) for c, v in zip("pq", (0.5, -0.5))})
    chans.update({f"dir.{c}": np.full((h, w), v, np.float32) for c, v in zip("xyz", (1.0, 2.0, 3.0))})
    path = tmp_path / "params.exr"
    write_texture(path, chans, require=())
    back = read_texture(path, require=())
    np.testing.assert_array_equal(back["base"][0, 0], np.float32([0.1, 0.2, 0.3]))
    np.testing.assert_array_equal(back["normal"][0, 0], np.float32([0.5, -0.5]))
    np.testing.assert_array_equal(back["dir"][0, 0], np.float32([1.0, 2.0, 3.0]))


def test_half_channels_and_attributes(tmp_path):
    p = make_params(seed=1)
    path = tmp_path / "h.exr"
    write_texture(path, p, half=("kd", "ks"), attributes={"state": "top_left", "pilefit": "0.1"})
    back = read_texture(path)
    np.testing.assert_allclose(back["kd"], p["kd"], rtol=1e-3, atol=1e-4)
    assert not np.array_equal(back["kd"], p["kd"])  # really stored as half
    np.testing.assert_array_equal(back["basis"], p["basis"])
    assert back["_attributes"]["state"] == "top_left"
    with OpenEXR.File(str(path), separate_channels=True) as f:
        ch = f.channels()
        assert ch["kd.R"].pixels.dtype == np.float16
        assert ch["basis.w"].pixels.dtype == np.float32


def test_channel_names_seen_by_standard_readers(tmp_path):
    p = make_params(seed=2)
    path = tmp_path / "n.exr"
    write_texture(path, p)
    with OpenEXR.File(str(path), separate_channels=True) as f:
        chans = f.channels()
        names = set(chans)
        np.testing.assert_array_equal(chans["basis.z"].pixels, p["basis"][..., 2])
        np.testing.assert_array_equal(chans["sigma.y"].pixels, p["sigma"][..., 1])
        np.testing.assert_array_equal(chans["kd.G"].pixels, p["kd"][..., 1])
    assert names == {"kd.R", "kd.G", "kd.B", "ks.R", "ks.G", "ks.B", "basis.x", "basis.y", "basis.z",
                     "basis.w", "sigma.x", "sigma.y", "psnr"}
    # the grouped reading of the bindings also sees the right components
    with OpenEXR.File(str(path)) as f:
        kd = f.channels()["kd"].pixels
    assert kd.shape == (5, 7, 3)
    np.testing.assert_array_equal(kd, p["kd"])
    assert channel_names("stderr_angle", np.zeros((2, 2, 3))) == ["stderr_angle.t", "stderr_angle.b",
                                                                  "stderr_angle.n"]


def test_errors(tmp_path):
    with pytest.raises(TextureError, match="no such texture file"):
        read_texture(tmp_path / "missing.exr")
    bad = tmp_path / "bad.exr"
    bad.write_bytes(b"not an exr at all")
    with pytest.raises(TextureError, match="bad.exr"):
        read_texture(bad)
    p = make_params()
    q = dict(p)
    del q["psnr"]
    with pytest.raises(TextureError, match="missing parameters"):
        write_texture(tmp_path / "a.exr", q)
    q = dict(p)
    q["sigma"] = q["sigma"][:4]
    with pytest.raises(TextureError, match="size"):
        write_texture(tmp_path / "b.exr", q)
    q = dict(p)
    q["basis"] = q["basis"][..., :3]
    with pytest.raises(TextureError, match="components"):
        write_texture(tmp_path / "c.exr", q)
    q = dict(p)
    q["psnr"] = q["psnr"][0]
    with pytest.raises(TextureError):
        write_texture(tmp_path / "d.exr", q)
    assert not (tmp_path / "a.exr").exists() and not list(tmp_path.glob("*.tmp-*"))
    # an EXR lacking a required channel
    write_texture(tmp_path / "e.exr", {"psnr": p["psnr"]}, require=())
    with pytest.raises(TextureError, match="missing channels"):
        read_texture(tmp_path / "e.exr")


def test_texture_renders_the_same_brdf(tmp_path):
    """A float32 texture read back gives the BRDF of the parameters written (to float32 precision)."""
    p = make_params(seed=3)
    write_texture(tmp_path / "t.exr", p)
    back = read_texture(tmp_path / "t.exr")
    wi = np.array([0.3, 0.1, 0.9]) / np.linalg.norm([0.3, 0.1, 0.9])
    wo = np.array([-0.5, 0.2, 0.7]) / np.linalg.norm([-0.5, 0.2, 0.7])
    a = M.eval_brdf(wi, wo, p["basis"], p["sigma"], p["ks"], p["kd"])
    b = M.eval_brdf(wi, wo, back["basis"], back["sigma"], back["ks"], back["kd"])
    np.testing.assert_array_equal(a, b)


def _raw_channel_list(path):
    """Parse the header's ``channels`` (chlist) attribute directly from the bytes, as
    ``exrheader`` does: [(name, pixel_type)] in file order (0 uint, 1 half, 2 float)."""
    import struct

    data = path.read_bytes()
    assert struct.unpack("<i", data[:4])[0] == 20000630  # EXR magic number
    pos = 8
    while data[pos] != 0:
        end = data.index(b"\0", pos)
        name = data[pos:end].decode()
        tend = data.index(b"\0", end + 1)
        atype = data[end + 1:tend].decode()
        (size,) = struct.unpack("<i", data[tend + 1:tend + 5])
        value = data[tend + 5:tend + 5 + size]
        pos = tend + 5 + size
        if name == "channels":
            assert atype == "chlist"
            out, i = [], 0
            while value[i] != 0:
                e = value.index(b"\0", i)
                (ptype,) = struct.unpack("<i", value[e + 1:e + 5])
                out.append((value[i:e].decode(), ptype))
                i = e + 1 + 16
            return out
    raise AssertionError("no channels attribute")


def test_raw_header_channel_list_sorted_and_typed(tmp_path):
    """What exrheader / oiiotool read: names in the chlist, sorted as the format requires."""
    p = make_params(seed=4)
    path = tmp_path / "raw.exr"
    write_texture(path, p, half=("psnr",))
    chl = _raw_channel_list(path)
    names = [n for n, _ in chl]
    assert names == sorted(names)
    assert set(names) == {f"{k}.{c}" for k, cs in (("kd", "RGB"), ("ks", "RGB"), ("basis", "xyzw"),
                                                   ("sigma", "xy")) for c in cs} | {"psnr"}
    types = dict(chl)
    assert types["psnr"] == 1 and types["basis.x"] == 2


def test_atomic_path_renames_on_success_and_cleans_up_on_failure(tmp_path):
    import os
    import stat

    from pilefit.atomic import atomic_path

    target = tmp_path / "sub" / "out.png"
    with atomic_path(target) as tmp:
        assert tmp.suffix == ".png" and tmp.parent == target.parent
        tmp.write_text("done")
    assert target.read_text() == "done"
    mode = stat.S_IMODE(os.stat(target).st_mode)
    umask = os.umask(0)
    os.umask(umask)
    assert mode == 0o666 & ~umask  # ordinary permissions, not mkstemp's 0600
    failed = tmp_path / "failed.exr"
    try:
        with atomic_path(failed) as tmp:
            tmp.write_text("half")
            raise RuntimeError("writer died")
    except RuntimeError:
        pass
    assert not failed.exists()
    assert list(tmp_path.iterdir()) == [tmp_path / "sub"]
