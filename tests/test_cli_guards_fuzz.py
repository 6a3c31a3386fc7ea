"""Malformed input files through the command line: a deeply nested strokes file (issue 12,
command-line defect 7), fuzzed textures (truncations and patched headers, through the library
and `pilefit render`) and fuzzed DFMF files (`pilefit info`, `pilefit fit`): a result or one
line, exit 2, never a traceback."""

import pytest

from pilefit import brush
from pilefit.cli import main
from pilefit.textures import TextureError, read_texture
from tests.fuzzing import corrupted, read_corrupted
from tests.cli_support import one_line_error, write_states


def test_deeply_nested_strokes_file(tmp_path, capsys):
    bad = tmp_path / "deep.json"
    bad.write_text("[" * 100_000 + "]" * 100_000)
    with pytest.raises(brush.StrokeError, match="nested too deeply"):
        brush.read_strokes(bad)
    bad.write_text('{"strokes": ' + "[" * 100_000 + "]" * 100_000 + "}")
    write_states(tmp_path / "st")
    assert main(["brush", str(tmp_path / "st"), "--strokes", str(bad), "-o", str(tmp_path / "o.exr")]) == 2
    msg = one_line_error(capsys, "brush")
    assert "deep.json" in msg and ("nested too deeply" in msg or "stroke" in msg)


def test_fuzz_textures_truncated_and_patched(tmp_path, texture, capfd):
    """Truncations and patched header bytes: a texture or a one-line TextureError, never anything else.

    Also through ``pilefit render``: exit 0 with a PNG or exit 2 with one line on stderr (the
    OpenEXR library's own messages are folded into it, not printed).
    """
    data = texture.read_bytes()
    ref = read_texture(texture)
    header_end = data.index(b"\x00", data.index(b"lineOrder")) + 64  # the attribute region
    outcomes = {"ok": 0, "error": 0}
    p = tmp_path / "f.exr"
    for trial, got in read_corrupted(p, data, read_texture, TextureError, 240, seed=2026, span=header_end):
        if got is None:
            outcomes["error"] += 1
        else:
            outcomes["ok"] += 1
            for k in ("kd", "ks", "basis", "sigma"):
                assert got[k].shape == ref[k].shape  # a layout, never half of one
        if trial % 20 == 0:  # the command line on some of them
            rc = main(["render", str(p), "-o", str(tmp_path / "o.png")])
            cap = capfd.readouterr()
            if rc == 2:
                assert len(cap.err.strip().splitlines()) == 1 and cap.out == "", cap
            else:
                assert rc == 0 and (tmp_path / "o.png").exists()
        quiet = capfd.readouterr()  # nothing printed by the library, at the file descriptors too
        assert quiet.out == "" and quiet.err == "", quiet
    assert outcomes["error"] > 100 and outcomes["ok"] > 5, outcomes


def test_fuzz_btf_through_the_command_line(tmp_path, small_btf, capfd):
    """Truncated and patched DFMF files through ``pilefit info`` and ``pilefit fit``: exit 0, or
    exit 2 with one line naming the file; never a traceback (the library-level fuzzing of the
    reader is tests/test_btf_dfmf.py::test_fuzz_truncated_and_bit_flipped)."""
    data = small_btf.read_bytes()
    p = tmp_path / "f.btf"
    codes = []
    for trial, b in corrupted(data, 60, seed=7, truncate_every=2, span=512):  # span: the header, first tables
        p.write_bytes(b)
        argv = ["info", str(p)] if trial % 4 > 1 else ["fit", str(p), "-o", str(tmp_path / "o.exr"), "--quiet",
                                                    "--preset", "fast", "--set", "max_iterations=2"]
        rc = main(argv)
        cap = capfd.readouterr()
        codes.append(rc)
        if rc == 2:
            lines = cap.err.strip().splitlines()
            assert len(lines) == 1 and str(p) in lines[0] and "Traceback" not in cap.err, cap.err
        else:
            assert rc == 0, (rc, cap.err)
    assert codes.count(2) > 20, codes
