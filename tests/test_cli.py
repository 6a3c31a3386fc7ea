"""The console command: every subcommand is registered and errors come back as messages."""

import subprocess
import sys

import pytest

from pilefit.cli import build_parser, main

SUBCOMMANDS = {"brush", "export", "fit", "info", "post", "refine", "register", "render", "synth", "tile", "view"}


def test_every_subcommand_is_registered():
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    assert set(sub.choices) == SUBCOMMANDS


def test_help_runs_as_console_command():
    out = subprocess.run([sys.executable, "-m", "pilefit.cli", "--help"], capture_output=True, text=True)
    assert out.returncode == 0
    for name in SUBCOMMANDS:
        assert name in out.stdout


def test_missing_file_is_a_message_naming_it(tmp_path, capsys):
    missing = tmp_path / "nope.btf"
    assert main(["info", str(missing)]) == 2
    err = capsys.readouterr().err
    assert "nope.btf" in err
