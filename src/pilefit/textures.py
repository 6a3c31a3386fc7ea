"""The SVBRDF texture layout of SPEC section 2: read and write multi-channel OpenEXR.

A parameter set ("params") is a dict of arrays over texels, rows top to bottom as in
the BTF's images:

=========  ===========  =======================================================
key        shape        EXR channels
=========  ===========  =======================================================
kd         (H, W, 3)    kd.R kd.G kd.B   diffuse albedo, linear RGB
ks         (H, W, 3)    ks.R ks.G ks.B   specular albedo, linear RGB
basis      (H, W, 4)    basis.x .y .z .w unit Hamilton quaternion of [t b n]
sigma      (H, W, 2)    sigma.x sigma.y  SGGX standard deviations along t, b
psnr       (H, W)       psnr             angular-domain PSNR of the fit, dB
=========  ===========  =======================================================

The fit also writes scalar channels such as ``psnr_holdout`` (PSNR of the fit's prediction of
held-out pairs, dB; NaN = not measured), ``rmse``, ``valid`` (``docs/textures.md``), and, with
the light-transport terms (:mod:`pilefit.terms`), ``masking``, ``multiscatter``, ``lobe2`` and
the bit mask ``terms`` (stored as float32 like ``valid`` and ``model``: the layout has no integer
channels; absent channels mean 0). A file with any of the first three also records their formula
in the header (``pilefit.terms``, :data:`TERMS_CONVENTION`).

Any other key becomes extra channels with dotted names: a 2-D array ``name`` is the
channel ``name``; a 3-D array ``(H, W, C)`` gets the channels ``name.0 ... name.C-1``
unless ``name`` is in :data:`COMPONENTS`. Reading groups dotted channels back the same way.

Every file's header records the layout version and the conventions (:data:`CONVENTIONS`:
frame, quaternion order, units) and, when the writer states it, whether the bases are in the
canonical form of :func:`pilefit.post.canonical_form` (``pilefit.bases``: ``canonical`` or
``raw``). Files are written under a temporary name and renamed when complete.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import os
import re
import sys
import tempfile
import threading
from pathlib import Path

import numpy as np
import OpenEXR

from . import memory
from .atomic import atomic_path
from .post import is_canonical
from .terms import LOBE2_EXPONENT, MASKING_MU0, has_terms

__all__ = [
    "COMPONENTS", "REQUIRED", "write_texture", "read_texture", "channel_names", "TextureError",
    "save_params", "load_params", "LAYOUT_VERSION", "CONVENTIONS", "BASES", "POST_INPUTS", "TERMS_CONVENTION",
    "check_texture_memory", "DECODE_BYTES",
]

#: Version of the channel layout and conventions below (header attribute ``pilefit.layout``).
LAYOUT_VERSION = "2"

#: Header attributes every texture carries: how to read the channels without the code.
CONVENTIONS = {
    "pilefit.layout": LAYOUT_VERSION,
    "pilefit.frame": "tangent frame: x along the columns (right), y toward row 0 (up), z out of the "
                     "surface; rows top to bottom as in the BTF images",
    "pilefit.quaternion": "basis = unit Hamilton quaternion (x, y, z, w) of the rotation whose columns "
                          "are t, b, n (fiber tangent, bitangent, microflake normal)",
    "pilefit.model": "f(wi, wo) = ks D(h) / (4 (sigma(wo) cos_i + sigma(wi) cos_o)) + kd / pi, "
                     "SGGX S = R diag(sigma.x^2, sigma.y^2, 1) R^T",
    "pilefit.units": "kd, ks: linear RGB albedo (f in 1/sr); sigma: SGGX standard deviations along t, b "
                     "(1 along n, dimensionless); psnr, psnr_holdout: dB; stderr_angle: radians",
}

#: Header attribute ``pilefit.terms`` of a texture with the light-transport channels (:mod:`pilefit.terms`).
TERMS_CONVENTION = ("f = g(cos_i) g(cos_o) f_eq5' + multiscatter ks (1 + wi.wo) / (2 pi), "
                    f"g(mu) = 1 - masking exp(-max(mu, 0) / {MASKING_MU0:g}), f_eq5' = eq. 5 with the "
                    f"specular lobe ks ((1 - lobe2) D(sigma) + lobe2 D(sigma ** {LOBE2_EXPONENT:g})); terms: "
                    "bit mask of the terms kept (1 masking, 2 multiscatter, 4 lobe2) and requested but not "
                    "identifiable (8, 16, 32); absent channels mean 0")

#: Values of the ``pilefit.bases`` header attribute.
BASES = {
    "canonical": "canonical: n is the axis nearest +z with n.z >= 0, sigma.x <= sigma.y, tangents "
                 "oriented consistently within the state and aligned across states",
    "raw": "raw: the solver's bases, not post-processed (any of the equivalent labellings of S)",
}

#: Component suffixes of the grouped channels.
COMPONENTS = {
    "kd": ("R", "G", "B"),
    "ks": ("R", "G", "B"),
    "basis": ("x", "y", "z", "w"),
    "sigma": ("x", "y"),
    "stderr_kd": ("R", "G", "B"),
    "stderr_ks": ("R", "G", "B"),
    "stderr_sigma": ("x", "y"),
    "stderr_angle": ("t", "b", "n"),
}

#: Conventional order of the components of a group outside :data:`COMPONENTS` (an alphabetical
#: sort would read ``base.R .G .B`` as B, G, R).
_CONVENTIONAL = {c: i for i, c in enumerate(("R", "G", "B", "A", "x", "y", "z", "w", "p", "q"))}


def _component_rank(c):
    """Sort key of a channel's component: numbers in order, then :data:`_CONVENTIONAL`, then by name."""
    if c.isdigit():
        return (0, int(c), "")
    return (1, _CONVENTIONAL.get(c, len(_CONVENTIONAL)), c)


#: Keys every texture of the output contract has.
REQUIRED = ("kd", "ks", "basis", "sigma", "psnr")


class TextureError(ValueError):
    """A texture file or parameter set that does not follow the layout."""


def channel_names(key, arr):
    """EXR channel names for parameter ``key`` holding ``arr``."""
    arr = np.asarray(arr)
    if arr.ndim == 2:
        return [key]
    comps = COMPONENTS.get(key, tuple(str(i) for i in range(arr.shape[-1])))
    if len(comps) != arr.shape[-1]:
        raise TextureError(f"parameter {key!r} has {arr.shape[-1]} components, expected {len(comps)}")
    return [f"{key}.{c}" for c in comps]


def write_texture(path, params, half=(), attributes=None, require=REQUIRED, bases=None):
    """Write a parameter set to a multi-channel OpenEXR file, atomically.

    Parameters
    ----------
    path : str or Path
        Output ``.exr``; written under a temporary name (:func:`pilefit.atomic.atomic_path`) and renamed.
    params : dict of ndarray
        ``(H, W)`` or ``(H, W, C)`` arrays, see the module docstring.
    half : iterable of str
        Keys to store as half floats (default: everything float32).
    attributes : dict, optional
        Extra string attributes for the header (provenance, state name, ...).
    require : iterable of str
        Keys that must be present (default: the output contract, :data:`REQUIRED`).
    bases : {"canonical", "raw", None}
        Recorded as ``pilefit.bases`` (:data:`BASES`). ``"canonical"`` is checked per texel
        (:func:`pilefit.post.is_canonical` on the valid texels) and refused if it does not hold.
    """
    path = Path(path)
    missing = [k for k in require if k not in params]
    if missing:
        raise TextureError(f"{path}: missing parameters {missing}")
    if bases is not None and bases not in BASES:
        raise TextureError(f"{path}: bases must be one of {sorted(BASES)}, got {bases!r}")
    if bases == "canonical":
        ok = is_canonical(params)
        if "valid" in params:
            ok |= np.asarray(params["valid"]) == 0
        if not ok.all():
            raise TextureError(f"{path}: {int((~ok).sum())} texels are not in the canonical form "
                               "(run the post-processing first, or write them as raw)")
    shape = None
    channels = {}
    for key in sorted(params):
        arr = np.asarray(params[key])
        if arr.ndim not in (2, 3):
            raise TextureError(f"{path}: parameter {key!r} must be (H, W) or (H, W, C), got {arr.shape}")
        if shape is None:
            shape = arr.shape[:2]
        elif arr.shape[:2] != shape:
            raise TextureError(f"{path}: parameter {key!r} has size {arr.shape[:2]}, others {shape}")
        dt = np.float16 if key in half else np.float32
        names = channel_names(key, arr)
        planes = [arr] if arr.ndim == 2 else [arr[..., i] for i in range(arr.shape[-1])]
        for name, plane in zip(names, planes):
            channels[name] = np.ascontiguousarray(plane, dtype=dt)
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    terms = {"pilefit.terms": TERMS_CONVENTION} if has_terms(params) else {}
    for k, v in {**CONVENTIONS, **terms, **({"pilefit.bases": BASES[bases]} if bases else {}),
                 **(attributes or {})}.items():
        header[str(k)] = str(v)
    with atomic_path(path) as tmp, OpenEXR.File(header, channels) as f:
        try:
            f.write(str(tmp))
        except RuntimeError as exc:  # the OpenEXR bindings report I/O failures as RuntimeError
            raise TextureError(f"{path}: cannot write the texture ({exc})") from None


_OUTPUT_LOCK = threading.Lock()

#: How the OpenEXR bindings announce (on stdout) that reading the pixels failed.
_PIXEL_WARNING = "Exception raised reading pixel data for part"


@contextlib.contextmanager
def _library_output():
    """Collect what the OpenEXR bindings print while reading a file, instead of showing it.

    The Python layer prints warnings to ``sys.stdout``; the C library writes its error
    messages to file descriptor 2, which is pointed at a temporary file for the duration
    (output of other threads to stderr in that moment lands there too). Yields a
    ``StringIO`` holding both when the block ends.
    """
    buf = io.StringIO()
    with _OUTPUT_LOCK:  # one redirection at a time: threads (the viewer) would restore each other's
        saved = spool = None
        try:
            sys.stderr.flush()
            spool = tempfile.TemporaryFile()
            saved = os.dup(2)
            os.dup2(spool.fileno(), 2)
        except (OSError, ValueError, AttributeError):  # no usable fd 2: leave it alone
            saved = None
        try:
            with contextlib.redirect_stdout(buf):
                yield buf
        finally:
            if saved is not None:
                os.dup2(saved, 2)
                os.close(saved)
                spool.seek(0)
                buf.write(spool.read().decode("utf-8", errors="replace"))
            if spool is not None:
                spool.close()


#: Peak bytes of :func:`read_texture` per texel and channel: the decoded float32 plane, its
#: float32 copy and the stacked (H, W, C) array.
DECODE_BYTES = 12


def _declared_size(path):
    """``(width, height, channels)`` the header of ``path`` declares (its data window), or None
    when the header cannot be read (the full read then reports why)."""
    try:
        with _library_output(), OpenEXR.File(str(path), header_only=True) as f:
            header = dict(f.header())  # a copy: the file's own dict is emptied when it closes
        (x0, y0), (x1, y1) = (np.asarray(v, dtype=np.int64) for v in header["dataWindow"])
        return int(x1 - x0 + 1), int(y1 - y0 + 1), len(header["channels"])
    except Exception:  # noqa: BLE001 (the bindings raise many types for a bad header)
        return None


def check_texture_memory(path):
    """Refuse, from its header alone, a texture whose decoded pixels cannot fit in memory.

    The header's data window and channel count give the decoded size (:data:`DECODE_BYTES`
    per texel and channel), compared with :func:`pilefit.memory.available_memory`
    before a pixel is decoded: a small file may declare a huge image.

    Raises
    ------
    TextureError
        e.g. ``x.exr: declares 6144 x 6144 texels x 13 channels, ~5.9 GB to decode, more than
        the 4.0 GB available``.
    """
    size = _declared_size(path)
    if size is None:
        return
    w, h, c = size
    need = max(w, 0) * max(h, 0) * c * DECODE_BYTES
    avail = memory.available_memory()  # looked up here: tests stand in a smaller machine
    if need > avail:
        raise TextureError(f"{path}: declares {w} x {h} texels x {c} channels, ~{memory.format_bytes(need)} to "
                           f"decode, more than the {memory.format_bytes(avail)} available")


def read_texture(path, require=REQUIRED):
    """Read a texture written by :func:`write_texture` (or any EXR of that layout).

    Returns a dict of float32 arrays (``(H, W)`` or ``(H, W, C)``), grouped by the part of
    the channel name before the last dot, components in the :data:`COMPONENTS` order.
    Raises :class:`TextureError` naming the file for a missing, unreadable or incomplete file,
    and, before decoding, for one whose declared size cannot fit in memory
    (:func:`check_texture_memory`).
    """
    path = Path(path)
    if not path.is_file():
        raise TextureError(f"{path}: no such texture file")
    check_texture_memory(path)
    error = None
    with _library_output() as log:
        try:
            with OpenEXR.File(str(path), separate_channels=True) as f:
                chans = {name: np.asarray(ch.pixels) for name, ch in f.channels().items()}
                header = dict(f.header())
        except Exception as exc:  # the OpenEXR bindings raise RuntimeError / ValueError
            error = exc
    # what the library printed (corrupt chunks, truncated pixel data) is the better reason
    printed = [ln for ln in log.getvalue().splitlines() if ln.strip()]
    pixels_failed = any(_PIXEL_WARNING in ln for ln in printed)
    prefix = re.compile(rf"^.*{re.escape(_PIXEL_WARNING)} \d+ - ")
    said = [prefix.sub("", ln).replace(f"{path}: ", "") for ln in printed]
    said = list(dict.fromkeys(said))[:2]
    if error is not None or pixels_failed:
        reason = "; ".join(said) or str(error)
        raise TextureError(f"{path}: not a readable OpenEXR file ({reason})") from None
    groups: dict[str, dict[str, np.ndarray]] = {}
    for name, arr in chans.items():
        key, _, comp = name.rpartition(".")
        if not key:
            key, comp = name, ""
        groups.setdefault(key, {})[comp] = arr.astype(np.float32)
    out = {}
    for key, comps in groups.items():
        if list(comps) == [""]:
            out[key] = comps[""]
            continue
        order = COMPONENTS.get(key)
        if order is not None and set(order) != set(comps):  # e.g. basis.x .y .z without .w
            raise TextureError(f"{path}: channels {', '.join(f'{key}.{c}' for c in sorted(comps))} "
                               f"do not match the layout ({', '.join(f'{key}.{c}' for c in order)})")
        if order is None:  # a group outside the layout: numbered, then colour / vector order, then by name
            order = sorted(comps, key=_component_rank)
        out[key] = np.stack([comps[c] for c in order], axis=-1)
    missing = [k for k in require if k not in out]
    if missing:
        raise TextureError(f"{path}: missing channels for {missing}")
    out_attrs = {k: v for k, v in header.items() if isinstance(v, str)}
    if out_attrs:
        out["_attributes"] = out_attrs
    return out


#: Members of a parameter ``.npz`` that are not parameters: how arrays were narrowed, and the base file.
_STORED_AS, _BASE = "__pilefit_stored_as__", "__pilefit_base__"

#: The channels the post-processing (:func:`pilefit.post.postprocess_states`) computes with
#: (relabelling, sorting and turning the bases rescales and rotates them); every other channel
#: is passed through. The pipeline stores these exactly in the merged fit (``exact=``), so the
#: post-processed texture is the same bit for bit as from the unrounded fit.
POST_INPUTS = ("basis", "sigma")

#: Integer types for arrays of whole numbers stored at ``precision="texture"``, smallest first.
_WHOLE = (np.uint8, np.int8, np.uint16, np.int16, np.int32)


def _narrow(a):
    """``a`` at the precision of the textures: float32, or a small integer type for whole numbers.

    Returns the array to store (``a`` itself when nothing is gained or it would not be exact
    enough: a value beyond the float32 range keeps float64).
    """
    if a.dtype.kind != "f" or a.dtype.itemsize <= 4 or a.size == 0:
        return a
    finite = np.isfinite(a)
    if finite.all() and np.array_equal(a, np.round(a)) and not np.any(np.signbit(a) & (a == 0)):  # -0.0 too
        lo, hi = a.min(), a.max()
        for t in _WHOLE:
            if np.iinfo(t).min <= lo and hi <= np.iinfo(t).max:
                return a.astype(t)
    if np.abs(a[finite]).max(initial=0.0) > np.finfo(np.float32).max:
        return a
    return a.astype(np.float32)


def _fingerprint(arrays):
    """SHA-256 of the keys, dtypes, shapes and bytes of ``arrays`` (a dict), hex."""
    h = hashlib.sha256()
    for k in sorted(arrays):
        a = np.ascontiguousarray(arrays[k])
        h.update(f"{k}|{a.dtype.str}|{a.shape}|".encode())
        h.update(memoryview(a).cast("B"))
    return h.hexdigest()


def save_params(path, params, precision=None, exact=(), base=None):
    """Save a parameter set (or any dict of arrays) to a compressed ``.npz``, atomically.

    Written under a temporary name (:func:`pilefit.atomic.atomic_path`) and renamed, so a
    killed writer never leaves a file that looks finished. Keys starting with ``_`` (attributes) are skipped.
    :func:`load_params` reads every form below back to the same dict.

    Parameters
    ----------
    path : str or Path
        Output ``.npz``.
    params : dict of array_like
        Arrays over texels (``(H, W, ...)`` or ``(N, ...)``), see docs/developing.md.
    precision : {None, "texture"}
        None: every array as given (lossless). ``"texture"``: the precision the textures
        carry (:func:`write_texture` stores float32): float64 arrays as float32, and arrays
        of whole numbers (``valid``, ``converged``, ``model``, ``iterations``, ...) as the
        smallest integer type that holds them exactly; :func:`load_params` gives them back
        in their dtype (float64), so a texture written from the loaded set is the same bit
        for bit as one written from ``params``. The pipeline's state parameter sets use it.
    exact : iterable of str
        Keys stored as given whatever ``precision`` says (the merged fit: :data:`POST_INPUTS`).
    base : str or Path, optional
        A parameter file written before whose arrays equal some of ``params`` (the post-
        processed set and the fit it came from share every channel but the bases and sigma):
        those keys are not written again. The file records ``base``'s path relative to its
        own folder and a fingerprint of those arrays; :func:`load_params` reads them from
        ``base`` and refuses (naming both files) when it is gone or no longer holds them.
    """
    path = Path(path)
    arrays = {k: np.asarray(v) for k, v in params.items() if not str(k).startswith("_")}
    bad = [k for k, v in arrays.items() if v.dtype == object]
    if bad:
        raise TextureError(f"{path}: parameters {bad} are not numeric arrays")
    if precision not in (None, "texture"):
        raise TextureError(f"{path}: precision must be None or 'texture', got {precision!r}")
    exact = {exact} if isinstance(exact, str) else set(exact)
    meta = {}
    if precision == "texture":
        stored_as = {}
        for k, a in arrays.items():
            n = a if k in exact else _narrow(a)
            if n is not a:
                stored_as[k] = a.dtype.str
                arrays[k] = n
        if stored_as:
            meta[_STORED_AS] = stored_as
    if base is not None:
        base = Path(base)
        if os.path.abspath(base) == os.path.abspath(path):
            raise TextureError(f"{path}: a parameter file cannot be its own base")
        have = load_params(base)
        back = _restore(arrays, meta.get(_STORED_AS, {}))
        same = sorted(k for k, a in back.items() if k in have and have[k].dtype == a.dtype
                      and have[k].shape == a.shape and np.array_equal(have[k], a, equal_nan=a.dtype.kind == "f"))
        if same:
            rel = os.path.relpath(os.path.abspath(base), os.path.abspath(path.parent))
            meta[_BASE] = {"path": Path(rel).as_posix(), "keys": same,
                           "sha256": _fingerprint({k: have[k] for k in same})}
            for k in same:
                del arrays[k]
                meta.get(_STORED_AS, {}).pop(k, None)
    for k, v in meta.items():
        arrays[k] = np.array(json.dumps(v, sort_keys=True))
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        np.savez_compressed(f, **arrays)  # lossless (zlib): the state parameter sets are kept on disk


def _restore(arrays, stored_as):
    """The arrays of a file with the narrowed ones back in their dtypes (exact: float32 -> float64)."""
    return {k: (a.astype(np.dtype(stored_as[k])) if k in stored_as else a) for k, a in arrays.items()}


def load_params(path, require=(), _depth=0):
    """Load a parameter set written by :func:`save_params`: a dict of arrays.

    Narrowed arrays (``precision="texture"``) come back in their dtype, and the keys kept in
    a ``base`` file are read from it. Raises :class:`TextureError` naming the file if it is
    missing, not an ``.npz``, lacks one of the keys in ``require``, or its base file is gone
    or changed.
    """
    path = Path(path)
    if not path.is_file():
        raise TextureError(f"{path}: no such parameter file")
    try:
        with np.load(path, allow_pickle=False) as z:
            out = {k: z[k] for k in z.files}
        meta = {k: json.loads(str(out.pop(k))) for k in (_STORED_AS, _BASE) if k in out}
    except Exception as exc:  # zipfile.BadZipFile, ValueError, OSError, json.JSONDecodeError
        raise TextureError(f"{path}: not a readable .npz parameter file ({exc})") from exc
    out = _restore(out, meta.get(_STORED_AS, {}))
    if _BASE in meta:
        ref = meta[_BASE]
        base = Path(os.path.normpath(path.parent / ref["path"]))
        if _depth > 8:
            raise TextureError(f"{path}: too many base files in a row (a loop?)")
        try:
            have = load_params(base, _depth=_depth + 1)
        except TextureError as exc:
            raise TextureError(f"{path}: {len(ref['keys'])} of its channels are kept in {base}, which "
                               f"cannot be read ({exc}); run the step that wrote {path.name} again") from None
        kept = {k: have[k] for k in ref["keys"] if k in have}
        if len(kept) != len(ref["keys"]) or _fingerprint(kept) != ref["sha256"]:
            raise TextureError(f"{path}: {len(ref['keys'])} of its channels are kept in {base}, which "
                               f"has changed since {path.name} was written; run the step that wrote it again")
        out = {**kept, **out}
    missing = [k for k in require if k not in out]
    if missing:
        raise TextureError(f"{path}: missing parameters {missing}")
    return out
