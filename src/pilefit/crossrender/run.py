"""Run the cross-renderer comparison: export once per texture, render with every renderer, measure.

Used by ``benchmarks/cross_renderer.py`` and ``tests/test_cross_renderer.py``.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from ..atomic import write_text
from ..gltf.conventions import to_convention
from ..textures import write_texture
from . import exact, external, scene
from .material import write_glb
from .metrics import angle_difference, highlight_orientation, log_correlation, relative_rmse

__all__ = ["compare", "prepare", "render_all", "measure", "save", "GLTF_RENDERERS"]

#: Renderers of the exported glTF, compared with pilefit's evaluation of its parameters.
GLTF_RENDERERS = ("three.js", "Blender", "Sample Viewer")
_REQ = ("kd", "ks", "basis", "sigma")


def prepare(work, size, fit_path=None, crop=40, export_texels=4, rotation_deg=30.0, error_pairs=2000):
    """Write the textures and their exports into ``work``; returns the list of cases.

    Cases: one per synthetic angle (:data:`scene.ANGLES_DEG`, a uniform texture, its glTF
    exported from ``export_texels``^2 texels, rendered at ``size``^2 pixels), one with the 30-degree
    direction moved into ``anisotropyRotation`` (texture direction 0), and with ``fit_path`` a
    ``crop``^2 crop of a real fit (one pixel per texel). Each case: ``name``, ``params`` (eq. 5
    at the image's texel grid), ``exr``, ``glb`` (and ``glb_blender``: the Blender convention),
    ``theta`` (the exported glTF parameters), ``shape`` (h, w), ``angle`` (known or None).
    """
    from ..gltf.export import export_gltf

    work = Path(work)
    work.mkdir(parents=True, exist_ok=True)
    cases = []
    for a in scene.ANGLES_DEG:
        small = work / f"synthetic{int(a)}.exr"
        write_texture(small, scene.uniform_texture(export_texels, a), require=_REQ)
        cases.append({"name": f"synthetic {a:g} deg", "params": scene.uniform_texture(size, a), "exr": small,
                      "shape": (size, size), "angle": a})
    if fit_path is not None:
        p = scene.real_crop(fit_path, crop)
        real = work / "real.exr"
        write_texture(real, p, require=_REQ)
        cases.append({"name": f"real crop {crop} x {crop}", "params": p, "exr": real, "shape": (crop, crop),
                      "angle": None})
    for c in cases:
        stem = Path(c["exr"]).with_suffix("")
        export_gltf(c["exr"], f"{stem}.glb", error_pairs=error_pairs)
        c["glb"] = Path(f"{stem}.glb")
        c["theta"] = exact.read_gltf_params(f"{stem}.params.exr")
        c["glb_blender"] = write_glb(to_convention(c["theta"], "blender"), f"{stem}_blender.glb")
    # the direction as anisotropyRotation: texture direction 0, rotation 30 degrees (three.js #26967)
    base = next(c for c in cases if c["angle"] == rotation_deg)
    th = base["theta"].copy()
    th[..., 6] -= np.radians(rotation_deg)
    rot = dict(base, name=f"synthetic {rotation_deg:g} deg as anisotropyRotation",
               glb=write_glb(th, work / "rotation.glb", rotation=np.radians(rotation_deg)), glb_blender=None)
    cases.insert(len(scene.ANGLES_DEG), rot)
    return cases


def render_all(cases, work, js_dir, root, samples=8, sample_viewer=True, context=None):
    """Render every case with every renderer; ``case["images"]`` name -> (h, w, 3), ``case["skipped"]``.

    ``context``: an open playwright browser (context) for the browser renderers (default: their own)."""
    work = Path(work)
    timings, skipped, info = {}, {}, {}
    t = time.time()
    for c in cases:
        c["images"] = {"pilefit eq. 5": scene.render_eq5(c["params"], c["shape"], supersample=8)}
        c["images"]["glTF (pilefit)"] = exact.render_gltf_params(c["theta"], c["shape"])
    timings["pilefit"] = time.time() - t
    t = time.time()
    try:
        for i, c in enumerate(cases):
            if "anisotropyRotation" in c["name"]:
                continue
            tex = work / f"mitsuba_tex{i}.exr"
            write_texture(tex, c["params"], require=_REQ)
            c["images"]["Mitsuba"] = exact.render_mitsuba(tex, work / f"mitsuba{i}")
    except ImportError as exc:
        skipped["Mitsuba"] = f"mitsuba is not installed ({exc}): pip install '.[mitsuba]'"
    timings["Mitsuba"] = time.time() - t
    models = [(c["glb"], c["shape"][1], c["shape"][0]) for c in cases]
    runs = [("three.js", lambda: external.render_threejs(models, js_dir, context=context)),
            ("Blender", lambda: external.render_blender(models + [(c["glb_blender"], c["shape"][1], c["shape"][0])
                                                                  for c in cases if c["glb_blender"]],
                                                        root, work / "blender", samples=samples))]
    if sample_viewer:
        runs.append(("Sample Viewer", lambda: external.render_sample_viewer(models, js_dir, work / "sv",
                                                                            context=context)))
    else:
        skipped["Sample Viewer"] = external.SAMPLE_VIEWER_SKIP
    for name, fn in runs:
        t = time.time()
        try:
            images, info[name] = fn()
        except external.ToolMissing as exc:
            skipped[name] = str(exc)
            continue
        timings[name] = time.time() - t
        for c, img in zip(cases, images):
            c["images"][name] = img
        if name == "Blender":
            for c, img in zip([c for c in cases if c["glb_blender"]], images[len(cases):]):
                c["images"]["Blender (blender convention)"] = img
    return {"timings": timings, "skipped": skipped, "info": info}


def measure(cases):
    """Metrics per case and renderer: a list of dict rows (see ``docs/gltf.md``)."""
    rows = []
    for c in cases:
        imgs = c["images"]
        ref_g, ref_e = imgs["glTF (pilefit)"], imgs["pilefit eq. 5"]
        for name, img in imgs.items():
            ref = ref_e if name in ("pilefit eq. 5", "Mitsuba") else ref_g
            ang, elong = highlight_orientation(img)
            row = {"case": c["name"], "renderer": name,
                   "reference": "pilefit eq. 5" if ref is ref_e else "glTF (pilefit)",
                   "log_corr": log_correlation(img, ref), "mean_ratio": float(img.mean() / ref.mean()),
                   "angle_deg": ang, "elongation": elong}
            if c["angle"] is not None:
                row["angle_vs_reference_deg"] = angle_difference(ang, highlight_orientation(ref)[0])
                row["angle_vs_known_deg"] = angle_difference(ang, c["angle"])
            if name == "Mitsuba":
                row["rel_rmse"] = relative_rmse(img, ref)
            rows.append(row)
    return rows


def compare(work, size=64, fit_path=None, crop=48, samples=16, sample_viewer=True, js_dir=None, log=None,
            context=None):
    """Export, render and measure: :func:`prepare`, :func:`render_all`, :func:`measure` in a row.

    Parameters
    ----------
    work : path            scratch folder (the textures, exports and renderer files).
    size : int             image side of the synthetic cases, pixels.
    fit_path : path        the real texture (``.npz`` fit or pilefit ``.exr``; None: synthetic only).
    crop : int             side of its crop, texels (= pixels).
    samples : int          Cycles samples per pixel.
    sample_viewer : bool   also run the Khronos Sample Viewer (about a minute in software WebGL).
    js_dir : path          the npm tools and pages (default: the repository's ``tests/js``).
    log : callable         progress messages.
    context : playwright browser (context), optional   for the browser renderers (:func:`render_all`).

    Returns
    -------
    (cases, rows, run) : the cases with their images, the metric rows, and ``run`` (dict:
    ``timings`` s per renderer, ``skipped`` renderer -> reason, ``info`` renderer -> material).
    """
    log = log or (lambda msg: None)
    root = Path(__file__).resolve().parents[3]
    js_dir = Path(js_dir) if js_dir is not None else root / "tests" / "js"
    t0 = time.time()
    cases = prepare(work, size, fit_path, crop=crop)
    log(f"exported {len(cases)} cases in {time.time() - t0:.1f} s; rendering")
    res = render_all(cases, work, js_dir, root, samples=samples, sample_viewer=sample_viewer, context=context)
    for name, why in res["skipped"].items():
        log(f"{name} skipped: {why}")
    res["timings"]["export"] = time.time() - t0 - sum(res["timings"].values())
    return cases, measure(cases), res


def save(out, cases, rows, res, real_title="real fit, crop"):
    """Write ``cross_renderer.json`` (rows, timings, skipped) and the figures into folder ``out``.

    ``cross_synthetic.png``: the synthetic cases; ``cross_real.png``: the real crop (when there is
    one). Returns the list of paths written.
    """
    from .figure import comparison_figure

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    doc = {"rows": rows, "timings_s": {k: round(v, 1) for k, v in res["timings"].items()},
           "skipped": res["skipped"], "info": res["info"]}
    paths = [out / "cross_renderer.json"]
    write_text(paths[0], json.dumps(doc, indent=1) + "\n")
    skipped = f" (not run: {', '.join(res['skipped'])})" if res["skipped"] else ""
    syn = [c for c in cases if c["angle"] is not None]
    paths.append(comparison_figure(syn, out / "cross_synthetic.png",
                                   "synthetic uniform anisotropic texture, highlight at 0 / 30 / 90 deg "
                                   f"(point light, orthographic){skipped}"))
    real = [c for c in cases if c["angle"] is None]
    if real:
        paths.append(comparison_figure(real, out / "cross_real.png", real_title + skipped))
    return paths
