"""``pilefit register`` and ``pilefit fit --height``: the registration of one file from the command line."""

import numpy as np
import pytest

from pilefit.btf import dome1_directions
from pilefit.btf.synth import synthesize_dataset
from pilefit.btf.synth_render import DEFAULT_EFFECTS
from pilefit.cli import main
from pilefit.commands.registration import KNOBS, parse_knobs
from pilefit.diagnostics import parameter_errors
from pilefit.textures import read_texture


@pytest.fixture(scope="module")
def shifted_btf(tmp_path_factory):
    d = tmp_path_factory.mktemp("cli_register")
    res = synthesize_dataset(d / "data", width=12, height=12, states=["center_right"], seed=0,
                             effects=dict(DEFAULT_EFFECTS, compression=None), directions=dome1_directions()[::2])
    return d, res["states"]["center_right"]["btf"]


def test_register_then_fit_through_the_height_map(shifted_btf, capsys):
    d, btf = shifted_btf
    h = d / "h.exr"
    assert main(["register", str(btf), "-o", str(h)]) == 0
    out = capsys.readouterr().out
    assert "model whole-texel" in out and str(h) in out
    tex = read_texture(h, require=("height",))
    assert tex["height"].shape == (12, 12) and tex["_attributes"]["pilefit.register.model"] == "whole-texel"
    # the fit through the map beats the fit of the file as it is (so --height is read and used)
    truth = read_texture(d / "data" / "truth" / "center_right.exr")
    err = {}
    for name, extra in (("registered", ["--height", str(h)]), ("as is", ["--no-register"])):
        t = d / f"t_{name[:2]}.exr"
        assert main(["fit", str(btf), "-o", str(t), "--preset", "fast", "--region", "4", "4", "4", "4", "--quiet"]
                    + extra) == 0
        fit = read_texture(t)
        assert np.all(np.isfinite(fit["sigma"])) and np.all(np.isfinite(fit["basis"]))
        if name == "registered":
            assert fit["_attributes"]["pilefit.height"] == str(h)
        crop = {k: truth[k][4:8, 4:8] for k in ("basis", "sigma", "ks", "kd")}
        e = parameter_errors({k: fit[k][4:8, 4:8] if fit[k].shape[0] == 12 else fit[k] for k in crop}, crop)
        err[name] = (np.median(e["normal_deg"]), np.median(e["tangent_deg"]))
    (n1, t1), (n0, t0) = err["registered"], err["as is"]
    assert n1 < 0.5 * n0 and t1 < 0.6 * t0, err
    assert main(["register", str(btf), "-o", str(btf)]) == 2  # the output is never an input
    assert "center_right.btf" in capsys.readouterr().err


def test_bad_knobs_and_maps_are_messages(shifted_btf, tmp_path, capsys):
    d, btf = shifted_btf
    assert parse_knobs(["z_step=0.2"]) == dict(KNOBS, z_step=0.2)
    assert main(["register", str(btf), "-o", str(tmp_path / "h.exr"), "--set", "zstep=1"]) == 2
    assert "zstep" in capsys.readouterr().err
    assert main(["register", str(btf), "-o", str(tmp_path / "h.exr"), "--set", "z_step=fine"]) == 2
    assert "not a number" in capsys.readouterr().err
    assert main(["register", str(btf), "-o", str(tmp_path / "h.exr"), "--set", "z_step=0"]) == 2
    assert "z_step" in capsys.readouterr().err
    assert main(["register", str(btf), "-o", str(tmp_path / "h.exr"), "--set", "smoothness=-1"]) == 2
    assert "smoothness" in capsys.readouterr().err
    assert main(["fit", str(btf), "-o", str(tmp_path / "t.exr"), "--height", str(tmp_path / "none.exr")]) == 2
    assert "none.exr" in capsys.readouterr().err
