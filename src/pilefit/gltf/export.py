"""``pilefit export TEX.exr --to gltf -o OUT.gltf|OUT.glb``: a glTF 2.0 plane with the fitted material.

What is written
---------------
* ``OUT.glb`` (everything embedded) or ``OUT.gltf`` with ``OUT.bin`` and the PNG textures
  ``OUT_<map>.png`` beside it: one UV-mapped plane (POSITION, NORMAL, TANGENT, TEXCOORD_0; the
  texture's columns along +x, row 0 at +y, normal +z, width 1 with the texture's aspect ratio)
  carrying one material: metal-rough (``baseColorTexture`` sRGB, ``metallicRoughnessTexture``
  G = roughness, B = metallic), ``normalTexture`` (tangent space, +y toward row 0, which is the
  glTF convention with these tangents), ``KHR_materials_anisotropy`` (``anisotropyTexture``: RG the
  direction of increased roughness, B the strength; strength factor 1, rotation 0) and
  ``KHR_materials_sheen`` (one RGBA texture: RGB ``sheenColorTexture`` sRGB, A
  ``sheenRoughnessTexture``; factors 1) and ``KHR_materials_specular`` (one RGBA texture: RGB
  ``specularColorTexture`` sRGB, A ``specularTexture``; ``specularColorFactor`` 25, so the
  dielectric's F0 is the texture's colour times the A factor, and F90 the A factor;
  :mod:`pilefit.gltf.images`). Written with pygltflib (``pip install .[gltf]``).
  The material's ``extras.pilefit`` holds the error summary.
* ``OUT.error.png``: the per-texel approximation error map (dB, colour bar), beside the fit PSNR
  of eq. 5 when the texture has one.

A texture with any of the light-transport channels ``masking``, ``multiscatter``, ``lobe2``
(:data:`pilefit.terms.TERM_CHANNELS`) is fitted as the full material, eq. 5 with those terms
(:func:`pilefit.gltf.fit.eq5_values`), and the error is measured against that; glTF has no
extension for any of them, so the standard material absorbs them as well as it can
(``docs/gltf.md``).
* ``OUT.params.exr``: the glTF parameters as the textures store them (8-bit, decoded) as float
  channels (:data:`PARAM_NAMES`) and the channels ``error_db`` and ``rmse`` of that material.

The error is that of the material as written (after the 8-bit quantisation of the textures),
not of the fit's float parameters.

Every file is written under a temporary name, and all are renamed together at the end
(:func:`pilefit.atomic.atomic_paths`): a failed or interrupted export (a full disk, Ctrl-C)
leaves none of them. Bad input (not a file, missing
channels, NaN / Inf maps, an unknown output extension) raises :class:`GltfExportError` before
anything is written.
"""

from __future__ import annotations

import struct
import sys
import time
from pathlib import Path

import numpy as np

from ..atomic import atomic_paths, final_names, temporary_name
from ..btf.directions import from_spherical
from ..diagnostics import to_srgb
from ..diagnostics._common import _figure, _save
from ..model import luminance
from ..params import check_params
from ..progress import Progress
from ..terms import TERM_CHANNELS, has_terms
from ..textures import TextureError, read_texture, write_texture
from . import fit as gfit
from .brdf import PARAM_NAMES
from .conventions import check_convention, to_convention
from .images import MAP_NAMES, SPECULAR_COLOR_FACTOR, decode_images, material_images, png_bytes
from .invalid import invalid_summary, invalid_texels, with_fallback  # texels written as the fit's fallback
from .summary import export_summary, ring_table

__all__ = ["GltfExportError", "export_command", "export_gltf", "material_images", "plot_error_map",
           "EXTENSIONS", "shaded_images", "decode_images", "MAP_NAMES", "output_files"]

EXTENSIONS = ("KHR_materials_anisotropy", "KHR_materials_sheen", "KHR_materials_specular")
_NEEDED = {"kd": 3, "ks": 3, "basis": 4, "sigma": 2}

class GltfExportError(ValueError):
    """Input or output the glTF export cannot use (names the file and the problem)."""


def output_files(output):
    """Every file the export of ``output`` (``.gltf`` or ``.glb``) writes, ``output`` first.

    ``.glb``: the file, ``OUT.error.png``, ``OUT.params.exr``; ``.gltf`` also ``OUT.bin`` and the
    PNG maps ``OUT_<map>.png`` (:data:`MAP_NAMES`). The command checks all of them before any
    work (none may be an input) and writes them together (:func:`pilefit.atomic.atomic_paths`).
    """
    output = Path(output)
    stem = output.stem
    files = [output]
    if output.suffix.lower() != ".glb":
        files += [output.with_name(f"{stem}_{name}.png") for name in MAP_NAMES]
        files.append(output.with_name(f"{stem}.bin"))
    return files + [output.with_name(f"{stem}.error.png"), output.with_name(f"{stem}.params.exr")]


def _check_paths(texture_path, output):
    texture_path = Path(texture_path)
    output = Path(output)
    if texture_path.is_dir():
        raise GltfExportError(f"{texture_path}: is a directory, not a texture file (give one .exr written by pilefit)")
    if not texture_path.is_file():
        raise GltfExportError(f"{texture_path}: no such texture file")
    if output.suffix.lower() not in (".gltf", ".glb"):
        raise GltfExportError(f"{output}: unknown output extension {output.suffix or '(none)'!r}; use .gltf or .glb")
    if output.is_dir():
        raise GltfExportError(f"{output}: is a directory; give a .gltf or .glb file name")
    return texture_path, output


def load_texture(texture_path):
    """Read and check the eq. 5 maps of a pilefit texture: dict of (H, W, C) float64 arrays
    (with the light-transport channels ``masking``, ``multiscatter``, ``lobe2`` (H, W) where the
    texture has them, and ``psnr``)."""
    path = Path(texture_path)
    try:
        tex = read_texture(path, require=tuple(_NEEDED))
    except TextureError as exc:
        raise GltfExportError(str(exc)) from exc
    try:
        tex, bad = with_fallback(tex, invalid_texels(tex), where=path)
        check_params(tex, where=str(path), require=tuple(_NEEDED), valid_only=False, unit_basis=False)
    except ValueError as exc:
        raise GltfExportError(str(exc)) from None
    out = {key: np.asarray(tex[key], dtype=np.float64) for key in _NEEDED}
    out["invalid"] = bad
    for key in TERM_CHANNELS.values():  # the light-transport terms: the fit's target includes them
        if key in tex:
            out[key] = np.asarray(tex[key], dtype=np.float64)
    if "psnr" in tex:
        out["psnr"] = np.asarray(tex["psnr"], dtype=np.float64)
    return out


def shaded_images(params, theta, light, view):
    """``f cos`` of eq. 5 and of the fitted glTF material for one light and view, one texel per pixel.

    ``params``: eq. 5 maps (H, W, C); ``theta`` (H, W, 17); ``light``, ``view``: unit 3-vectors in
    the tangent frame. Returns two (H, W, 3) linear RGB images.
    """
    H, W = theta.shape[:2]
    flat = {k: np.asarray(params[k], dtype=np.float64).reshape(H * W, -1) for k in ("kd", "ks", "basis", "sigma")}
    flat.update({k: np.asarray(params[k], dtype=np.float64).reshape(H * W) for k in gfit.material_keys(params)
                 if k not in flat})
    l = np.asarray(light, dtype=np.float64).reshape(1, 3)
    v = np.asarray(view, dtype=np.float64).reshape(1, 3)
    eq5 = gfit.eq5_values(flat, l, v)[:, 0]
    approx = gfit.eval_pairs(theta.reshape(H * W, -1), np.concatenate([l, v]), np.array([0]), np.array([1]))[:, 0]
    return eq5.reshape(H, W, 3), approx.reshape(H, W, 3)


def plot_error_map(error_db, path, fit_psnr=None, title_prefix="", params=None, theta=None,
                   light_deg=(45.0, 30.0), view_deg=(0.0, 0.0)):
    """The report figure: per-texel approximation error (dB) and what it looks like.

    Top row: the eq. 5 fit PSNR against the data (if the texture has one) and the glTF
    approximation error against eq. 5 (with the light-transport terms where ``params`` has any
    of ``masking``, ``multiscatter``, ``lobe2``), on one colour scale, plus their histograms. Bottom row
    (when ``params`` and ``theta`` are given): eq. 5 and the fitted glTF material shaded for one
    light and view (``(theta, phi)`` in degrees, one texel per pixel, the same exposure), and
    their difference.
    """
    err = np.asarray(error_db, dtype=np.float64)
    # the reference: eq. 5, or eq. 5 with the light-transport terms where the texture has them
    ref = "eq. 5 + terms" if params is not None and has_terms(params) else "eq. 5"
    panels = [(err, f"glTF material vs {ref}")]
    if fit_psnr is not None:
        panels.insert(0, (np.asarray(fit_psnr, dtype=np.float64), "eq. 5 fit vs data (fit PSNR)"))
    vals = np.concatenate([p[0][np.isfinite(p[0])] for p in panels])
    lo, hi = np.percentile(vals, [1, 99]) if vals.size else (0.0, 1.0)
    hi = hi if hi > lo else lo + 1
    shade = params is not None and theta is not None
    fig, axes = _figure(3, 2 if shade else 1, size=4.0)
    for ax, (img, name) in zip(axes[0], panels):
        im = ax.imshow(np.ma.masked_invalid(img), cmap="magma", vmin=lo, vmax=hi, interpolation="nearest")
        fig.colorbar(im, ax=ax, shrink=0.85, label="dB: 20 log10(max / RMSE)")
        ax.set_xticks([])
        ax.set_yticks([])
        ax.set_title(f"{name}\nmedian {np.nanmedian(img):.1f} dB, 5th pct {np.nanpercentile(img, 5):.1f} dB",
                     fontsize=9)
    for ax in axes[0, len(panels):-1]:
        ax.set_axis_off()
    ax = axes[0, -1]
    bins = np.linspace(lo, hi, 40)
    for img, name in panels:
        ax.hist(np.clip(img[np.isfinite(img)], lo, hi), bins=bins, histtype="step", label=name)
    ax.set_xlabel("dB")
    ax.set_ylabel("texels")
    ax.legend(fontsize=7)
    ax.set_title("histograms (1st-99th percentile range; the end bins collect the rest)", fontsize=8)
    if shade:
        light = from_spherical(np.radians(light_deg[0]), np.radians(light_deg[1]))
        view = from_spherical(np.radians(view_deg[0]), np.radians(view_deg[1]))
        a, b = shaded_images(params, np.asarray(theta), light, view)
        scale = float(np.percentile(luminance(a), 99)) or 1.0
        where = f"light ({light_deg[0]:g}, {light_deg[1]:g}) deg, view ({view_deg[0]:g}, {view_deg[1]:g}) deg"
        for ax, img, name in ((axes[1, 0], a, ref), (axes[1, 1], b, "fitted glTF material")):
            ax.imshow(to_srgb(img, scale=scale), interpolation="nearest")
            ax.set_xticks([])
            ax.set_yticks([])
            ax.set_title(f"{name}: f cos,{' ' if ref == 'eq. 5' else chr(10)}{where}", fontsize=8)
        diff = luminance(b) - luminance(a)
        m = float(np.max(np.abs(diff))) or 1.0
        im = axes[1, 2].imshow(diff / scale, cmap="coolwarm", vmin=-m / scale, vmax=m / scale, interpolation="nearest")
        fig.colorbar(im, ax=axes[1, 2], shrink=0.85,
                     label="luminance difference / eq. 5 99th pct" if ref == "eq. 5" else "luminance difference / 99th pct")
        axes[1, 2].set_xticks([])
        axes[1, 2].set_yticks([])
        axes[1, 2].set_title(f"glTF - {ref} (luminance)", fontsize=9)
    fig.suptitle(f"{title_prefix}per-texel approximation error over the Dome 1 pairs (higher is better)", fontsize=10)
    return _save(fig, path)


# --------------------------------------------------------------------------- the glTF


def _plane(width, height):
    """Vertex arrays of the plane: positions, normals, tangents, uvs (4, .) float32; indices (6,) uint16."""
    w, h = 0.5 * width, 0.5 * height
    pos = np.array([[-w, -h, 0], [w, -h, 0], [w, h, 0], [-w, h, 0]], dtype=np.float32)
    nrm = np.tile(np.array([0, 0, 1], np.float32), (4, 1))
    tan = np.tile(np.array([1, 0, 0, 1], np.float32), (4, 1))
    uv = np.array([[0, 1], [1, 1], [1, 0], [0, 0]], dtype=np.float32)  # v = 0 at row 0 (top, +y)
    idx = np.array([0, 1, 2, 0, 2, 3], dtype=np.uint16)
    return pos, nrm, tan, uv, idx


def build_gltf(theta, summary, images_png, embed, stem):
    """A pygltflib ``GLTF2`` of the plane and material, and the binary buffer.

    ``images_png``: dict name -> PNG bytes (:func:`material_images` order); ``embed``: put the
    images into the buffer (``.glb``) or refer to ``<stem>_<name>.png``. Returns ``(gltf, blob)``.
    """
    # optional dependency: pygltflib (pip install pilefit[gltf])
    import pygltflib as g

    H, W = theta.shape[:2]
    width, height = (1.0, H / W) if W >= H else (W / H, 1.0)
    pos, nrm, tan, uv, idx = _plane(width, height)
    blob = bytearray()
    views = []

    def add_view(data, target=None):
        while len(blob) % 4:
            blob.append(0)
        views.append(g.BufferView(buffer=0, byteOffset=len(blob), byteLength=len(data), target=target))
        blob.extend(data)
        return len(views) - 1

    accessors = []

    def add_accessor(arr, typ, ctype, target, minmax=False):
        v = add_view(arr.tobytes(), target)
        acc = g.Accessor(bufferView=v, componentType=ctype, count=len(arr), type=typ)
        if minmax:
            acc.min = arr.min(axis=0).astype(float).tolist()
            acc.max = arr.max(axis=0).astype(float).tolist()
        accessors.append(acc)
        return len(accessors) - 1

    a_pos = add_accessor(pos, g.VEC3, g.FLOAT, g.ARRAY_BUFFER, minmax=True)
    a_nrm = add_accessor(nrm, g.VEC3, g.FLOAT, g.ARRAY_BUFFER)
    a_tan = add_accessor(tan, g.VEC4, g.FLOAT, g.ARRAY_BUFFER)
    a_uv = add_accessor(uv, g.VEC2, g.FLOAT, g.ARRAY_BUFFER)
    a_idx = add_accessor(idx, g.SCALAR, g.UNSIGNED_SHORT, g.ELEMENT_ARRAY_BUFFER)

    names = list(MAP_NAMES)
    images = []
    for name in names:
        if embed:
            images.append(g.Image(bufferView=add_view(images_png[name]), mimeType="image/png", name=name))
        else:
            images.append(g.Image(uri=f"{stem}_{name}.png", name=name))
    while len(blob) % 4:
        blob.append(0)
    tex = {name: i for i, name in enumerate(names)}
    textures = [g.Texture(sampler=0, source=i, name=name) for i, name in enumerate(names)]
    # the specular colour (sRGB) as a texture of its own on the same image: a renderer that makes one
    # GPU texture per glTF texture must not decode it as the factor's linear alpha (Sample Viewer 1.1)
    textures.append(g.Texture(sampler=0, source=tex["specular"], name="specularColor"))
    material = g.Material(
        name="pilefit",
        pbrMetallicRoughness=g.PbrMetallicRoughness(
            baseColorFactor=[1.0, 1.0, 1.0, 1.0], baseColorTexture=g.TextureInfo(index=tex["baseColor"]),
            metallicFactor=1.0, roughnessFactor=1.0,
            metallicRoughnessTexture=g.TextureInfo(index=tex["metallicRoughness"])),
        normalTexture=g.NormalMaterialTexture(index=tex["normal"], scale=1.0),
        extensions={
            "KHR_materials_anisotropy": {"anisotropyStrength": 1.0, "anisotropyRotation": 0.0,
                                         "anisotropyTexture": {"index": tex["anisotropy"]}},
            "KHR_materials_sheen": {"sheenColorFactor": [1.0, 1.0, 1.0], "sheenRoughnessFactor": 1.0,
                                    "sheenColorTexture": {"index": tex["sheen"]},
                                    "sheenRoughnessTexture": {"index": tex["sheen"]}},
            "KHR_materials_specular": {"specularFactor": 1.0, "specularTexture": {"index": tex["specular"]},
                                       "specularColorFactor": [SPECULAR_COLOR_FACTOR] * 3,
                                       "specularColorTexture": {"index": len(textures) - 1}},
        },
        extras={"pilefit": summary},
    )
    gltf = g.GLTF2(
        asset=g.Asset(version="2.0", generator="pilefit (glTF material fitted per texel to eq. 5)"),
        scene=0,
        scenes=[g.Scene(nodes=[0])],
        nodes=[g.Node(mesh=0, name="pilefit_plane")],
        meshes=[g.Mesh(name="plane", primitives=[g.Primitive(
            attributes=g.Attributes(POSITION=a_pos, NORMAL=a_nrm, TANGENT=a_tan, TEXCOORD_0=a_uv),
            indices=a_idx, material=0, mode=g.TRIANGLES)])],
        materials=[material],
        textures=textures,
        images=images,
        samplers=[g.Sampler(magFilter=g.LINEAR, minFilter=g.LINEAR, wrapS=g.CLAMP_TO_EDGE, wrapT=g.CLAMP_TO_EDGE)],
        accessors=accessors,
        bufferViews=views,
        buffers=[g.Buffer(byteLength=len(blob), uri=None if embed else f"{stem}.bin")],
        extensionsUsed=list(EXTENSIONS),
    )
    return gltf, bytes(blob)


def _glb_bytes(gltf, blob):
    """Assemble a GLB container (header, JSON chunk padded with spaces, BIN chunk padded with zeros)."""
    js = gltf.to_json(separators=(",", ":")).encode("utf-8")
    js += b" " * (-len(js) % 4)
    bin_ = blob + b"\0" * (-len(blob) % 4)
    total = 12 + 8 + len(js) + 8 + len(bin_)
    return (struct.pack("<4sII", b"glTF", 2, total) + struct.pack("<I4s", len(js), b"JSON") + js
            + struct.pack("<I4s", len(bin_), b"BIN\0") + bin_)


#: Texels per block of the fit (:func:`fit_in_blocks`): enough for every core, few seconds each.
BLOCK_TEXELS = 256


def fit_in_blocks(tex, progress=None, block_texels=None, **kw):
    """:func:`pilefit.gltf.fit.fit_texture` over blocks of whole rows, ``progress(done, total)``
    (texels) after each: the same result (every step is per texel, the pairs are seeded).

    ``kw`` go to ``fit_texture``; the blocks hold ``max(1, block_texels // W)`` rows
    (default :data:`BLOCK_TEXELS`).
    """
    H, W = tex["kd"].shape[:2]
    rows = max(1, int(BLOCK_TEXELS if block_texels is None else block_texels) // W)
    if progress:
        progress(0, H * W)
    parts = []
    for r in range(0, H, rows):
        block = {k: v[r:r + rows] if isinstance(v, np.ndarray) and v.shape[:2] == (H, W) else v
                 for k, v in tex.items()}
        parts.append(gfit.fit_texture(block, **kw))
        if progress:
            progress(min(r + rows, H) * W, H * W)
    if len(parts) == 1:
        return parts[0]
    return {k: parts[0][k] if k == "ring_deg" else np.concatenate([p[k] for p in parts], 0) for k in parts[0]}


def export_gltf(texture_path, output, n_pairs=384, max_iter=40, error_pairs=None, log=None, progress=None,
                anisotropy_convention="khr"):
    """Fit the glTF material to a pilefit texture and write the glTF (see the module docstring).

    Parameters
    ----------
    texture_path : path   pilefit SVBRDF texture (.exr).
    output : path         ``.gltf`` or ``.glb``.
    n_pairs, max_iter     fit settings (:func:`pilefit.gltf.fit.fit_texture`).
    error_pairs : int, optional   pairs for the error map (default all 22,801 Dome 1 pairs).
    log : callable, optional      progress messages.
    progress : callable, optional ``progress(done, total)``: texels fitted so far (:func:`fit_in_blocks`).
    anisotropy_convention : str   ``khr`` or ``blender`` (:mod:`pilefit.gltf.conventions`); the
                          error and ``OUT.params.exr`` are those of the KHR material either way.

    Returns
    -------
    dict: ``paths`` (written files), ``median_error_db``, ``seconds``, ``result`` (the fit), ``summary`` (extras).
    """
    texture_path, output = _check_paths(texture_path, output)
    try:
        import pygltflib  # noqa: F401  (optional dependency: is it installed?)
    except ImportError as exc:
        raise GltfExportError("the glTF export needs pygltflib: pip install 'pilefit[gltf]'") from exc
    check_convention(anisotropy_convention)
    tex = load_texture(texture_path)
    H, W = tex["kd"].shape[:2]
    t0 = time.time()
    if log:
        log(f"fitting the glTF material to {H * W} texels of {texture_path} ...")
    res = fit_in_blocks(tex, progress, n_pairs=n_pairs, max_iter=max_iter, error_pairs=error_pairs,
                        decode=lambda th: decode_images(material_images(th)))
    theta = res["theta"]  # as the 8-bit textures store it: what a renderer gets
    err = res["error_db"] = np.where(tex["invalid"], np.nan, res["error_db"])
    res["ring_error_db"][tex["invalid"]] = np.nan
    seconds = time.time() - t0
    summary = dict(export_summary(texture_path.name, tex, res, n_pairs), anisotropy_convention=anisotropy_convention,
                   **invalid_summary(tex["invalid"]))
    if log and tex["invalid"].any():
        log(f"{texture_path}: {summary['invalid_texels']} invalid texels written as {summary['invalid_texels_written_as']}")
    imgs = material_images(to_convention(res["theta_fit"], anisotropy_convention))
    pngs = {k: png_bytes(v) for k, v in imgs.items()}
    embed = output.suffix.lower() == ".glb"
    gltf, blob = build_gltf(theta, summary, pngs, embed, output.stem)
    if embed:
        contents = [_glb_bytes(gltf, blob)]
    else:
        contents = [gltf.to_json(indent=1).encode("utf-8"), *(pngs[k] for k in MAP_NAMES), blob]
    chans = {name: theta[..., i].astype(np.float32) for i, name in enumerate(PARAM_NAMES)}
    chans["error_db"] = err.astype(np.float32)
    chans["rmse"] = res["rmse"].astype(np.float32)
    paths = output_files(output)
    try:
        with atomic_paths(paths) as tmps:  # every file or none (a full disk, Ctrl-C)
            for tmp, data in zip(tmps, contents):
                tmp.write_bytes(data)
            plot_error_map(err, tmps[-2], tex.get("psnr"), title_prefix=f"{texture_path.name}: ",
                           params=tex, theta=theta)
            write_texture(tmps[-1], chans, require=(), attributes={"source": texture_path.name,
                                                                   "pilefit_gltf_pairs": str(n_pairs)})
    except (OSError, TextureError) as exc:
        reason = getattr(exc, "strerror", None) or final_names(exc, map(temporary_name, paths), paths)
        raise GltfExportError(f"{output}: cannot write the export ({reason}); none of its "
                              f"{len(paths)} files was kept") from None
    return {"paths": paths, "median_error_db": float(np.nanmedian(err)), "seconds": seconds, "result": res, "summary": summary}


def export_command(texture_path, output, args):
    """``pilefit export ... --to gltf``: entry point called by :mod:`pilefit.commands.export`."""
    quiet = bool(getattr(args, "quiet", False))
    log = None if quiet else (lambda msg: print(msg, file=sys.stderr))

    progress = Progress(f"glTF fit {texture_path}", quiet=quiet)
    try:
        out = export_gltf(texture_path, output, log=log, progress=progress,
                          anisotropy_convention=getattr(args, "anisotropy_convention", None) or "khr")
    finally:
        progress.close()
    err = out["result"]["error_db"]
    print(f"wrote {out['paths'][0]} (+ {', '.join(p.name for p in out['paths'][1:])}): median approximation "
          f"error {np.nanmedian(err):.2f} dB (5th pct {np.nanpercentile(err, 5):.2f} dB) over "
          f"{np.count_nonzero(np.isfinite(err))} texels, "
          f"fit {out['seconds']:.1f} s; per view zenith ring (extras.pilefit.error_by_view_ring):\n"
          + "\n".join(ring_table(out["summary"])))
    return 0
