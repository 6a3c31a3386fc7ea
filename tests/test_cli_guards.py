"""Regression tests of issue 12's command-line defects 1, 2, 4, 5, 7 and 11.

1 an output equal to an input is refused before any work, the input untouched;
2 an unwritable output is refused before any work, and every write error is one line, exit 2;
4 size knobs are bounded and their memory estimated and refused with the figure;
5 non-finite or absurd exposures are refused;
7 a deeply nested strokes file is a one-line error;
11 Ctrl-C, a closed stdout pipe, the config example and the --help texts.
Plus fuzzing of textures (truncations and patched headers) through the library and the CLI.
"""

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from pilefit import brush, memory, render
from pilefit.cli import build_parser, main
from pilefit.commands import _guards
from pilefit.commands._guards import GuardError, check_memory, check_writable, refuse_overwrite
from pilefit.states import STATES
from pilefit.textures import TextureError, read_texture, write_texture
from tests.fuzzing import corrupted, read_corrupted
from tests.cli_support import one_line_error, snapshot

ROOT = Path(__file__).resolve().parents[1]


# ------------------------------------------------------------------ 1: output equal to an input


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


def _write_states(folder):
    folder.mkdir(parents=True, exist_ok=True)
    for s, p in zip(STATES, brush.demo_states((6, 6), seed=1)):
        write_texture(folder / f"{s}.exr", p)
    return [folder / f"{s}.exr" for s in STATES]


def test_brush_output_equal_to_a_state_texture_or_the_strokes(tmp_path, capsys):
    paths = _write_states(tmp_path / "svbrdf")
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


# ------------------------------------------------------------------ 2: unwritable outputs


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
    _write_states(tmp_path / "st")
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
    _write_states(states)
    (tmp_path / "s.json").write_text("{}")
    assert main(["brush", str(states), "--strokes", str(tmp_path / "s.json"), "-o", "/proc/x.exr"]) == 2
    assert "cannot write the texture" in one_line_error(capsys, "brush")
    leftovers = [p for p in tmp_path.rglob("*") if ".tmp-" in p.name]
    assert leftovers == []


# ------------------------------------------------------------------ 4: memory and size knobs


def test_check_memory_message(monkeypatch):
    monkeypatch.setattr(memory, "available_memory", lambda: 24e9)
    check_memory(1e9, "x")
    with pytest.raises(GuardError, match=r"--size 9 needs ~75 GB of memory, more than the 24 GB available"):
        check_memory(75e9, "--size 9")
    assert memory.format_bytes(1.5e12) == "1.5 TB" and memory.format_bytes(999) == "999 B"
    assert 1e8 < memory.available_memory() < 1 << 62


def test_fit_options_are_bounded():
    from pilefit.fit import resolve_options
    from pilefit.fit.options import MAXIMA

    for key, hi in MAXIMA.items():
        resolve_options(None, {key: hi})
        with pytest.raises(ValueError, match=key):
            resolve_options(None, {key: hi + 1})
    for bad in ({"ftol": "nan"}, {"psnr_target": "inf"}, {"sigma_bounds": "1e-3,inf"}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            resolve_options(None, bad)
    # the schema of the workflow has the same bounds
    fit = yaml.safe_load((ROOT / "workflow" / "schemas" / "config.schema.yaml").read_text())["properties"]["fit"]
    for key, hi in MAXIMA.items():
        assert fit["properties"][key]["maximum"] == hi, key


def test_fit_memory_estimate_grows_as_documented():
    from pilefit.fit import resolve_options
    from pilefit.fit.tile import fit_memory

    o = resolve_options(None)
    base = fit_memory(o, 64, 64, 151, 151)
    # doubling the NDF resolution quadruples the NDF terms; the pair term is 200 N P bytes
    o2 = dict(o, ndf_resolution=128)
    R2a, R2b = 64.0 ** 2, 128.0 ** 2
    k2 = round(o["ndf_samples"] ** 0.5) ** 2
    expect = (80 * 1024 + 250 + 320 * 0.7854 * k2) * (R2b - R2a)
    assert fit_memory(o2, 64, 64, 151, 151) - base == pytest.approx(expect, rel=1e-9)
    # 200 N P for the fit pairs, 150 N Q for the held-out ones (Q = round(0.1 n_pairs): 819 - 410)
    assert fit_memory(dict(o, n_pairs=8192), 64, 64, 151, 151) - base == pytest.approx(
        200 * 1024 * 4096 + 150 * 1024 * (819 - 410))
    assert base - fit_memory(dict(o, holdout=0.0), 64, 64, 151, 151) == pytest.approx(150 * 1024 * 410)
    # n_pairs beyond L V and a tile beyond the image change nothing
    assert fit_memory(dict(o, n_pairs=10**6), 8, 8, 5, 4, tile=10**6) == fit_memory(
        dict(o, n_pairs=20), 8, 8, 5, 4, tile=8)


def test_fit_refuses_with_the_memory_figure(small_btf, tmp_path, monkeypatch, capsys):
    out = tmp_path / "o.exr"
    assert main(["fit", str(small_btf), "-o", str(out), "--set", "ndf_resolution=100000"]) == 2
    assert "ndf_resolution" in one_line_error(capsys, "fit")
    assert main(["fit", str(small_btf), "-o", str(out), "--set", "ndf_resolution=4096",
                 "--set", "ndf_samples=65536"]) == 2
    msg = one_line_error(capsys, "fit")
    assert re.search(r"needs ~[\d.]+ (TB|GB) of memory, more than the [\d.]+ [kMGT]?B available", msg), msg
    monkeypatch.setattr(memory, "available_memory", lambda: 100e6)  # a 100 MB machine
    assert main(["fit", str(small_btf), "-o", str(out), "--quiet"]) == 2
    assert "more than the 100 MB available" in one_line_error(capsys, "fit")
    assert not out.exists()


def test_render_size_memory(texture, tmp_path, capsys):
    out = tmp_path / "o.png"
    assert main(["render", str(texture), "-o", str(out), "--geometry", "sphere", "--size", "200000"]) == 2
    msg = one_line_error(capsys, "render")
    assert "--size 200000 needs ~23 TB" in msg  # (320 + 256 trilinear) B/pixel * 4e10 pixels
    assert main(["render", str(texture), "-o", str(out), "--geometry", "sphere", "--size", "200000",
                 "--filter", "nearest"]) == 2
    assert "--size 200000 needs ~13 TB" in one_line_error(capsys, "render")  # 320 B/pixel * 4e10 pixels
    assert main(["render", str(texture), "-o", str(out), "--geometry", "sphere", "--size", "0"]) == 2
    one_line_error(capsys, "render")
    assert not out.exists()
    assert render.render_memory(1000) == 320e6
    assert render.render_memory(1000, "trilinear") == 576e6


# ------------------------------------------------------------------ 5: exposure


def test_exposure_is_finite_and_bounded(texture, tmp_path, capsys):
    out = tmp_path / "o.png"
    for bad in ("nan", "inf", "-inf", "10000", "-65"):
        assert main(["render", str(texture), "-o", str(out), f"--exposure={bad}"]) == 2
        assert "--exposure" in one_line_error(capsys, "render")
    assert not out.exists()
    assert main(["render", str(texture), "-o", str(out), "--exposure", "64"]) == 0
    for bad in (float("nan"), 1e4):
        with pytest.raises(ValueError, match="exposure"):
            render.tonemap(np.ones((2, 2, 3)), bad)
    # the largest exposure on radiance near float64's limit saturates to white, no overflow
    with np.errstate(all="raise"):
        img = render.tonemap(np.array([[[1e300, 0.5, 0.0]]]), 64, "reinhard")
        assert img.tolist() == [[[255, 255, 0]]]
        assert render.tonemap(np.full((1, 1, 3), 1e-3), -64).tolist() == [[[0, 0, 0]]]


# ------------------------------------------------------------------ 7: nested strokes


def test_deeply_nested_strokes_file(tmp_path, capsys):
    bad = tmp_path / "deep.json"
    bad.write_text("[" * 100_000 + "]" * 100_000)
    with pytest.raises(brush.StrokeError, match="nested too deeply"):
        brush.read_strokes(bad)
    bad.write_text('{"strokes": ' + "[" * 100_000 + "]" * 100_000 + "}")
    _write_states(tmp_path / "st")
    assert main(["brush", str(tmp_path / "st"), "--strokes", str(bad), "-o", str(tmp_path / "o.exr")]) == 2
    msg = one_line_error(capsys, "brush")
    assert "deep.json" in msg and ("nested too deeply" in msg or "stroke" in msg)


# ------------------------------------------------------------------ 11: signals, pipes, config, help


@pytest.mark.parametrize("exc,code,message", [(KeyboardInterrupt, 130, "pilefit render: interrupted"),
                                              (MemoryError, 2, "pilefit render: error: out of memory; "
                                                               "reduce the size options")])
def test_interrupt_and_memory_error_are_messages(monkeypatch, texture, tmp_path, capsys, exc, code, message):
    def interrupted(args):
        raise exc

    def parser_with_interrupted_render():  # the func default is bound when the parser is built
        parser = build_parser()
        sub = next(a for a in parser._actions if a.dest == "command")
        sub.choices["render"].set_defaults(func=interrupted)
        return parser

    monkeypatch.setattr("pilefit.cli.build_parser", parser_with_interrupted_render)
    assert main(["render", str(texture), "-o", str(tmp_path / "o.png")]) == code
    cap = capsys.readouterr()
    assert cap.err.strip() == message


_SLEEPER = """
import sys, time
import pilefit.fit
from pilefit.atomic import atomic_path
from pilefit.cli import main

def slow_fit(btf, opts, tile=32, progress=None, region=None, pooled=None):
    with atomic_path(sys.argv[2] + ".partial") as tmp:
        tmp.write_bytes(b"half")
        print("fitting", file=sys.stderr, flush=True)
        time.sleep(60)

pilefit.fit.fit_btf = slow_fit
sys.exit(main(["fit", sys.argv[1], "-o", sys.argv[2], "--quiet"]))
"""


def test_ctrl_c_during_a_fit(small_btf, tmp_path):
    """SIGINT in the middle of the work: "interrupted", exit 130, no traceback, nothing left behind."""
    out = tmp_path / "out" / "o.exr"
    proc = subprocess.Popen([sys.executable, "-c", _SLEEPER, str(small_btf), str(out)],
                            stderr=subprocess.PIPE, text=True)
    try:
        line = proc.stderr.readline()  # blocks until the (patched) fit has started
        assert line.strip() == "fitting"
        time.sleep(0.2)
        proc.send_signal(signal.SIGINT)
        rc = proc.wait(timeout=60)
        err = proc.stderr.read()
    finally:
        if proc.poll() is None:
            proc.kill()
    assert rc == 130, err
    assert err.strip() == "pilefit fit: interrupted" and "Traceback" not in err
    assert not out.exists()
    assert not out.parent.exists()  # the temporary file was removed, and the folder the command created


def test_closed_stdout_pipe_is_quiet(small_btf):
    """``pilefit info F | head -0``: the reader is gone before the first write."""
    proc = subprocess.Popen([sys.executable, "-m", "pilefit.cli", "info", "--xml", str(small_btf)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    proc.stdout.close()  # the only read end: every write of the child fails with EPIPE
    try:
        rc = proc.wait(timeout=120)
        err = proc.stderr.read().decode()
    finally:
        proc.stderr.close()
    assert err == ""
    assert rc == 141
    # and through a shell pipeline, as a user types it
    sh = subprocess.run(f"{sys.executable} -m pilefit.cli info {small_btf} | head -c 1",
                        shell=True, capture_output=True, text=True, timeout=120)
    assert sh.stdout == "{" and sh.stderr == ""


def test_config_example_keys_are_valid():
    """The commented ``fit:`` example of config/config.yaml passes the schema when uncommented."""
    import jsonschema

    text = (ROOT / "config" / "config.yaml").read_text()
    lines = text.splitlines()
    start = next(i for i, ln in enumerate(lines) if re.match(r"#\s*fit:", ln))
    block = [re.sub(r"#.*$", "", lines[start][1:]).rstrip()]
    for ln in lines[start + 1:]:
        m = re.match(r"#(\s{2,}\S.*)$", ln)
        if not m:
            break
        block.append(m.group(1))
    example = yaml.safe_load("\n".join(block))
    assert example["fit"], block
    conf = yaml.safe_load(text)
    conf.update(example)
    schema = yaml.safe_load((ROOT / "workflow" / "schemas" / "config.schema.yaml").read_text())
    jsonschema.validate(conf, schema)
    from pilefit.fit import resolve_options

    resolve_options(conf["preset"], example["fit"])


def _help_texts():
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    yield "pilefit", parser.format_help()
    for name, p in sub.choices.items():
        yield name, p.format_help()


@pytest.mark.parametrize("name,text", list(_help_texts()))
def test_help_is_plain_text_without_internal_references(name, text):
    for bad in ("``", ":func:", ":mod:", ":class:", ":data:", ":meth:", "`", "SPEC", "../shared"):
        assert bad not in text, f"{name} --help shows {bad!r}"


def test_every_subcommand_help_exits_zero(capsys):
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    for name in sub.choices:
        with pytest.raises(SystemExit) as done:
            main([name, "--help"])
        cap = capsys.readouterr()
        assert done.value.code == 0 and cap.err == "" and f"usage: pilefit {name}" in cap.out, name


# ------------------------------------------------------------------ fuzz: truncations, patched headers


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
