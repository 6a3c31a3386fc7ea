"""What the command-line tests share: the one-line error check and a file's snapshot."""

import os
from pathlib import Path


def snapshot(path):
    """A file's bytes, modification time and inode: equal before and after = untouched."""
    st = os.stat(path)
    return Path(path).read_bytes(), st.st_mtime_ns, st.st_ino


def one_line_error(capsys, cmd):
    """stderr of the last command: exactly one line, ``pilefit CMD: error: ...``, no traceback."""
    cap = capsys.readouterr()
    lines = [ln for ln in cap.err.splitlines() if ln.strip()]
    assert len(lines) == 1, cap.err
    assert lines[0].startswith(f"pilefit {cmd}: error: "), cap.err
    assert "Traceback" not in cap.err
    return lines[0]
