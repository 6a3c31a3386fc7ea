"""Issue 12, command-line defect 2: an unwritable output is refused before any work, and every
write error, also after the work, is one line, exit 2."""

import os

import pytest

from pilefit import brush
from pilefit.cli import main
from pilefit.commands import _guards
from pilefit.commands._guards import GuardError, check_writable
from pilefit.textures import TextureError, write_texture
from tests.cli_support import one_line_error, write_states


def test_check_writable(tmp_path):
    check_writable(tmp_path / "a.exr")
    check_writable(tmp_path / "new" / "deeper" / "a.exr")  # parents are created later by the writer
    assert not (tmp_path / "new").exists()  # ... but not by the check
    assert [p.name for p in tmp_path.iterdir()] == []  # the probe file is gone
    with pytest.raises(GuardError, match="cannot write in /proc"):
        check_writable("/proc/x.exr")
    (tmp_path / "some_file.txt").write_text("x")
    with pytest.raises(GuardError, match="is a file, not a folder"):
        check_writable(tmp_path / "some_file.txt" / "out.exr")
    with pytest.raises(GuardError, match="is a folder"):
        check_writable(tmp_path)
    with pytest.raises(GuardError, match="not a folder"):
        check_writable(tmp_path / "some_file.txt", folder=True)
    check_writable(tmp_path / "scene", folder=True)


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders (CAP_DAC_OVERRIDE)")
def test_read_only_folder(tmp_path, texture, capsys):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        with pytest.raises(GuardError, match="Permission denied"):
            check_writable(ro / "x.png")
        assert main(["render", str(texture), "-o", str(ro / "x.png")]) == 2
        assert "cannot write in" in one_line_error(capsys, "render")
    finally:
        ro.chmod(0o755)


def test_fit_unwritable_output_is_refused_before_reading(tmp_path, capsys):
    src = tmp_path / "in.btf"
    src.write_bytes(b"not a BTF")  # would be "not a BTF" if the fit started
    (tmp_path / "some_file.txt").write_text("x")
    for out, msg in (("/proc/x.exr", "cannot write in /proc"),
                     (str(tmp_path / "some_file.txt" / "out.exr"), "is a file, not a folder"),
                     (str(tmp_path), "is a folder")):
        assert main(["fit", str(src), "-o", out, "--quiet"]) == 2
        assert msg in one_line_error(capsys, "fit")


def test_every_writer_command_checks_its_output(tmp_path, texture, capsys):
    strokes = tmp_path / "s.json"
    strokes.write_text("{}")
    write_states(tmp_path / "st")
    for cmd, args in (("render", [str(texture)]),
                      ("brush", [str(tmp_path / "st"), "--strokes", str(strokes)]),
                      ("export", [str(texture), "--to", "gltf"]),
                      ("export", [str(texture), "--to", "mitsuba"])):
        assert main([cmd, *args, "-o", "/proc/pilefit-test-out.exr"]) == 2
        assert "cannot write in /proc" in one_line_error(capsys, cmd)


def test_write_errors_after_the_work_are_one_line(tmp_path, texture, monkeypatch, capsys):
    """Even where the early check is bypassed, the writers' errors are messages, not tracebacks."""
    with pytest.raises(TextureError, match="cannot write the texture"):  # not the bindings' RuntimeError
        write_texture("/proc/x.exr", brush.demo_states((2, 2))[0])
    with pytest.raises(OSError, match="a file is in the way"):
        (tmp_path / "f").write_text("")
        write_texture(tmp_path / "f" / "x.exr", brush.demo_states((2, 2))[0])
    monkeypatch.setattr(_guards, "check_writable", lambda *a, **k: None)
    for out in ("/proc/x.png", str(tmp_path / "f" / "x.png")):
        assert main(["render", str(texture), "-o", out]) == 2
        one_line_error(capsys, "render")
    states = tmp_path / "st"
    write_states(states)
    (tmp_path / "s.json").write_text("{}")
    assert main(["brush", str(states), "--strokes", str(tmp_path / "s.json"), "-o", "/proc/x.exr"]) == 2
    assert "cannot write the texture" in one_line_error(capsys, "brush")
    leftovers = [p for p in tmp_path.rglob("*") if ".tmp-" in p.name]
    assert leftovers == []
