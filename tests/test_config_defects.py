"""Regression tests of user-reported defects in the config, the command-line knobs and the file checks.

Each test reproduces one report: a traceback or a late failure becomes a one-line error at
once (``pilefit CMD: error: ...``, exit 2; a config error when the workflow is parsed, naming
the key), a silently wrong result becomes a refusal or a correct value. The one test that runs
Snakemake and the one that interrupts a real synthesis are marked slow.
"""

from __future__ import annotations

import copy
import json
import os
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest
import yaml

from pilefit.brush import brush_states, demo_states, read_strokes, validate_strokes
from pilefit.brush.stretch import StrokeError
from pilefit.cli import main
from pilefit.fit import resolve_options
from pilefit.config_schema import ConfigError, check_section
from pilefit.workflow_config import load_config

ROOT = Path(__file__).resolve().parents[1]
SCHEMA = ROOT / "workflow" / "schemas" / "config.schema.yaml"
TINY = ROOT / "tests" / "data" / "tiny.yaml"


def _tiny(**changes):
    conf = yaml.safe_load(TINY.read_text())
    conf.update(copy.deepcopy(changes))
    return conf


def _config_error(conf):
    with pytest.raises(ConfigError) as exc:
        load_config(conf, SCHEMA)
    return str(exc.value)


def _one_line_error(capsys, argv, *words):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"pilefit {argv[0]}: error: "), err
    for w in words:
        assert w in err, (w, err)
    return err


# ----------------------------------------------------------------------- nlopt algorithm names


@pytest.mark.parametrize("name", ["opt", "__class__", "SUCCESS", "NUM_ALGORITHMS", "AUGLAG", "LD_NOPE"])
def test_solver_accepts_only_nlopt_algorithms(name):
    with pytest.raises(ValueError, match="solver"):
        resolve_options(None, {"solver": f"nlopt:{name}"})
    msg = _config_error(_tiny(fit={"solver": f"nlopt:{name}"}))
    assert "fit" in msg and "solver" in msg and name in msg
    assert resolve_options(None, {"solver": "nlopt:LN_BOBYQA"})["solver"] == "nlopt:LN_BOBYQA"
    from pilefit.fit.nlopt_solver import fit_nlopt

    with pytest.raises(ValueError, match="solver"):  # options that bypassed resolve_options
        fit_nlopt(*[np.zeros((0, 1, 3))] * 3, np.zeros((0, 11)), np.zeros(0, bool),
                  dict(resolve_options(None), solver=f"nlopt:{name}"))


def test_fit_command_refuses_a_bad_nlopt_name(capsys, tmp_path):
    _one_line_error(capsys, ["fit", str(tmp_path / "none.btf"), "-o", str(tmp_path / "o.exr"),
                             "--set", "solver=nlopt:__class__"], "solver", "__class__")


# ----------------------------------------------------------------------- the registration knobs


@pytest.mark.parametrize("item,key", [("window=inf", "window"), ("window=-1", "window"), ("window=nan", "window"),
                                      ("window=5e7", "window"), ("min_confidence=2", "min_confidence"),
                                      ("min_confidence=nan", "min_confidence"), ("min_gain=-1", "min_gain"),
                                      ("min_gain=nan", "min_gain"), ("view_search=1e9", "view_search"),
                                      ("z_step=1e-9", "z_step"), ("z_max=-5", "z_max"), ("max_tan=nan", "max_tan")])
def test_register_knobs_are_bounded_before_any_work(capsys, tmp_path, item, key):
    # the input does not exist: the knobs are refused before it is opened
    _one_line_error(capsys, ["register", str(tmp_path / "none.btf"), "-o", str(tmp_path / "h.exr"), "--set", item], key)


@pytest.mark.parametrize("knobs,key", [({"z_step": float("inf")}, "register.z_step"),
                                       ({"z_min": 2.0, "z_max": 1.0}, "register.z_max"),
                                       ({"max_tan": float("nan")}, "register.max_tan"),
                                       ({"z_step": 1e-9}, "register.z_step"),
                                       ({"window": 5e7}, "register.window")])
def test_register_config_is_checked_at_parse_time(knobs, key):
    assert key in _config_error(_tiny(register={"enabled": True, **knobs}))


def test_command_line_and_config_share_the_schema_bounds():
    schema = yaml.safe_load(SCHEMA.read_text())["properties"]["register"]["properties"]
    assert schema["window"]["maximum"] == 64
    with pytest.raises(ConfigError, match=r"register\.window: 65\.0 is greater than the maximum of 64"):
        check_section({"window": 65.0}, ("properties", "register"), "register")
    assert check_section({"window": 64.0}, ("properties", "register"), "register")["window"] == 64.0


# ----------------------------------------------------------------------- the synthetic seed and effects


def test_synth_seed_is_bounded(capsys, tmp_path):
    from pilefit.btf.synth import SEED_MAX, synthesize_dataset

    big = "100000000000000000000000"
    _one_line_error(capsys, ["synth", str(tmp_path / "out"), "--seed", big], "--seed", big)
    assert not (tmp_path / "out").exists()
    with pytest.raises(ValueError, match="seed"):
        synthesize_dataset(tmp_path / "lib", width=1, height=1, states=["top_left"], seed=10**23)
    syn = yaml.safe_load(SCHEMA.read_text())["definitions"]["dataset"]["properties"]["synthetic"]["properties"]
    assert syn["seed"]["maximum"] == SEED_MAX == 2**59 - 1
    msg = _config_error(_tiny(datasets={"synthetic": {"synthetic": {"width": 16, "height": 16, "seed": 10**23}}}))
    assert "datasets.synthetic.synthetic.seed" in msg


@pytest.mark.parametrize("argv,word", [(["--parallax", "1e300"], "--parallax"), (["--noise", "inf"], "--noise"),
                                       (["--width", "100000"], "--width")])
def test_synth_effects_are_bounded(capsys, tmp_path, argv, word):
    _one_line_error(capsys, ["synth", str(tmp_path / "out"), *argv], word)


def test_non_finite_effect_is_a_config_error():
    ds = {"synthetic": {"synthetic": {"width": 16, "height": 16, "effects": {"noise": float("inf")}}}}
    assert "datasets.synthetic.synthetic.effects.noise: inf is not a finite number" in _config_error(_tiny(datasets=ds))


def test_synth_interrupted_in_a_kernel_exits_130(monkeypatch, capsys, tmp_path):
    import pilefit.btf.synth as synth

    def interrupted(*a, **k):  # what a numba dispatcher raises when SIGINT arrives inside a kernel
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt as exc:
            raise SystemError("CPUDispatcher(_render_kernel) returned a result with an exception set") from exc

    monkeypatch.setattr(synth, "synthesize_dataset", interrupted)
    assert main(["synth", str(tmp_path / "out"), "--width", "2", "--height", "2", "--states", "top_left"]) == 130
    assert capsys.readouterr().err == "pilefit synth: interrupted\n"


@pytest.mark.slow  # one timed synthesis, then five interrupted: about 15-25 s
def test_ctrl_c_during_synth_rendering_exits_130(tmp_path):
    # the signal times are fractions of an uninterrupted run on this machine (start-up, then the
    # rendering kernels, one call each: the interrupt is seen when the call returns)
    argv = [sys.executable, "-m", "pilefit.cli", "synth", "--width", "32", "--height", "32", "--states", "top_left"]
    t0 = time.monotonic()
    subprocess.run(argv[:4] + [str(tmp_path / "timed")] + argv[4:], capture_output=True, check=True, timeout=300)
    took = time.monotonic() - t0
    hits = 0
    for attempt, frac in enumerate((0.55, 0.65, 0.75, 0.85, 0.95)):
        proc = subprocess.Popen(argv[:4] + [str(tmp_path / f"out{attempt}")] + argv[4:], stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True)
        time.sleep(frac * took)
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=120)
        if proc.returncode == 130:
            hits += 1
            assert "Traceback" not in err and err.strip().endswith("pilefit synth: interrupted"), err
        else:  # finished before the signal (a signal during the interpreter's exit kills it: -2)
            assert proc.returncode in (0, -signal.SIGINT) and '"seconds"' in out, (proc.returncode, err)
    assert hits >= 1, f"no interrupt landed inside the synthesis (uninterrupted run {took:.1f} s)"


# ----------------------------------------------------------------------- the config at parse time


def test_non_finite_numbers_in_the_config_are_named(tmp_path):
    btf = {s: {"path": str(tmp_path / f"{s}.btf"), "direction": [float("nan"), 1]} for s in ("center_left", "top_right")}
    msg = _config_error(_tiny(datasets={"measured": {"btf": btf}}))
    assert "datasets.measured.btf.center_left.direction.0: nan is not a finite number" in msg
    btf["center_left"]["direction"] = [1e308, 1e308]  # finite, but its norm is not
    assert "direction.0: 1e+308 is greater than the maximum" in _config_error(_tiny(datasets={"measured": {"btf": btf}}))
    msg = _config_error(_tiny(diagnostics={"render_pairs": [[[45, float("nan")], [0, 0]]]}))
    assert "diagnostics.render_pairs.0.0.1: nan is not a finite number" in msg


def test_tile_job_memory_is_checked_like_the_command_line():
    msg = _config_error(_tiny(fit={"ndf_resolution": 4096, "ndf_samples": 65536}))
    assert "needs ~" in msg and "fit.ndf_resolution=4096" in msg and "fit.ndf_samples=65536" in msg


def test_absurd_dataset_size_is_refused_before_the_tile_grid(monkeypatch):
    from pilefit import workflow_config

    def no_grid(*a, **k):
        raise AssertionError("the tile grid was built")

    monkeypatch.setattr(workflow_config, "tile_grid", no_grid)
    ds = {"synthetic": {"synthetic": {"width": 100000, "height": 100000}}}
    assert "maximum of 65536" in _config_error(_tiny(datasets=ds))
    ds = {"synthetic": {"synthetic": {"width": 60000, "height": 60000}}}
    msg = _config_error(_tiny(datasets=ds))
    assert "tile jobs" in msg and str(workflow_config.MAX_TILE_JOBS) in msg


def test_two_states_with_one_btf_file_are_refused(tmp_path):
    real = tmp_path / "a.btf"
    real.write_bytes(b"not read: the check comes first")
    (tmp_path / "link.btf").symlink_to(real)
    for other in (tmp_path / "link.btf", tmp_path / "sub" / ".." / "a.btf"):
        (tmp_path / "sub").mkdir(exist_ok=True)
        btf = {"center_left": {"path": str(real)}, "top_right": {"path": str(other)}}
        msg = _config_error(_tiny(datasets={"measured": {"btf": btf}}))
        assert "same file" in msg and "center_left" in msg and "top_right" in msg


@pytest.mark.slow  # Snakemake parses the workflow: about 10 s
def test_dry_run_fails_at_parse_time_naming_the_key(tmp_path):
    conf = _tiny(fit={"solver": "nlopt:opt"}, register={"enabled": True, "z_step": float("inf")})
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(conf))
    snakemake = Path(sys.executable).parent / "snakemake"
    proc = subprocess.run([str(snakemake), "--snakefile", str(ROOT / "Snakefile"), "--directory", str(tmp_path),
                           "--configfile", str(path), "-n", "--cores", "1"], capture_output=True, text=True, timeout=300)
    out = proc.stdout + proc.stderr
    assert proc.returncode != 0 and "register.z_step: inf is not a finite number" in out, out
    assert "Traceback" not in out and "Job stats" not in out, out


# ----------------------------------------------------------------------- stroke files


@pytest.mark.parametrize("doc,field", [
    ({"radius": "5"}, "'radius'"), ({"radius": True}, "'radius'"),
    ({"strokes": [{"points": [[True, False], [1, 2]]}]}, "stroke 0: point 0 x"),
    ({"initial_state": True}, "'initial_state'"),
    ({"radius": int("9" * 400)}, "'radius'"),
    ({"strokes": [{"points": [[1, 2], [int("9" * 400), 2]]}]}, "stroke 0: point 1 x"),
    ({"strokes": [{"points": [[1, 2], [3, 4]], "radius": "2"}]}, "stroke 0: 'radius'"),
    ({"edit": {"kd_tint": [1e308, 1, 1]}}, "'edit.kd_tint'[0]"),
    ({"edit": {"smoothness": 1e-320}}, "'edit.smoothness'"),
])
def test_stroke_files_with_wrong_types_name_the_field(tmp_path, doc, field):
    path = tmp_path / "strokes.json"
    path.write_text(json.dumps(doc))
    with pytest.raises(StrokeError) as exc:
        read_strokes(path)
    assert str(exc.value).startswith(f"{path}: ") and field in str(exc.value), str(exc.value)


def test_stroke_file_size_is_bounded(tmp_path):
    from pilefit.brush.strokes import MAX_FILE_BYTES

    path = tmp_path / "big.json"
    path.write_text('{"strokes": []}' + " " * MAX_FILE_BYTES)
    with pytest.raises(StrokeError, match="big.json: a stroke file is at most 64 MiB"):
        read_strokes(path)


def test_brush_refuses_edits_that_do_not_store_as_a_texture():
    states = demo_states((4, 4))
    states[0]["kd"] = states[0]["kd"] * 1e38  # in range as float64, times the tint beyond float32
    with pytest.raises(StrokeError, match="kd.*NaN or Inf"):
        brush_states(states, {"edit": {"kd_tint": [1000, 1, 1]}})
    params, _ = brush_states(demo_states((4, 4)), validate_strokes({"edit": {"smoothness": 0.5}}))
    assert np.all(np.asarray(params["sigma"], np.float32) > 0)


# ----------------------------------------------------------------------- post-processing keeps the errors with their axes


def _texel_params(R, sigma):
    from pilefit.model import matrix_to_quat

    q = matrix_to_quat(np.asarray(R, dtype=np.float64))
    return {"basis": np.tile(q, (1, 2, 1)), "sigma": np.tile(np.asarray(sigma, float), (1, 2, 1)),
            "kd": np.full((1, 2, 3), 0.1), "ks": np.full((1, 2, 3), 0.5), "valid": np.ones((1, 2)),
            "stderr_sigma": np.tile([0.08, 0.03], (1, 2, 1)), "stderr_angle": np.tile([0.1, 0.2, 0.3], (1, 2, 1))}


def test_sorted_sigma_carries_its_standard_error():
    from pilefit.post import postprocess_state, sort_basis

    p = _texel_params(np.eye(3), [0.8, 0.3])  # sx > sy: swapped
    for out in (sort_basis(p), postprocess_state(p)[0]):
        assert np.allclose(out["sigma"], [0.3, 0.8])
        assert np.allclose(out["stderr_sigma"], [0.03, 0.08])  # the error follows its axis
        assert np.allclose(out["stderr_angle"], [0.2, 0.1, 0.3])


def test_relabelled_unit_axis_propagates_or_marks_the_error():
    from pilefit.post import canonical_form

    # t along +z: the relabelling [b n t] makes t the unit axis; sigma -> (sy / sx, 1 / sx)
    R = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])  # columns t = z, b = x, n = y
    p = _texel_params(R, [0.5, 0.4])
    out = canonical_form(p)
    s = np.sort([0.4 / 0.5, 1 / 0.5])
    assert np.allclose(out["sigma"][0, 0], s)
    e = out["stderr_sigma"][0, 0]
    # the reciprocal 1 / sx: stderr(sx) / sx^2; the ratio sy / sx: NaN (no covariance stored)
    assert np.isnan(e[0 if s[0] == 0.4 / 0.5 else 1]) and np.isclose(np.nanmax(e), 0.08 / 0.5 ** 2)
    assert sorted(out["stderr_angle"][0, 0]) == pytest.approx([0.1, 0.2, 0.3])


# ----------------------------------------------------------------------- height maps belong to their BTF


@pytest.fixture(scope="module")
def two_btfs(tmp_path_factory):
    from pilefit.btf import dome1_directions, read_btf
    from pilefit.btf.synth import synthesize_dataset

    d = tmp_path_factory.mktemp("height_source")
    out = []
    for seed in (0, 1):
        res = synthesize_dataset(d / str(seed), width=8, height=8, states=["center_right"], seed=seed,
                                 effects={"noise": 0.01, "parallax": 1.0}, directions=dome1_directions()[::4])
        out.append(read_btf(res["states"]["center_right"]["btf"]))
    return d, out


def test_height_map_records_and_checks_its_source(two_btfs):
    from pilefit.parallax import write_height_map
    from pilefit.parallax import read_height_map
    from pilefit.parallax import RegistrationError
    from pilefit.textures import read_texture

    d, (a, b) = two_btfs
    path = d / "a.exr"
    write_height_map(a, path)
    attrs = read_texture(path, require=("height",))["_attributes"]
    assert attrs["pilefit.register.source_size"] == str(os.stat(a.path).st_size)
    assert len(attrs["pilefit.register.source_sha256"]) == 64
    read_height_map(path, a)  # its own BTF
    with pytest.raises(RegistrationError, match="estimated from another BTF"):
        read_height_map(path, b)


def _map(path, h, offsets, attrs=None):
    from pilefit.textures import write_texture

    a = {"pilefit.register.view_offsets": " ".join(repr(float(v)) for v in np.ravel(offsets))}
    a.update(attrs or {})
    write_texture(path, {"height": np.asarray(h, np.float32)}, attributes=a, require=())
    return path


def test_absurd_or_unrecorded_height_maps(two_btfs):
    from pilefit.parallax import HeightMapWarning, read_height_map
    from pilefit.parallax import RegistrationError

    d, (a, _) = two_btfs
    V = len(a.views)
    with pytest.warns(HeightMapWarning, match="does not record its source"):
        read_height_map(_map(d / "old.exr", np.zeros((8, 8)), np.zeros((V, 2))), a)
    with pytest.raises(RegistrationError, match="a height of 1e\\+06 texels"):
        read_height_map(_map(d / "tall.exr", np.full((8, 8), 1e6), np.zeros((V, 2))), a)
    with pytest.raises(RegistrationError, match="view offset"):
        read_height_map(_map(d / "far.exr", np.zeros((8, 8)), np.full((V, 2), 50.0)), a)
    with pytest.raises(RegistrationError, match="does not match"):
        read_height_map(_map(d / "small.exr", np.zeros((4, 4)), np.zeros((V, 2))), a)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        read_height_map(d / "old.exr")  # without a BTF: read as it is


# ----------------------------------------------------------------------- a fit without valid texels says so


def test_fit_without_valid_texels_is_reported():
    from pilefit.fit.validity import validity_warning

    params = {"valid": np.zeros((16, 16)), "invalid_reason": np.full((16, 16), 4.0)}
    msg = validity_warning(params, "huge.btf")
    assert "huge.btf: 0 of 256 texels valid" in msg and "256 implausible value" in msg
    assert validity_warning({"valid": np.ones((4, 4))}, "fine.btf") is None


def test_fit_command_warns_when_no_texel_is_valid(capsys, tmp_path):
    """A BTF of absurd values (1e30) fits with exit 0 but says that no texel is valid, and why."""
    from pilefit.btf.dfmf_write import write_btf
    from pilefit.btf.directions import dome1_directions

    d = dome1_directions()[::40]
    vals = np.full((3, 4, len(d), len(d), 3), 1e30, np.float32)
    write_btf(tmp_path / "huge.btf", vals, d, d, n_components=2)
    out = tmp_path / "huge.exr"
    assert main(["fit", str(tmp_path / "huge.btf"), "-o", str(out), "--preset", "fast", "--raw", "--quiet"]) == 0
    err = capsys.readouterr().err
    assert "huge.btf: 0 of 12 texels valid" in err and "implausible value" in err


def test_deferred_interrupt_holds_ctrl_c_until_the_block_ends():
    """A SIGINT inside the block is held (the block finishes) and raised right after it."""
    from pilefit.interrupt import deferred_interrupt

    # Python's handler, as in a terminal: a test run started in the background inherits SIGINT
    # ignored, and deferred_interrupt then (rightly) raises nothing
    before = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        done = []
        with pytest.raises(KeyboardInterrupt):
            with deferred_interrupt():
                os.kill(os.getpid(), signal.SIGINT)
                time.sleep(0.05)  # the handler runs here: held, not raised
                done.append(True)
        assert done == [True]
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
        # ignored: held and dropped, the block still runs to its end
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        with deferred_interrupt():
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.05)
            done.append(True)
        assert done == [True, True] and signal.getsignal(signal.SIGINT) == signal.SIG_IGN
    finally:
        signal.signal(signal.SIGINT, before)
