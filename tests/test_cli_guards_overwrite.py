"""Issue 12, command-line defect 1: an output equal to an input (in any spelling) is refused
before any work, the input untouched."""

import json
import os
from pathlib import Path

import numpy as np
import pytest

from pilefit.cli import main
from pilefit.commands._guards import GuardError, refuse_overwrite
from tests.cli_support import one_line_error, snapshot, write_states


def test_refuse_overwrite_every_spelling(tmp_path):
    src = tmp_path / "in.dat"
    src.write_bytes(b"data")
    (tmp_path / "sub").mkdir()
    os.link(src, tmp_path / "hard.dat")
    os.symlink(src, tmp_path / "sym.dat")
    spellings = [src, tmp_path / "sub" / ".." / "in.dat", tmp_path / "nosuch" / ".." / "in.dat",
                 tmp_path / "hard.dat", tmp_path / "sym.dat", Path(os.path.relpath(src))]
    for out in spellings:
        with pytest.raises(GuardError, match="refusing to overwrite"):
            refuse_overwrite(out, [None, src])
    refuse_overwrite(tmp_path / "other.dat", [src, None])  # a new file: fine
    (tmp_path / "copy.dat").write_bytes(b"data")  # same content, different file: fine
    refuse_overwrite(tmp_path / "copy.dat", [src])
    # a folder output replaced as a whole must not hold an input
    with pytest.raises(GuardError, match="holds the input"):
        refuse_overwrite(tmp_path, [src], folder=True)
    refuse_overwrite(tmp_path / "sub", [src], folder=True)


def test_fit_output_equal_to_input_is_refused_before_reading(tmp_path, capsys):
    # the input is not even a BTF: the refusal comes before any work
    src = tmp_path / "in.btf"
    src.write_bytes(b"not a BTF at all")
    before = snapshot(src)
    os.link(src, tmp_path / "hard.btf")
    os.symlink(src, tmp_path / "sym.btf")
    (tmp_path / "x").mkdir()
    for out in (src, tmp_path / "x" / ".." / "in.btf", tmp_path / "hard.btf", tmp_path / "sym.btf"):
        assert main(["fit", str(src), "-o", str(out), "--quiet"]) == 2
        assert "refusing to overwrite" in one_line_error(capsys, "fit")
    assert snapshot(src) == before


def test_render_output_equal_to_any_input(tmp_path, texture, small_btf, capsys):
    env = tmp_path / "env.npy"
    np.save(env, np.ones((4, 8, 3)))
    keep = {p: snapshot(p) for p in (texture, small_btf, env)}
    os.symlink(texture, tmp_path / "link.exr")
    cases = [([str(texture), "-o", str(texture)], texture),
             ([str(texture), "-o", str(tmp_path / "link.exr")], texture),
             ([str(texture), "-o", str(small_btf), "--btf", str(small_btf)], small_btf),
             ([str(texture), "-o", str(env), "--geometry", "sphere", "--size", "8",
               "--environment", str(env)], env),
             ([str(texture), "-o", str(tmp_path / "m.vtk"), "--geometry", "mesh", "--mesh",
               str(tmp_path / "." / "m.vtk")], None)]
    for args, _ in cases:
        assert main(["render", *args]) == 2
        assert "refusing to overwrite" in one_line_error(capsys, "render")
    assert {p: snapshot(p) for p in keep} == keep


def test_brush_output_equal_to_a_state_texture_or_the_strokes(tmp_path, capsys):
    paths = write_states(tmp_path / "svbrdf")
    strokes = tmp_path / "s.json"
    strokes.write_text(json.dumps({"strokes": [{"points": [[1, 1], [4, 4]]}]}))
    keep = {p: snapshot(p) for p in [*paths, strokes]}
    for states, out in (([str(tmp_path)], paths[3]),                # found in the folder
                        ([str(tmp_path / "svbrdf")], paths[0]),
                        ([str(p) for p in paths], tmp_path / "svbrdf" / ".." / "svbrdf" / paths[5].name),
                        ([str(tmp_path)], strokes)):
        assert main(["brush", *states, "--strokes", str(strokes), "-o", str(out)]) == 2
        assert "refusing to overwrite" in one_line_error(capsys, "brush")
    assert {p: snapshot(p) for p in keep} == keep
    assert main(["brush", str(tmp_path), "--strokes", str(strokes), "-o", str(tmp_path / "out.exr")]) == 0


def test_export_output_equal_to_input(tmp_path, texture, capsys):
    keep = snapshot(texture)
    assert main(["export", str(texture), "--to", "gltf", "-o", str(texture)]) == 2
    assert "refusing to overwrite" in one_line_error(capsys, "export")
    # a Mitsuba scene folder is replaced as a whole: it must not hold the input
    assert main(["export", str(texture), "--to", "mitsuba", "-o", str(texture.parent)]) == 2
    assert "holds the input" in one_line_error(capsys, "export")
    assert snapshot(texture) == keep
