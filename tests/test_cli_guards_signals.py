"""Issue 12, command-line defect 11 (signals and pipes): Ctrl-C and running out of memory are
one-line messages, nothing half-written is left behind, a closed stdout pipe is quiet."""

import signal
import subprocess
import sys
import time

import pytest

from pilefit.cli import build_parser, main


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
import signal, sys, time
# Ctrl-C as a terminal delivers it: a parent started in the background (nohup, `cmd &` in a
# script) hands its children SIGINT ignored, and Python then installs no handler
signal.signal(signal.SIGINT, signal.default_int_handler)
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
