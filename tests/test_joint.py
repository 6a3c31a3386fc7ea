"""``pilefit.fit.joint``: every texel against the file's coefficients of every rectified texel."""

import numpy as np
import pytest

from pilefit.btf import dome1_directions, read_btf
from pilefit.btf.synth import synthesize_dataset
from pilefit.diagnostics import parameter_errors
from pilefit.fit.joint import MAX_RELATIVE_RESIDUAL, FormationModel, JointError, jacobian_bytes, refine_jointly
from pilefit.rotations import matrix_to_quat, quat_to_matrix, so3_exp
from pilefit.textures import read_texture

MODEL = ("kd", "ks", "basis", "sigma")


@pytest.fixture(scope="module")
def pile(tmp_path_factory):
    """10 x 10 texels under a 0.25-1 texel pile height field, 1 % noise, K = 12 components written
    before any registration (the rows mix neighbouring surface texels view by view)."""
    d = tmp_path_factory.mktemp("joint")
    eff = {"noise": 0.01, "compression": 12, "height_field": {"amplitude": 1.0, "seed": 0}}
    res = synthesize_dataset(d, width=10, height=10, states=["center_right"], seed=0, effects=eff,
                             directions=dome1_directions()[::3])
    truth = read_texture(res["states"]["center_right"]["truth"])
    return read_btf(res["states"]["center_right"]["btf"]), {k: np.asarray(truth[k]) for k in MODEL + ("height",)}


def _perturbed(truth, seed=3):
    rng = np.random.default_rng(seed)
    H, W = truth["kd"].shape[:2]
    R = quat_to_matrix(truth["basis"].reshape(-1, 4)) @ so3_exp(rng.normal(0, 0.08, (H * W, 3)))
    return {"basis": matrix_to_quat(R).reshape(H, W, 4),
            "sigma": truth["sigma"] * np.exp(rng.normal(0, 0.15, truth["sigma"].shape)),
            "ks": truth["ks"] * np.exp(rng.normal(0, 0.2, truth["ks"].shape)),
            "kd": truth["kd"] * np.exp(rng.normal(0, 0.2, truth["kd"].shape))}


def _median_errors(p, truth):
    e = parameter_errors({k: p[k] for k in MODEL}, {k: truth[k] for k in MODEL})
    return np.median(e["normal_deg"]), np.median(e["tangent_deg"]), np.median(e["sigma_rel"])


def test_the_model_reproduces_the_file_at_the_truth(pile):
    """At the true parameters and height, the modelled coefficients are the file's to the noise
    (the writer keeps each texel's own projection); a flat height map instead is far off."""
    btf, truth = pile
    P = {k: truth[k].reshape(100, -1) for k in MODEL}
    m = FormationModel(btf, truth["height"])
    rel = np.linalg.norm(m.residual(m.per_view(P))) / np.linalg.norm(m.Z)
    flat = FormationModel(btf, np.zeros_like(truth["height"]))
    rel_flat = np.linalg.norm(flat.residual(flat.per_view(P))) / np.linalg.norm(flat.Z)
    assert rel < 0.01 and rel_flat > 5 * rel, (rel, rel_flat)
    # the blend and its adjoint are transposes of each other
    rng = np.random.default_rng(0)
    a, b = rng.standard_normal((100, m.V * m.K * m.C)), rng.standard_normal((100, m.K * m.C))
    np.testing.assert_allclose(np.sum(m.blend(a) * b), np.sum(a * m.blend_adjoint(b)), rtol=1e-10)


def test_the_height_derivative_is_the_hits_motion(pile):
    """The modelled coefficients' change for a small height change is the linearisation
    :meth:`FormationModel.height_product` (the hits move along the view's shift), and
    :meth:`FormationModel.height_adjoint` is its transpose."""
    btf, truth = pile
    P = {k: truth[k].reshape(100, -1) for k in MODEL}
    m = FormationModel(btf, truth["height"])
    q = m.per_view(P)
    a = m.height_slopes(q)
    rng = np.random.default_rng(1)
    dh = 1e-4 * rng.standard_normal(100)
    before = m.geometry()
    m.set_height(truth["height"] + dh.reshape(10, 10))
    moved = m.blend(q)
    m.restore(before)
    change = moved - m.blend(q)
    # measured 0.27 % at 1e-4 texel (1 % at 1e-3; at 1e-2 rays flip to another fibre)
    assert np.linalg.norm(change - m.height_product(a, dh)) < 0.02 * np.linalg.norm(change)
    r = rng.standard_normal(change.shape)
    g = rng.standard_normal(100)
    np.testing.assert_allclose(np.sum(m.height_product(a, g) * r), np.sum(g * m.height_adjoint(a, r)), rtol=1e-10)
    assert np.all(m.height_scales(a) > 0)


def test_joint_refinement_recovers_the_truth(pile):
    """From a start 5 degrees off, eight steps bring every median close to the truth, and the
    cost never rises; the same start fitted with a flat height map does not get there."""
    btf, truth = pile
    start = _perturbed(truth)
    n0, t0, s0 = _median_errors(start, truth)
    lines = []
    out, rep = refine_jointly(btf, truth["height"], start, iterations=8, progress=lines.append)
    n1, t1, s1 = _median_errors(out, truth)
    # measured 5.47 / 5.28 deg / 12.2 % -> 0.49 / 1.22 deg / 2.0 % (12 steps: 0.39 / 0.83 / 1.6 %)
    assert n0 > 3 and n1 < 0.15 * n0 and t1 < 0.3 * t0 and s1 < 0.25 * s0, (n0, t0, s0, n1, t1, s1)
    assert np.all(np.diff(rep["cost"]) <= 0) and rep["cost"][-1] < 0.05 * rep["cost"][0], rep["cost"]
    assert len(lines) == 8 and "joint step 1/8" in lines[0]
    assert out["basis"].shape == (10, 10, 4) and np.all(np.isfinite(out["sigma"])) and np.all(out["ks"] >= 0)
    np.testing.assert_allclose(np.linalg.norm(out["basis"], axis=-1), 1, atol=1e-9)
    flat, _ = refine_jointly(btf, np.zeros_like(truth["height"]), start, iterations=8)
    assert _median_errors(flat, truth)[0] > 2 * n1
    # zero steps: the start comes back unchanged
    same, rep0 = refine_jointly(btf, truth["height"], start, iterations=0)
    np.testing.assert_array_equal(same["sigma"], start["sigma"])
    assert len(rep0["cost"]) == 1 and rep0["accepted"] == []


def test_bad_input_is_named(pile, tmp_path):
    btf, truth = pile
    start = _perturbed(truth)
    with pytest.raises(JointError, match="height map"):
        refine_jointly(btf, truth["height"][:5], start)
    bad = np.array(truth["height"])
    bad[2, 3] = np.nan
    with pytest.raises(JointError, match="finite"):
        refine_jointly(btf, bad, start)
    with pytest.raises(JointError, match="finite"):
        refine_jointly(btf, truth["height"], dict(start, sigma=np.full_like(start["sigma"], np.inf)))
    with pytest.raises(JointError, match="missing ks"):
        refine_jointly(btf, truth["height"], {k: v for k, v in start.items() if k != "ks"})
    with pytest.raises(JointError, match="GiB"):
        refine_jointly(btf, truth["height"], start, max_jacobian_bytes=1000)
    with pytest.raises(JointError, match="iterations"):
        refine_jointly(btf, truth["height"], start, iterations=-1)
    with pytest.raises(JointError, match="nothing to refine"):
        refine_jointly(btf, truth["height"], start, fit_params=False)
    with pytest.raises(JointError, match="height_bounds"):
        refine_jointly(btf, truth["height"], start, fit_height=True, height_bounds=(2.0, 1.0))
    with pytest.raises(JointError, match="height_bounds"):
        refine_jointly(btf, truth["height"], start, fit_height=True, height_bounds=(0.0, np.inf))
    with pytest.raises(JointError, match="outside height_bounds"):
        refine_jointly(btf, truth["height"], start, fit_height=True, height_bounds=(0.5, 3.0))
    assert jacobian_bytes(32 * 32, 151, 151, 64) == 32 * 32 * 151 * 64 * 3 * 11 * 4


def test_refine_command_beats_the_fit_through_the_map(pile, tmp_path, capsys):
    """``pilefit fit --height`` then ``pilefit refine``: the refined texture is closer to the truth."""
    from pilefit.cli import main
    from pilefit.parallax import source_record
    from pilefit.textures import write_texture

    btf, truth = pile
    V = len(btf.views)
    rec = {f"pilefit.register.source_{k}": str(v) for k, v in source_record(btf.path).items()}
    hpath = tmp_path / "h.exr"
    write_texture(hpath, {"height": truth["height"].astype(np.float32)}, require=(),
                  attributes={**rec, "pilefit.register.view_offsets": " ".join(["0.0"] * (2 * V))})
    fit, out = tmp_path / "fit.exr", tmp_path / "refined.exr"
    assert main(["fit", str(btf.path), "-o", str(fit), "--height", str(hpath), "--preset", "fast", "--raw",
                 "--quiet"]) == 0
    capsys.readouterr()
    assert main(["refine", str(btf.path), "--fit", str(fit), "--height", str(hpath), "-o", str(out),
                 "--steps", "8", "--quiet"]) == 0
    line = capsys.readouterr().out
    assert "steps accepted" in line and "lower" in line, line
    before, after = read_texture(fit), read_texture(out)
    n0, t0, _ = _median_errors({k: before[k] for k in MODEL}, truth)
    n1, t1, _ = _median_errors({k: after[k] for k in MODEL}, truth)
    assert n1 < 0.6 * n0 and t1 < 0.8 * t0, (n0, t0, n1, t1)
    assert "pilefit.refine" in after["_attributes"] and after["psnr"].shape == (10, 10)
    # the output is never an input; a map with per-view offsets (whole-texel) is refused by name
    assert main(["refine", str(btf.path), "--fit", str(fit), "--height", str(hpath), "-o", str(fit)]) == 2
    assert "fit.exr" in capsys.readouterr().err
    shifted = tmp_path / "whole.exr"
    write_texture(shifted, {"height": np.full((10, 10), 0.5, np.float32)}, require=(),
                  attributes={**rec, "pilefit.register.view_offsets": " ".join(["1.0"] * (2 * V))})
    assert main(["refine", str(btf.path), "--fit", str(fit), "--height", str(shifted), "-o",
                 str(tmp_path / "x.exr")]) == 2
    err = capsys.readouterr().err
    assert "whole.exr" in err and "per-view offsets" in err and not (tmp_path / "x.exr").exists()


def test_refine_command_refuses_a_refinement_the_file_disowns(pile, tmp_path, capsys):
    """Through a height map 0.2 texel off (noise), the joint model fits a wrong image formation:
    the coefficient cost falls while the parameters leave the truth. Its residual stays far above
    what the right model leaves, and the command does not write the result unless forced."""
    from pilefit.cli import main
    from pilefit.parallax import source_record
    from pilefit.textures import write_texture

    btf, truth = pile
    V = len(btf.views)
    noisy = truth["height"] + np.random.default_rng(0).normal(0, 0.2, truth["height"].shape)
    start = _perturbed(truth)
    out, rep = refine_jointly(btf, noisy, start, iterations=8)
    assert _median_errors(out, truth)[0] > 2 * _median_errors(start, truth)[0]  # worse: 5.5 -> 15.9 deg
    _, rep_true = refine_jointly(btf, truth["height"], start, iterations=8)
    # measured 0.0026 (true height) against 0.100 (0.2 texel noise); 0.044 at 0.1 texel
    assert rep_true["relative_residual"][-1] < 0.3 * MAX_RELATIVE_RESIDUAL
    assert rep["relative_residual"][-1] > 2 * MAX_RELATIVE_RESIDUAL, rep["relative_residual"]
    assert np.all(np.diff(rep["relative_residual"]) <= 0)  # the cost still falls: it cannot judge
    rec = {f"pilefit.register.source_{k}": str(v) for k, v in source_record(btf.path).items()}
    hpath, fit = tmp_path / "noisy.exr", tmp_path / "start.exr"
    write_texture(hpath, {"height": noisy.astype(np.float32)}, require=(),
                  attributes={**rec, "pilefit.register.view_offsets": " ".join(["0.0"] * (2 * V))})
    write_texture(fit, {**start, "psnr": np.full((10, 10), 30.0, np.float32)})
    out_path = tmp_path / "refined.exr"
    args = ["refine", str(btf.path), "--fit", str(fit), "--height", str(hpath), "-o", str(out_path), "--steps", "8",
            "--quiet"]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "not written" in err and "relative residual" in err and "noisy.exr" in err and not out_path.exists(), err
    assert main(args + ["--force"]) == 0 and out_path.exists()
    assert "relative residual" in capsys.readouterr().out


def test_refine_command_refines_the_height_map(pile, tmp_path, capsys):
    """``pilefit refine --height-out``: from a height map 0.2 texel off (noise), the height and the
    parameters refined together. The map comes much closer to the true height and reads back as
    a register map; the parameters stay near the start, where through the noisy map alone they
    leave it (5.5 -> 15.5 deg)."""
    from pilefit.cli import main
    from pilefit.parallax import read_height_map, source_record
    from pilefit.textures import write_texture

    btf, truth = pile
    V = len(btf.views)
    noisy = truth["height"] + np.random.default_rng(0).normal(0, 0.2, truth["height"].shape)
    rec = {f"pilefit.register.source_{k}": str(v) for k, v in source_record(btf.path).items()}
    hpath, start, h2, out = tmp_path / "noisy.exr", tmp_path / "start.exr", tmp_path / "h2.exr", tmp_path / "r.exr"
    write_texture(hpath, {"height": noisy.astype(np.float32)}, require=(),
                  attributes={**rec, "pilefit.register.view_offsets": " ".join(["0.0"] * (2 * V))})
    p0 = _perturbed(truth)
    write_texture(start, {**p0, "psnr": np.full((10, 10), 30.0, np.float32)})
    assert main(["refine", str(btf.path), "--fit", str(start), "--height", str(hpath), "--height-out", str(h2),
                 "-o", str(out), "--height-steps", "0", "--steps", "12"]) == 0
    cap = capsys.readouterr()
    lines = cap.err.splitlines()
    assert "wrote" in cap.out and h2.exists() and out.exists()
    assert not any("height step" in ln for ln in lines) and any("joint step 12/12" in ln for ln in lines), lines
    refined, offsets, attrs = read_height_map(h2, btf)
    e0 = np.median(np.abs(noisy - truth["height"]))
    e1 = np.median(np.abs(refined - truth["height"]))
    # measured 0.127 -> 0.019 texel (noise seeds 1, 2: 0.007, 0.014; the truth's own spread is 0.19)
    assert e1 < 0.3 * e0, (e0, e1)
    assert np.all(offsets == 0) and "pilefit.refine" in attrs
    conf = read_texture(h2, require=("height", "confidence"))["confidence"]
    assert np.all((conf >= 0) & (conf <= 1)) and conf.max() == 1
    # the parameters: measured 5.47 / 5.28 deg at the start, 5.85 / 11.21 deg after the joint steps
    # (noise seeds 1, 2: 2.47 / 4.55, 3.75 / 8.68; through the true height 0.49 / 1.22), against
    # 15.47 / 25.7 deg refined through the noisy map, the height held
    noisy_fit, _ = refine_jointly(btf, noisy, p0, iterations=12)
    n0, _, _ = _median_errors(p0, truth)
    n1, t1, _ = _median_errors({k: read_texture(out)[k] for k in MODEL}, truth)
    n2, t2, _ = _median_errors(noisy_fit, truth)
    # (the joint steps with the height are chaotic in the last bits: a ray that grazes a fibre
    # flips with them, so an accept or reject may differ; a run of the suite gave 2.99 / 6.91 deg
    # where the same code gave 2.78 / 5.19 alone: the margins cover that spread)
    assert n1 < 0.5 * n2 and t1 < 0.7 * t2 and n1 < 1.5 * n0, (n0, n1, t1, n2, t2)
    # nothing to write, or the same file twice, is refused
    assert main(["refine", str(btf.path), "--fit", str(start), "--height", str(hpath)]) == 2
    assert "nothing to write" in capsys.readouterr().err
    assert main(["refine", str(btf.path), "--fit", str(start), "--height", str(hpath), "-o", str(tmp_path / "a.exr"),
                 "--height-out", str(tmp_path / "a.exr")]) == 2
    assert "different files" in capsys.readouterr().err
    assert main(["refine", str(btf.path), "--fit", str(start), "--height", str(hpath), "-o", str(tmp_path / "b.exr"),
                 "--height-steps", "5"]) == 2
    assert "need --height-out" in capsys.readouterr().err and not (tmp_path / "b.exr").exists()
