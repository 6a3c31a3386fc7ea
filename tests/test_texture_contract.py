"""One texture contract through every entry point: canonical bases, header conventions, validation.

Every command that writes a texture writes the same canonical form (the unit axis nearest +z,
n.z >= 0, sx <= sy, tangents oriented within the state); ``pilefit fit`` post-processes by
default with the library function of the pipeline's ``postprocess`` rule; state textures are
validated when loaded; implausible texels are flagged, never reported as fitted.
"""

from __future__ import annotations

import json
from pathlib import Path

import jsonschema
import numpy as np
import pytest
import yaml

from pilefit.brush import demo_states, load_states
from pilefit.cli import main
from pilefit.fit.core import INVALID_REASONS, fit_pairs
from pilefit.fit.options import resolve_options
from pilefit.model import eval_brdf, matrix_to_quat, normalize, quat_to_matrix
from pilefit.post import canonical_form, is_canonical, postprocess_state, relabel_unit_axis
from pilefit.states import STATES, brushing_direction
from pilefit.textures import CONVENTIONS, TextureError, read_texture, write_texture

ROOT = Path(__file__).resolve().parents[1]


def _random_params(shape=(12, 10), seed=0):
    """Random bases (any axis may be the unit one) with random sigmas: a solver's raw output."""
    rng = np.random.default_rng(seed)
    q = normalize(rng.standard_normal(shape + (4,)))
    return {"basis": q, "sigma": np.exp(rng.uniform(-1.5, 1.5, shape + (2,))),
            "ks": rng.uniform(0.1, 1, shape + (3,)), "kd": rng.uniform(0, 0.3, shape + (3,))}


def _brdf(p, wi, wo):
    e = lambda a: np.asarray(a, dtype=np.float64)[..., None, :]  # noqa: E731
    return eval_brdf(wi, wo, e(p["basis"]), e(p["sigma"]), e(p["ks"]), e(p["kd"]))


def _pairs(shape, k=8, seed=1):
    rng = np.random.default_rng(seed)
    v = normalize(rng.standard_normal((2,) + shape + (k, 3)))
    v[..., 2] = np.abs(v[..., 2]) + 0.05
    return normalize(v[0]), normalize(v[1])


# --------------------------------------------------------------------------- canonical form


def test_relabelling_moves_the_unit_axis_nearest_z_and_keeps_the_brdf():
    p = _random_params()
    R = quat_to_matrix(p["basis"])
    R2, s2, k = relabel_unit_axis(R, p["sigma"], np.array([0.0, 0.0, 1.0]))
    assert set(np.unique(k)) == {0, 1, 2}  # all three labellings occur on random bases
    z = np.abs(R2[..., 2, :])
    assert np.all(z[..., 2] >= z[..., :2].max(-1) - 1e-12)
    np.testing.assert_allclose(np.linalg.det(R2), 1.0, atol=1e-12)  # cyclic: still proper
    q = dict(p, basis=matrix_to_quat(R2), sigma=s2)
    wi, wo = _pairs(R.shape[:2])
    np.testing.assert_allclose(_brdf(q, wi, wo), _brdf(p, wi, wo), rtol=1e-10)


def test_canonical_form_is_canonical_and_keeps_the_brdf():
    p = _random_params(seed=3)
    assert not is_canonical(p).all()
    c = canonical_form(p)
    assert is_canonical(c).all()
    assert np.all(c["sigma"][..., 0] <= c["sigma"][..., 1])
    assert np.all(quat_to_matrix(c["basis"])[..., 2, 2] >= 0)
    wi, wo = _pairs(p["basis"].shape[:2])
    np.testing.assert_allclose(_brdf(c, wi, wo), _brdf(p, wi, wo), rtol=1e-10)
    # idempotent, bit for bit
    c2 = canonical_form(c)
    np.testing.assert_array_equal(c2["basis"], c["basis"])
    np.testing.assert_array_equal(c2["sigma"], c["sigma"])


def test_postprocess_output_is_canonical_on_real_fits(alcantara_fits):
    from pilefit.btf.synth import fits_to_params

    for state, path in alcantara_fits.items():
        p = fits_to_params(path)
        out, rep = postprocess_state(p, brushing_direction(state))
        assert is_canonical(out).all(), state
        assert 0 < rep["relabelled"] < 0.2  # the published fits carry the unit on t or b at a few % of texels
        wi, wo = _pairs(p["kd"].shape[:2], k=3)
        np.testing.assert_allclose(_brdf(out, wi, wo), _brdf(p, wi, wo), rtol=2e-4, atol=1e-7)


# --------------------------------------------------------------------------- the EXR header


def test_header_records_layout_conventions_and_bases(tmp_path):
    p = canonical_form(_random_params())
    p["psnr"] = np.zeros(p["kd"].shape[:2])
    write_texture(tmp_path / "c.exr", p, bases="canonical")
    attrs = read_texture(tmp_path / "c.exr")["_attributes"]
    for k, v in CONVENTIONS.items():
        assert attrs[k] == v
    assert attrs["pilefit.bases"].startswith("canonical")
    raw = dict(_random_params(), psnr=p["psnr"])
    with pytest.raises(TextureError, match="not in the canonical form"):
        write_texture(tmp_path / "r.exr", raw, bases="canonical")
    assert not (tmp_path / "r.exr").exists()
    write_texture(tmp_path / "r.exr", raw, bases="raw")
    assert read_texture(tmp_path / "r.exr")["_attributes"]["pilefit.bases"].startswith("raw")


# --------------------------------------------------------------------------- pilefit fit / post


@pytest.fixture(scope="module")
def real_crop_btf(tmp_path_factory):
    """An 8 x 6 crop of the real top_left fits rendered to a DFMF file (clean eq. 5)."""
    path = ROOT.parent / "shared" / "data" / "alcantara-fits" / "top_left.npz"  # as tests/conftest.py
    if not path.is_file():
        pytest.skip(f"real fits not available at {path}")
    from pilefit.btf import CLEAN_EFFECTS
    from pilefit.btf.synth import fits_to_params, write_rendered_btf

    d = tmp_path_factory.mktemp("contract")
    truth = fits_to_params(path, crop=(40, 60, 8, 6))
    write_rendered_btf(d / "top_left.btf", truth, effects=CLEAN_EFFECTS, n_components=151 * 151)
    return d / "top_left.btf", truth


def _angle_deg(u, v):
    """Angle between unit vectors, not modulo sign (orientation counts), degrees."""
    return np.degrees(np.arctan2(np.linalg.norm(np.cross(u, v), axis=-1), np.sum(u * v, axis=-1)))


@pytest.mark.slow
def test_fit_command_writes_the_pipelines_canonical_tangents(real_crop_btf, tmp_path):
    btf, truth = real_crop_btf
    out = tmp_path / "fit.exr"
    assert main(["fit", str(btf), "-o", str(out), "--quiet"]) == 0
    tex = read_texture(out)
    attrs = tex.pop("_attributes")
    assert attrs["pilefit.bases"].startswith("canonical")
    assert json.loads(attrs["pilefit.post"])["state"] == "top_left"  # from the file name
    assert is_canonical(tex).all()
    # the truth through the same post-processing: stored tangents agree, orientation included
    ref, _ = postprocess_state(canonical_form(truth), brushing_direction("top_left"))
    t_fit = quat_to_matrix(tex["basis"].astype(np.float64))[..., :, 0]
    t_ref = quat_to_matrix(ref["basis"].astype(np.float64))[..., :, 0]
    ang = _angle_deg(t_fit, t_ref)
    # fit accuracy on this crop (balanced preset, clean data): measured 0.02 deg median; no
    # texel's tangent points the other way (the contract: oriented like the truth)
    assert np.median(ang) <= 0.05, np.median(ang)
    assert np.all(ang < 90) and np.mean(ang < 1.0) >= 0.95
    # the pipeline on the same file: the same textures to 0.01 deg
    import subprocess
    import sys

    cfg = tmp_path / "crop.yaml"
    cfg.write_text(yaml.safe_dump({
        "datasets": {"crop": {"btf": {"top_left": {"path": str(btf)}}}}, "states": ["top_left"],
        "outputs": ["textures"], "tile_size": 4}))
    snakemake = Path(sys.executable).parent / "snakemake"
    proc = subprocess.run([str(snakemake), "--snakefile", str(ROOT / "Snakefile"), "--directory", str(tmp_path),
                           "--configfile", str(cfg), "--cores", "2", "textures"],
                          capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    pipe = read_texture(tmp_path / "results" / "crop" / "svbrdf" / "top_left.exr")
    assert pipe["_attributes"]["pilefit.bases"].startswith("canonical")
    t_pipe = quat_to_matrix(pipe["basis"].astype(np.float64))[..., :, 0]
    assert np.max(_angle_deg(t_fit, t_pipe)) <= 0.01
    np.testing.assert_allclose(pipe["sigma"], tex["sigma"], rtol=1e-5)
    # --raw keeps the solver's bases and says so; pilefit post of it gives the same texture
    raw = tmp_path / "raw.exr"
    assert main(["fit", str(btf), "-o", str(raw), "--raw", "--quiet"]) == 0
    assert read_texture(raw)["_attributes"]["pilefit.bases"].startswith("raw")
    post_dir = tmp_path / "post"
    assert main(["post", str(raw), "--states", "top_left", "--no-align-states", "-o", str(post_dir)]) == 0
    back = read_texture(post_dir / "top_left.exr")
    # the same texture, up to the float32 storage of the raw bases in between
    np.testing.assert_allclose(back["basis"], tex["basis"], atol=3e-7)
    np.testing.assert_allclose(back["sigma"], tex["sigma"], rtol=1e-6)
    assert (post_dir / "top_left.json").is_file()


def test_post_command_aligns_states_like_the_library(tmp_path):
    from pilefit.post import postprocess_states

    states = demo_states((10, 12), seed=2)
    raw = {}
    for s, p in zip(STATES, states):
        p = dict(p, psnr=np.zeros((10, 12)))
        p["basis"] = p["basis"] * np.where(np.random.default_rng(0).random((10, 12, 1)) < 0.5, -1, 1)
        raw[s] = p
        write_texture(tmp_path / f"{s}.exr", p, bases="raw")
    out = tmp_path / "out"
    assert main(["post", *[str(tmp_path / f"{s}.exr") for s in STATES], "-o", str(out)]) == 0
    ref, _ = postprocess_states({s: read_texture(tmp_path / f"{s}.exr") for s in STATES},
                                {s: brushing_direction(s) for s in STATES})
    for s in STATES:
        back = read_texture(out / f"{s}.exr")
        assert back["_attributes"]["pilefit.bases"].startswith("canonical")
        np.testing.assert_array_equal(back["basis"], ref[s]["basis"].astype(np.float32))


def test_post_command_errors(tmp_path, capsys):
    p = dict(canonical_form(_random_params((4, 4))), psnr=np.zeros((4, 4)))
    write_texture(tmp_path / "fabric.exr", p)
    assert main(["post", str(tmp_path / "fabric.exr"), "-o", str(tmp_path / "o")]) == 2
    assert "not a state name" in capsys.readouterr().err
    write_texture(tmp_path / "top_left.exr", p)
    assert main(["post", str(tmp_path / "top_left.exr"), "-o", str(tmp_path)]) == 2
    assert "refusing to overwrite" in capsys.readouterr().err
    assert main(["post", str(tmp_path / "top_left.exr"), "-o", "/proc/pilefit-out"]) == 2
    assert "cannot write" in capsys.readouterr().err


@pytest.mark.parametrize("key, value, valid, message", [
    ("basis", np.nan, 0, "'basis' has NaN or Inf in 1 of 20 texels"),
    ("kd", -0.1, 0, "'kd' is negative in 1 of 20 texels"),
    ("basis", 1.5, 1, "'basis' is not a unit quaternion in 1 of 20 texels"),
    ("basis", 1.5, 0, None),  # an invalid texel may carry any non-zero quaternion
    ("basis", 0.0, 0, "'basis' is a zero quaternion in 1 of 20 texels"),
])
def test_post_command_checks_each_texture_once_naming_the_file(tmp_path, capsys, key, value, valid, message):
    """The contract on the valid texels, finite values and non-zero quaternions on all (the
    symmetries compute on every texel): one check (in postprocess_states) naming the file."""
    paths = []
    for i, (s, p) in enumerate(zip(STATES[:2], demo_states((4, 5), seed=3))):
        p = dict({k: np.array(v) for k, v in p.items()}, valid=np.ones((4, 5)))
        if i == 1:  # texel (2, 3) of the second texture: scaled (basis) or set (kd) by value
            p[key][2, 3] = p[key][2, 3] * value if key == "basis" else value
            p["valid"][2, 3] = valid
        write_texture(tmp_path / f"{s}.exr", p, bases="raw")
        paths.append(str(tmp_path / f"{s}.exr"))
    rc = main(["post", *paths, "-o", str(tmp_path / "out")])
    err = capsys.readouterr().err
    if message is None:
        assert rc == 0 and (tmp_path / "out" / f"{STATES[1]}.exr").is_file()
    else:
        assert rc == 2 and f"pilefit post: error: {paths[1]}: {message}" in err
        assert not list(tmp_path.glob("out/*.exr"))


# --------------------------------------------------------------------------- validation on load


def _write_states(d, states):
    d.mkdir(parents=True, exist_ok=True)
    for s, p in zip(STATES, states):
        write_texture(d / f"{s}.exr", dict(p, psnr=np.zeros(p["kd"].shape[:2])))


def test_brush_rejects_a_nan_quaternion_naming_the_file(tmp_path, capsys):
    states = demo_states((6, 6))
    states[3] = dict(states[3])
    states[3]["basis"] = states[3]["basis"].copy()
    states[3]["basis"][2, 2] = np.nan
    _write_states(tmp_path / "s", states)
    with pytest.raises(ValueError, match=r"bottom_right\.exr.*'basis' has NaN or Inf in 1 of 36 texels"):
        load_states([tmp_path / "s"])
    strokes = tmp_path / "k.json"
    strokes.write_text(json.dumps({"strokes": [{"points": [[0, 0], [5, 5]]}]}))
    out = tmp_path / "out.exr"
    assert main(["brush", str(tmp_path / "s"), "--strokes", str(strokes), "-o", str(out)]) == 2
    assert "bottom_right.exr" in capsys.readouterr().err and not out.exists()


def test_results_folder_with_datasets(tmp_path, capsys):
    res = tmp_path / "results"
    _write_states(res / "synthetic" / "svbrdf", demo_states((5, 7)))
    states, paths = load_states([res])  # one complete dataset: used
    assert paths[0] == res / "synthetic" / "svbrdf" / f"{STATES[0]}.exr"
    _write_states(res / "measured" / "svbrdf", demo_states((5, 7), seed=1))
    with pytest.raises(ValueError, match="several datasets.*measured, synthetic"):
        load_states([res])
    _, paths = load_states([res], dataset="measured")
    assert paths[0].parts[-3] == "measured"
    with pytest.raises(ValueError, match="'nope'.*complete: measured, synthetic"):
        load_states([res], dataset="nope")
    strokes = tmp_path / "k.json"
    strokes.write_text(json.dumps({"strokes": [{"points": [[0, 0], [4, 3]]}]}))
    out = tmp_path / "out.exr"
    assert main(["brush", str(res), "--dataset", "synthetic", "--strokes", str(strokes), "-o", str(out)]) == 0
    tex = read_texture(out, require=("basis", "sigma"))
    assert tex["_attributes"]["pilefit.bases"].startswith("canonical") and is_canonical(tex).all()


# --------------------------------------------------------------------------- implausible texels


def test_implausible_texels_are_invalid_with_a_reason():
    rng = np.random.default_rng(0)
    N, P = 5, 64
    wi, wo = _pairs((N,), k=P, seed=4)
    p = _random_params((N,), seed=5)
    vals = _brdf(p, wi, wo) * wi[..., 2:3]  # (N, P, 3)
    vals = vals + rng.normal(0, 1e-4, vals.shape)
    vals[1] *= 1e30          # near float32 overflow
    vals[2, 0, 0] = np.nan   # a non-finite value
    vals[3] = 0.0            # nothing measured
    for preset in ("fast", "balanced"):
        opts = resolve_options(preset, {"n_pairs": 0})
        init = {"basis": p["basis"], "sigma": p["sigma"]}
        out = fit_pairs(wi, wo, vals, init, opts)
        np.testing.assert_array_equal(out["invalid_reason"], [0, 4, 1, 2, 0])
        np.testing.assert_array_equal(out["valid"], [1, 0, 0, 0, 1])
        assert np.all(out["ks"][1] == 0) and out["psnr"][1] == 0  # the documented fallback
        assert np.all(np.isfinite(out["psnr"])) and np.all(out["psnr"][[0, 4]] > 20)
    assert set(INVALID_REASONS) == {0, 1, 2, 3, 4, 5}


# --------------------------------------------------------------------------- config


def test_schema_rejects_a_zero_brushing_direction():
    schema = yaml.safe_load((ROOT / "workflow" / "schemas" / "config.schema.yaml").read_text())
    entry = schema["definitions"]["btf_entry"] if "definitions" in schema else schema["$defs"]["btf_entry"]
    v = jsonschema.Draft202012Validator(entry)
    assert v.is_valid({"path": "a.btf", "direction": [1, 0]})
    assert v.is_valid({"path": "a.btf"})
    assert not v.is_valid({"path": "a.btf", "direction": [0, 0]})
    assert not v.is_valid({"path": "a.btf", "direction": [0.0, -0.0]})
