"""Checks every writing subcommand makes before it does any work.

A command calls these at the top of its ``run()``, so a mistake in the arguments costs
nothing and destroys nothing:

- :func:`refuse_overwrite`: the output must not be one of the inputs, whichever way it is
  spelt (``./x/../in.btf``, a symbolic link, a hard link);
- :func:`check_writable`: the output's folder must exist (or be creatable) and accept a
  new file, tested by creating and removing a probe file there;
- :func:`check_memory`: an estimate of the memory a request needs, compared with the
  memory of this machine (:func:`pilefit.memory.available_memory`);
- :func:`check_suffix`: the output's extension names the format the command writes;
- :func:`check_outputs`: the output-is-not-an-input and writability checks for every file a
  command writes (side files, reports), not only ``-o``;
- :func:`check_input_size`: an input read whole is a regular file below a stated size.

Each raises :class:`GuardError` (a ``ValueError``), which the console command prints as
one line, exit status 2.
"""

from __future__ import annotations

import os
import stat
import tempfile
from pathlib import Path

from ..atomic import OutputError, check_replaceable, nearest_existing
from .. import memory
from ..memory import format_bytes

__all__ = ["GuardError", "refuse_overwrite", "check_writable", "check_memory", "check_finite_range", "check_suffix", "check_outputs", "check_input_size",
           "MAX_READ_BYTES", "MAX_STROKES_BYTES"]


class GuardError(ValueError):
    """An argument that would destroy an input, cannot be written, or cannot fit in memory."""


def _same_file(a, b):
    """True if paths ``a`` and ``b`` name one file: same resolved path, or same (device, inode)."""
    if os.path.realpath(a) == os.path.realpath(b):
        return True
    try:
        sa, sb = os.stat(a), os.stat(b)
    except OSError:  # one of them does not exist (yet): then only the names can clash
        return False
    return (sa.st_dev, sa.st_ino) == (sb.st_dev, sb.st_ino)


def _inside(path, folder):
    """True if ``path`` is ``folder`` or lies below it (after resolving links and ``..``)."""
    p, f = os.path.realpath(path), os.path.realpath(folder)
    return p == f or p.startswith(f.rstrip(os.sep) + os.sep)


def refuse_overwrite(output, inputs, option="-o", folder=False, side_of=None):
    """Refuse an output path that names one of the inputs.

    Parameters
    ----------
    output : str or Path
        The path the command will write.
    inputs : iterable of str, Path or None
        Every file (or folder) the command reads (None entries are skipped).
    option : str
        The option's name, for the message.
    folder : bool
        ``output`` is a folder the command replaces as a whole: then an input anywhere
        inside it is refused too.
    side_of : str or Path, optional
        ``output`` is a file written beside this ``-o`` (a side file, a report): named so in
        the message.

    Raises
    ------
    GuardError
        ``output`` is an input: equal after resolving ``.``, ``..`` and symbolic links, or the
        same (device, inode) pair, i.e. a hard link; with ``folder``, an input lies inside it.
    """
    for src in inputs:
        if src is None:
            continue
        if _same_file(output, src) or (folder and _inside(src, output)):
            what = "is" if _same_file(output, src) else "holds"
            name = f"{option} {output}" if side_of is None else f"{option} {side_of} writes {output}, which"
            raise GuardError(f"{name} {what} the input {src}; refusing to overwrite it "
                             f"(choose another output path)")


def check_writable(output, folder=False, replaced=False):
    """Make sure ``output`` can be written, before any work is done.

    Parameters
    ----------
    output : str or Path
        A file (or, with ``folder=True``, a folder) the command will create or replace.
        Missing parent folders are allowed (the writers create them), as long as the
        nearest existing ancestor is a folder that accepts new entries.
    folder : bool
        ``output`` is a folder to write into, not a file.
    replaced : bool
        With ``folder``: the folder is built beside ``output`` and renamed over it, so its
        parent, not the folder itself, must accept new entries.

    Raises
    ------
    GuardError
        ``output`` is an existing folder (file outputs) or file (folder outputs), a device,
        FIFO or socket (the final rename would replace it), a parent is a file, or creating a
        probe file in the nearest existing folder fails (no permission, read-only file system,
        a pseudo file system such as ``/proc``).
    """
    out = Path(output)
    if str(output) == "":
        raise GuardError("the output path is empty")
    try:
        check_replaceable(out)
    except OutputError as exc:
        raise GuardError(str(exc)) from None
    if out.exists():
        if folder and not out.is_dir():
            raise GuardError(f"{output}: exists and is not a folder")
        if not folder and out.is_dir():
            raise GuardError(f"{output}: is a folder; give a file name")
    target = out if (folder and out.is_dir() and not replaced) else out.parent
    base = nearest_existing(target)
    if not base.is_dir():
        raise GuardError(f"{output}: cannot be created: {base} is a file, not a folder")
    try:
        fd, probe = tempfile.mkstemp(prefix=".pilefit-probe-", dir=base)
    except OSError as exc:
        reason = exc.strerror or str(exc)
        raise GuardError(f"{output}: cannot write in {base} ({reason})") from None
    os.close(fd)
    os.unlink(probe)


def check_memory(nbytes, what):
    """Refuse a request whose estimated memory exceeds :func:`pilefit.memory.available_memory`.

    Parameters
    ----------
    nbytes : float
        Estimated peak memory, bytes (the estimate's formula is documented where it is
        computed, e.g. :func:`pilefit.fit.pairs.fit_memory`, :func:`pilefit.render.render_memory`).
    what : str
        What needs it, for the message (``'--size 200000'``).
    """
    avail = memory.available_memory()  # looked up here: tests stand in a smaller machine
    if nbytes > avail:
        raise GuardError(f"{what} needs ~{format_bytes(nbytes)} of memory, more than the "
                         f"{format_bytes(avail)} available")


def check_finite_range(value, name, lo, hi):
    """``value`` must be a finite number in ``[lo, hi]``; GuardError naming the option otherwise."""
    v = float(value)
    if not (lo <= v <= hi):  # also false for NaN
        raise GuardError(f"{name} must be a finite number in [{lo:g}, {hi:g}], got {value!r}")
    return v


def check_register_memory(btf, knobs):
    """:func:`check_memory` for the parallax estimate of a whole BTF (:func:`pilefit.parallax.estimate_memory`).

    ``knobs`` the checked ``register`` knobs (their ``z_min``, ``z_max``, ``z_step``).
    """
    # deferred: the library loads when the command runs (pilefit --help and the parser stay fast)
    from ..parallax import estimate_memory

    need = estimate_memory(btf.width, btf.height, len(btf.views), (knobs["z_min"], knobs["z_max"]), knobs["z_step"])
    check_memory(need, f"the parallax estimate ({btf.width} x {btf.height} texels, {len(btf.views)} views)")


def check_fit_memory(options, btf, region=None, tile=32):
    """:func:`check_memory` for :func:`pilefit.fit.fit_btf` (estimate: :func:`pilefit.fit.pairs.fit_memory`).

    ``btf`` is an open :class:`pilefit.btf.BTF` (only its header is used), ``region`` the
    ``(x0, y0, w, h)`` block or None for the whole image.
    """
    # deferred: the library loads when the command runs (pilefit --help and the parser stay fast)
    from ..fit.pairs import fit_memory

    w, h = (btf.width, btf.height) if region is None else region[2:]
    need = fit_memory(options, w, h, len(btf.lights), len(btf.views), btf.n_channels, tile)
    knobs = ", ".join(f"{k}={options[k]}" for k in ("ndf_resolution", "ndf_samples", "n_pairs"))
    check_memory(need, f"the fit ({knobs}, tile {tile})")


def check_suffix(output, suffixes, what, option="-o"):
    """Refuse an output whose extension does not name the format written.

    Parameters
    ----------
    output : str or Path
        The output path.
    suffixes : sequence of str
        The accepted extensions, lower case with the dot (``(".exr",)``); compared ignoring case.
    what : str
        The format, for the message (``"an OpenEXR texture"``).

    Raises
    ------
    GuardError
        e.g. ``-o x.png: the output is an OpenEXR texture, but its extension is '.png'; give a
        .exr file name``.
    """
    suffix = Path(output).suffix
    if suffix.lower() not in suffixes:
        names = " or ".join(suffixes)
        has = f"its extension is {suffix!r}" if suffix else "it has no extension"
        raise GuardError(f"{option} {output}: the output is {what}, but {has}; give a {names} file name")


def check_outputs(output, side_files, inputs, option="-o"):
    """:func:`refuse_overwrite` and :func:`check_writable` for the side files of ``output``.

    Every file a command writes besides ``-o`` (a glTF's ``.bin``, PNGs, error map and
    parameter texture; the reports of ``pilefit post``) gets the checks ``-o`` gets: it must
    not be an input, must not be a device, FIFO or socket, and its folder must accept files.
    """
    for side in side_files:
        refuse_overwrite(side, inputs, option=option, side_of=output)
        check_writable(side)


#: Largest input read whole into memory, bytes, unless a command states its own limit.
MAX_READ_BYTES = 256 * 1024 * 1024

#: Largest stroke list ``pilefit brush --strokes`` reads, bytes (a JSON file: millions of strokes).
MAX_STROKES_BYTES = 64 * 1024 * 1024


def check_input_size(path, limit=MAX_READ_BYTES, option=None):
    """An input read whole must be a regular file of at most ``limit`` bytes.

    ``/dev/zero``, a FIFO or a huge file would otherwise be read without bound. A missing file
    passes (the reader reports it).

    Raises
    ------
    GuardError
        Not a regular file, or larger than ``limit`` (the message states the limit).
    """
    name = f"{option} {path}" if option else str(path)
    try:
        st = os.stat(path)
    except OSError:
        return
    if not stat.S_ISREG(st.st_mode):
        raise GuardError(f"{name}: not a regular file (a device, FIFO or socket); give a file")
    if st.st_size > limit:
        raise GuardError(f"{name}: {format_bytes(st.st_size)}, more than the {format_bytes(limit)} "
                         f"this input may have")
