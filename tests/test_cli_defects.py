"""Regression tests of user-reported command-line defects 1-11.

1 an output suffix that does not name the format written is refused;
2 a misspelt option is reported with the subcommand's usage;
3 ``pilefit view`` on a port in use: one line suggesting ``--port 0``;
4 every subcommand has a description and every option a help text;
5 a device, FIFO or socket as the output is refused, never replaced;
6 side files and reports get the output-is-not-an-input check;
7 a texture's declared size is checked against the memory before decoding; whole-file
  inputs are bounded;
8 a multi-file output is complete or absent (full disk, Ctrl-C, a killed Mitsuba export);
9 a full disk during a Mitsuba export is one line, exit 2;
10 ``info`` prints valid JSON; control characters in an error are escaped; folders created
   for a failed write are removed;
11 the viewer: a deadline per request, idle connections cannot starve requests, Ctrl-C is 130.
"""

import errno
import json
import os
import socket
import stat
import subprocess
import threading
import time
import urllib.request
from pathlib import Path

import pytest

from pilefit import brush, memory
from pilefit.atomic import OutputError, atomic_path, atomic_paths
from pilefit.cli import build_parser, main
from pilefit.commands import _guards
from pilefit.textures import write_texture
from tests.cli_support import one_line_error, snapshot


def _files(folder):
    """Every entry below ``folder`` (hidden ones too), relative, sorted."""
    return sorted(str(p.relative_to(folder)) for p in Path(folder).rglob("*"))


@pytest.fixture
def strokes(tmp_path):
    path = tmp_path / "strokes.json"
    path.write_text(json.dumps({"initial_state": "top_center", "strokes": []}))
    return path


@pytest.fixture
def states(tmp_path):
    """The eight demo states as textures named by state, in a folder of their own."""
    from pilefit.states import STATES

    folder = tmp_path / "states"
    for name, params in zip(STATES, brush.demo_states((4, 3), seed=1)):
        write_texture(folder / f"{name}.exr", params)
    return [folder / f"{s}.exr" for s in STATES]


# ------------------------------------------------------------------ 1: the output's extension


@pytest.mark.parametrize("cmd, out", [("fit", "x.png"), ("register", "x.png"), ("brush", "x.png"),
                                      ("render", "x.exr"), ("fit", "x"), ("export", "x.exr")])
def test_output_suffix_must_name_the_format(cmd, out, tmp_path, small_btf, texture, strokes, states, capsys):
    args = {"fit": [str(small_btf)], "register": [str(small_btf)], "render": [str(texture)],
            "brush": [*map(str, states), "--strokes", str(strokes)], "export": [str(texture), "--to", "gltf"]}[cmd]
    target = tmp_path / out
    assert main([cmd, *args, "-o", str(target)]) == 2
    line = one_line_error(capsys, cmd)
    assert str(target) in line and "give a ." in line
    assert not target.exists()


# ------------------------------------------------------------------ 2: a misspelt option


def test_misspelt_option_reports_the_subcommand_usage(small_btf, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["fit", str(small_btf), "--regoin", "0", "0", "2", "2", "-o", "x.exr"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith("usage: pilefit fit ")
    assert "pilefit fit: error: unrecognized arguments: --regoin 0 0 2 2" in err


# ------------------------------------------------------------------ 3: the viewer's port in use


def test_view_on_a_port_in_use_suggests_port_0(capsys):
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        assert main(["view", "--demo", "--demo-size", "4", "--port", str(port)]) == 2
    line = one_line_error(capsys, "view")
    assert f"127.0.0.1:{port}" in line and "already in use" in line and "--port 0" in line
    assert "Errno" not in line


# ------------------------------------------------------------------ 4: descriptions and help texts


def test_every_command_and_option_is_described():
    sub = build_parser()._subparsers._group_actions[0]
    for name, parser in sub.choices.items():
        assert parser.description and len(parser.description) > 40, name
        bare = [a.dest for a in parser._actions if not a.help]
        assert bare == [], f"pilefit {name}: no help text for {bare}"


# ------------------------------------------------------------------ 5: a device or FIFO as the output


def _writer_args(cmd, small_btf, texture, strokes, states):
    return {"fit": [str(small_btf)], "register": [str(small_btf)], "render": [str(texture)],
            "brush": [*map(str, states), "--strokes", str(strokes)]}[cmd]


@pytest.mark.parametrize("cmd", ["fit", "render", "register", "brush"])
def test_fifo_output_is_refused_not_replaced(cmd, tmp_path, small_btf, texture, strokes, states, capsys):
    out = tmp_path / ("out.png" if cmd == "render" else "out.exr")
    os.mkfifo(out)
    assert main([cmd, *_writer_args(cmd, small_btf, texture, strokes, states), "-o", str(out)]) == 2
    line = one_line_error(capsys, cmd)
    assert str(out) in line and "not a regular file" in line
    assert stat.S_ISFIFO(os.lstat(out).st_mode)


@pytest.mark.skipif(os.geteuid() != 0, reason="creating a device node needs root")
@pytest.mark.parametrize("cmd", ["fit", "render", "register", "brush"])
def test_device_output_is_refused_not_replaced(cmd, tmp_path, small_btf, texture, strokes, states, capsys):
    out = tmp_path / ("fakenull.png" if cmd == "render" else "fakenull.exr")
    os.mknod(out, stat.S_IFCHR | 0o666, os.makedev(1, 3))  # a second /dev/null
    assert main([cmd, *_writer_args(cmd, small_btf, texture, strokes, states), "-o", str(out)]) == 2
    line = one_line_error(capsys, cmd)
    assert str(out) in line and "not a regular file" in line
    st = os.lstat(out)
    assert stat.S_ISCHR(st.st_mode) and st.st_rdev == os.makedev(1, 3)


def test_atomic_writes_never_replace_a_fifo(tmp_path):
    fifo = tmp_path / "pipe.txt"
    os.mkfifo(fifo)
    with pytest.raises(OutputError, match="not a regular file"):
        with atomic_path(fifo) as tmp:
            tmp.write_text("x")
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode)
    assert _files(tmp_path) == ["pipe.txt"]


# ------------------------------------------------------------------ 6: side files are outputs too


@pytest.mark.parametrize("name", ["X.params.exr", "X.error.png", "X_normal.png", "X.bin"])
def test_gltf_side_file_that_is_the_input_is_refused(name, tmp_path, capsys):
    src = tmp_path / name
    write_texture(src, brush.demo_states((6, 5), seed=2)[0])
    before = snapshot(src)
    out = tmp_path / ("X.gltf" if name in ("X_normal.png", "X.bin") else "X.glb")
    assert main(["export", str(src), "--to", "gltf", "-o", str(out)]) == 2
    line = one_line_error(capsys, "export")
    assert f"writes {src}" in line and "is the input" in line
    assert snapshot(src) == before
    assert _files(tmp_path) == [name]


def test_post_report_that_is_the_input_is_refused(tmp_path, capsys):
    src = tmp_path / "top_left.json"  # a texture under a report's name
    write_texture(src, brush.demo_states((6, 5), seed=2)[0])
    before = snapshot(src)
    assert main(["post", str(src), "--states", "top_left", "-o", str(tmp_path)]) == 2
    line = one_line_error(capsys, "post")
    assert f"writes {src}" in line and "is the input" in line
    assert snapshot(src) == before
    assert _files(tmp_path) == ["top_left.json"]


# ------------------------------------------------------------------ 7: memory and read bounds


@pytest.fixture
def no_full_decode(monkeypatch):
    """Fail the test if a texture's pixels are decoded (only header reads are allowed)."""
    import pilefit.textures as textures

    real = textures.OpenEXR.File

    def spy(*args, **kwargs):
        if isinstance(args[0], str) and not kwargs.get("header_only"):
            raise AssertionError(f"pixels of {args[0]} decoded before the memory check")
        return real(*args, **kwargs)

    monkeypatch.setattr(textures.OpenEXR, "File", spy)


@pytest.mark.parametrize("cmd", ["render", "export gltf", "export mitsuba", "post"])
def test_texture_declared_too_big_is_refused_before_decoding(cmd, tmp_path, monkeypatch, capsys, no_full_decode):
    src = tmp_path / "top_left.exr"
    write_texture(src, brush.demo_states((32, 24), seed=2)[0])  # 768 texels x 13 channels x 12 B = 120 kB
    monkeypatch.setattr(memory, "available_memory", lambda: 100_000)
    argv = {"render": ["render", str(src), "-o", str(tmp_path / "r.png")],
            "export gltf": ["export", str(src), "--to", "gltf", "-o", str(tmp_path / "g.glb")],
            "export mitsuba": ["export", str(src), "--to", "mitsuba", "-o", str(tmp_path / "scene")],
            "post": ["post", str(src), "-o", str(tmp_path / "post")]}[cmd]
    assert main(argv) == 2
    line = one_line_error(capsys, cmd.split()[0])
    assert f"{src}: declares 24 x 32 texels x 13 channels" in line and "more than the 100 kB available" in line
    assert _files(tmp_path) == ["top_left.exr"]


def test_strokes_from_dev_zero_is_refused(tmp_path, states, capsys):
    out = tmp_path / "b.exr"
    assert main(["brush", *map(str, states), "--strokes", "/dev/zero", "-o", str(out)]) == 2
    line = one_line_error(capsys, "brush")
    assert "--strokes /dev/zero: not a regular file" in line
    assert not out.exists()


def test_strokes_above_the_limit_is_refused(tmp_path, states, strokes, monkeypatch, capsys):
    monkeypatch.setattr(_guards, "MAX_STROKES_BYTES", 20)
    assert main(["brush", *map(str, states), "--strokes", str(strokes), "-o", str(tmp_path / "b.exr")]) == 2
    line = one_line_error(capsys, "brush")
    assert f"--strokes {strokes}: " in line and "more than the 20 B this input may have" in line


def test_view_mesh_from_dev_zero_is_bounded(monkeypatch, capsys):
    from pilefit.viewer import scene

    monkeypatch.setattr(scene, "MAX_OBJ_BYTES", 1 << 20)
    assert main(["view", "--demo", "--demo-size", "4", "--port", "0", "--mesh", "/dev/zero"]) == 2
    line = one_line_error(capsys, "view")
    assert "/dev/zero: larger than 1 MiB" in line


# ------------------------------------------------------------------ 8, 9: multi-file outputs


def _enospc(*args, **kwargs):
    raise OSError(errno.ENOSPC, "No space left on device")


@pytest.fixture
def quick_gltf_fit(monkeypatch):
    """The glTF material fit with few pairs (the files written are the same set)."""
    import pilefit.gltf.fit as gfit

    real = gfit.fit_texture
    monkeypatch.setattr(gfit, "fit_texture", lambda tex, **kw: real(tex, **{**kw, "n_pairs": 48,
                                                                              "max_iter": 3,
                                                                              "error_pairs": 64}))


@pytest.mark.parametrize("name", ["new/deeper/X.gltf", "X.glb"])
def test_gltf_export_on_a_full_disk_leaves_nothing(name, tmp_path, texture, monkeypatch, capsys, quick_gltf_fit):
    import pilefit.gltf.export as gexport

    monkeypatch.setattr(gexport, "write_texture", _enospc)  # the last of the files fails
    out = tmp_path / name
    assert main(["export", str(texture), "--to", "gltf", "-o", str(out), "--quiet"]) == 2
    line = one_line_error(capsys, "export")
    assert str(out) in line and "No space left on device" in line
    assert _files(tmp_path) == ["tex.exr"]  # no .gltf, .bin, PNG, temporary file or new folder


def test_gltf_export_interrupted_leaves_nothing(tmp_path, texture, monkeypatch, capsys, quick_gltf_fit):
    import pilefit.gltf.export as gexport

    def interrupt(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(gexport, "plot_error_map", interrupt)  # after the .glb, before its side files
    assert main(["export", str(texture), "--to", "gltf", "-o", str(tmp_path / "X.glb"), "--quiet"]) == 130
    assert capsys.readouterr().err.strip() == "pilefit export: interrupted"
    assert _files(tmp_path) == ["tex.exr"]


def test_gltf_export_writes_every_file(tmp_path, texture, quick_gltf_fit, capsys):
    from pilefit.gltf.export import output_files

    out = tmp_path / "X.gltf"
    assert main(["export", str(texture), "--to", "gltf", "-o", str(out), "--quiet"]) == 0
    assert _files(tmp_path) == sorted(["tex.exr", *(p.name for p in output_files(out))])


def test_post_on_a_full_disk_leaves_nothing(tmp_path, states, monkeypatch, capsys):
    import pilefit.textures as textures

    real, calls = textures.write_texture, []

    def fail_third(*args, **kwargs):  # two textures written, then the disk is full
        calls.append(args[0])
        if len(calls) == 3:
            _enospc()
        return real(*args, **kwargs)

    monkeypatch.setattr(textures, "write_texture", fail_third)
    out = tmp_path / "post" / "new"
    before = _files(tmp_path)
    assert main(["post", *map(str, states), "-o", str(out)]) == 2
    line = one_line_error(capsys, "post")
    assert f"{out}: cannot write" in line and "No space left on device" in line and ".tmp-" not in line
    assert len(calls) == 3 and _files(tmp_path) == before


def test_atomic_paths_all_or_nothing(tmp_path):
    paths = [tmp_path / "a.txt", tmp_path / "sub" / "b.txt"]
    with pytest.raises(OSError):
        with atomic_paths(paths) as tmps:
            tmps[0].write_text("a")
            raise OSError(errno.ENOSPC, "No space left on device")
    assert _files(tmp_path) == []
    with atomic_paths(paths) as tmps:
        for t in tmps:
            t.write_text("x")
    assert _files(tmp_path) == ["a.txt", "sub", "sub/b.txt"]


class _FullDiskExr:
    """Stands in for ``OpenEXR.File`` as the Mitsuba export writes: ``write`` fails as on a full disk."""

    def __init__(self, header, channels):
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def write(self, path):
        raise RuntimeError(f"Cannot write image file \"{path}\". No space left on device.")


def test_mitsuba_export_on_a_full_disk_is_one_line(tmp_path, texture, monkeypatch, capsys):
    import types

    import pilefit.mitsuba.export as mexport

    exr = mexport.OpenEXR  # the exporter's writes fail; the texture is read as usual
    monkeypatch.setattr(mexport, "OpenEXR", types.SimpleNamespace(
        File=_FullDiskExr, ZIP_COMPRESSION=exr.ZIP_COMPRESSION, scanlineimage=exr.scanlineimage))
    out = tmp_path / "new" / "scene"
    assert main(["export", str(texture), "--to", "mitsuba", "-o", str(out)]) == 2
    line = one_line_error(capsys, "export")
    assert str(out) in line and "No space left on device" in line
    assert _files(tmp_path) == ["tex.exr"]  # no scene, no temporary folder, no new folder


def test_mitsuba_export_removes_the_folders_of_a_killed_export(tmp_path, texture, capsys):
    dead = subprocess.Popen(["true"])
    dead.wait()
    stale = tmp_path / f".scene.pilefit-tmp-{dead.pid}"
    (stale / "sub").mkdir(parents=True)
    (stale / "kd.exr").write_bytes(b"half")
    alive = tmp_path / f".scene.pilefit-tmp-{os.getpid()}x"  # not a PID: left alone
    alive.mkdir()
    assert main(["export", str(texture), "--to", "mitsuba", "-o", str(tmp_path / "scene")]) == 0
    assert not stale.exists() and alive.exists()
    assert (tmp_path / "scene" / "plane.xml").is_file()


# ------------------------------------------------------------------ 10: JSON, one line, no empty folders


def test_info_prints_valid_json(small_btf, capsys):
    assert main(["info", str(small_btf)]) == 0

    def refuse(name):
        raise AssertionError(f"{name} is not JSON")

    info = json.loads(capsys.readouterr().out, parse_constant=refuse)
    assert info["ppmm"] is None


def test_control_characters_in_a_file_name_stay_on_one_line(tmp_path, capsys):
    bad = tmp_path / "a\nb\x1b[31m.exr"
    assert main(["render", str(bad), "-o", str(tmp_path / "r.png")]) == 2
    line = one_line_error(capsys, "render")
    assert "a\\nb\\x1b[31m.exr" in line and "\x1b" not in line


def test_failed_write_removes_the_folders_it_created(tmp_path, texture, monkeypatch, capsys):
    from PIL import Image

    monkeypatch.setattr(Image.Image, "save", _enospc)
    out = tmp_path / "new" / "deeper" / "r.png"
    assert main(["render", str(texture), "-o", str(out)]) == 2
    assert "No space left on device" in one_line_error(capsys, "render")
    assert _files(tmp_path) == ["tex.exr"]


# ------------------------------------------------------------------ 11: the viewer under load


@pytest.fixture
def viewer():
    """A running viewer with a 1 s request deadline and a 0.5 s idle timeout."""
    from pilefit.viewer.server import start_background

    server, url = start_background(brush.demo_states((4, 4)), 0, timeout=1.0, idle_timeout=0.5)
    yield server, url
    server.shutdown()
    server.server_close()


def _get(url, timeout=2.0):
    with urllib.request.urlopen(url + "api/manifest.json", timeout=timeout) as r:
        return r.status


def _open(url, n, first=b""):
    port = int(url.rsplit(":", 1)[1].strip("/"))
    socks = [socket.create_connection(("127.0.0.1", port)) for _ in range(n)]
    for s in socks:
        s.settimeout(5.0)
        if first:
            s.sendall(first)
    return socks


def test_viewer_deadline_is_per_request_not_per_read(viewer):
    server, url = viewer
    (sock,) = _open(url, 1, b"G")
    t0 = time.monotonic()
    closed = None
    try:
        while time.monotonic() - t0 < 4.0:  # one byte every 0.3 s: each read is well within 0.5 s
            try:
                sock.sendall(b"E")
            except OSError:
                closed = time.monotonic() - t0
                break
            sock.settimeout(0.3)
            try:
                if sock.recv(1024) == b"":
                    closed = time.monotonic() - t0
                    break
            except TimeoutError:
                pass
    finally:
        sock.close()
    assert closed is not None and closed < 2.0, closed


def test_trickling_connections_do_not_starve_requests(viewer):
    server, url = viewer
    socks = _open(url, 40, b"GET / HTTP/1.1\r\n")  # more than the 32 slots, each sending its headers slowly
    stop = threading.Event()

    def trickle():
        while not stop.wait(0.2):
            for s in socks:
                try:
                    s.sendall(b"X")
                except OSError:
                    pass

    t = threading.Thread(target=trickle, daemon=True)
    t.start()
    try:
        for _ in range(3):
            t0 = time.monotonic()
            assert _get(url) == 200
            assert time.monotonic() - t0 < 1.5
            time.sleep(0.3)
    finally:
        stop.set()
        t.join()
        for s in socks:
            s.close()


def test_idle_connections_do_not_starve_requests(viewer):
    server, url = viewer
    socks = _open(url, 100)
    try:
        t0 = time.monotonic()
        assert _get(url) == 200
        assert time.monotonic() - t0 < 1.5
    finally:
        for s in socks:
            s.close()


def test_view_ctrl_c_exits_130(monkeypatch, capsys):
    from pilefit.viewer import server as vserver

    def interrupted(self, poll_interval=None):
        raise KeyboardInterrupt

    monkeypatch.setattr(vserver._Server, "serve_forever", interrupted)
    assert main(["view", "--demo", "--demo-size", "4", "--port", "0"]) == 130
    assert capsys.readouterr().err.strip() == "pilefit view: interrupted"
