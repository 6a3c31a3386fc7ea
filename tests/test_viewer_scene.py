"""The viewer's meshes, OBJ reader and sky (pilefit.viewer.scene, no browser)."""

import numpy as np
import pytest

from pilefit.viewer import scene


def test_meshes_and_obj_reader(tmp_path):
    plane = scene.plane_mesh()
    np.testing.assert_allclose(plane["extent"], [2, 2])
    np.testing.assert_allclose(plane["tangents"] / np.linalg.norm(plane["tangents"], axis=1, keepdims=True),
                               np.tile([1.0, 0, 0], (4, 1)))
    cloth = scene.cloth_mesh(32)
    assert np.all(cloth["normals"][:, 2] > 0.3)  # a height field: normals point up
    # s grows with x, t toward -y (the texture's rows)
    P, st = cloth["positions"], cloth["st"]
    np.testing.assert_allclose(st[:, 0], (P[:, 0] + 1) / 2)
    np.testing.assert_allclose(st[:, 1], (1 - P[:, 1]) / 2)
    obj = tmp_path / "quad.obj"
    obj.write_text("# quad\nv 0 0 0\nv 2 0 0\nv 2 2 0\nv 0 2 0\nvt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nvn 0 0 1\n"
                   "f 1/1/1 2/2/1 3/3/1 4/4/1\n")
    m = scene.read_obj(obj)
    assert m["triangles"].shape == (2, 3)
    np.testing.assert_allclose(m["positions"][:, :2].min(0), [-1, -1])
    np.testing.assert_allclose(m["st"][:, 1], 1 - np.array([0, 0, 1, 1.0]))
    np.testing.assert_allclose(m["tangents"][:, 0] > 0, True)
    for text, msg in [("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", "no texture coordinate"),
                      ("v 0 0 0\nvt 0 0\nf 1/1 2/1 3/1\n", "out of range"),
                      ("v 0 0 zero\n", "cannot parse"),
                      ("# nothing\n", "not an OBJ mesh")]:
        obj.write_text(text)
        with pytest.raises(scene.MeshError, match=msg):
            scene.read_obj(obj)
    with pytest.raises(scene.MeshError, match="no such mesh file"):
        scene.read_obj(tmp_path / "none.obj")
    # the sky: the lit upper hemisphere plus a dark ground, as render.environment_samples sees it
    dirs, w = scene.sky_samples()
    assert len(dirs) <= 64 and np.all(w > 0)
    assert w[dirs[:, 2] > 0].sum() > 5 * w[dirs[:, 2] < 0].sum()
