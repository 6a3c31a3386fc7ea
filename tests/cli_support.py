"""What the command-line tests share: the one-line error check, a file's snapshot, a folder of
state textures."""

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


def write_states(folder):
    """The eight demo states (6 x 6 texels) as textures in ``folder``; returns their paths."""
    from pilefit import brush
    from pilefit.states import STATES
    from pilefit.textures import write_texture

    folder.mkdir(parents=True, exist_ok=True)
    for s, p in zip(STATES, brush.demo_states((6, 6), seed=1)):
        write_texture(folder / f"{s}.exr", p)
    return [folder / f"{s}.exr" for s in STATES]
