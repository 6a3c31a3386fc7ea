"""PyVista off-screen scenes of the diagnostics: PNG screenshots and offline interactive HTML.

A scene is built once and written twice: a PNG (the report shows it) and a self-contained
HTML page (vtk.js viewer and the scene data inlined, no network) that the report links. The
HTML export serialises the VTK render window with ``trame-vtk``'s serializers (the format of
its offline viewer, ``trame_vtk/tools/static_viewer.html``); text actors are not part of that
format, so the page carries the title, axes and legend as an HTML overlay.
"""

from __future__ import annotations

import html
import io
import json
import os
import zipfile
from pathlib import Path

import numpy as np

from pilefit.atomic import atomic_path

__all__ = ["offscreen_backend", "new_plotter", "add_title", "add_triad", "write_scene"]


def offscreen_backend():
    """Choose VTK's off-screen OpenGL window before the first render window is made.

    Without a display (no ``DISPLAY`` / ``WAYLAND_DISPLAY``) VTK's default X window first tries
    the X server, prints "bad X server connection" and only then falls back to EGL. Naming the
    EGL window up front (``VTK_DEFAULT_OPENGL_WINDOW``, read by VTK >= 9.4 when a window is
    created) skips the failed attempt. A value the user set is kept. Returns the value in use
    (None when a display is present and nothing was set).
    """
    if os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"):
        return os.environ.get("VTK_DEFAULT_OPENGL_WINDOW")
    return os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")


def new_plotter(window_size):
    """An off-screen PyVista plotter on a white background (no display needed)."""
    offscreen_backend()
    # deferred: PyVista (VTK, ~1 s to import) only when a 3-D scene is drawn
    import pyvista as pv

    plotter = pv.Plotter(off_screen=True, window_size=list(window_size))
    plotter.set_background("white")
    return plotter


def add_title(plotter, lines):
    """Title lines at the top left of the PNG (black; the first, which names the state, larger)."""
    plotter.add_text(lines[0], font_size=13, color="black", position="upper_left")
    if len(lines) > 1:  # below the first line: VTK places each text by its box, so pad with blank lines
        plotter.add_text("\n\n" + "\n".join(lines[1:]), font_size=10, color="black", position="upper_left")


def add_triad(plotter, origin, length, labels=("x", "y", "z")):
    """An axis triad as geometry: red x, green y, blue z arrows from ``origin`` (texture frame),
    with their labels; part of the scene, so it is in the PNG and in the interactive page."""
    # deferred: PyVista (VTK, ~1 s to import) only when a 3-D scene is drawn
    import pyvista as pv

    origin = np.asarray(origin, dtype=np.float64)
    colours = ("#d62728", "#2ca02c", "#1f77b4")
    tips = []
    for k, (lab, col) in enumerate(zip(labels, colours)):
        d = np.zeros(3)
        d[k] = 1.0
        arrow = pv.Arrow(start=origin, direction=d, scale=float(length), tip_length=0.3,
                         tip_radius=0.08, shaft_radius=0.03)
        plotter.add_mesh(arrow, color=col, show_scalar_bar=False)
        tips.append(origin + d * length * 1.15)
    plotter.add_point_labels(np.array(tips), list(labels), font_size=14, text_color="black",
                             shape=None, show_points=False, always_visible=True)


def _scene_zip(plotter):
    """The render window serialised as trame-vtk's standalone scene (zip with index.json)."""
    # deferred: trame-vtk (with VTK) only when an interactive scene is written
    from trame_vtk.modules.vtk.serializers import (SynchronizationContext, extract_array_hash,
                                                    initialize_serializers, reference_id,
                                                    serialize)

    initialize_serializers()
    ctx = SynchronizationContext()
    rw = plotter.ren_win
    camera = plotter.renderer.GetActiveCamera()
    scene = serialize(None, rw, reference_id(rw), ctx, 1)
    if not scene:
        raise RuntimeError("the VTK scene could not be serialised for the interactive page")
    scene["extra"] = {"vtkRefId": reference_id(rw), "centerOfRotation": list(camera.GetFocalPoint()),
                      "camera": reference_id(camera)}
    hashes = {}
    for entry in extract_array_hash(scene):
        h = entry["hash"]
        hashes[h] = dict(entry, content=ctx.get_cached_data_array(h, False))
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED) as z:
        z.writestr("index.json", json.dumps({"hashes": hashes, "scene": scene}))
    return buf.getvalue()


# The viewer draws into the element of class "content" (else into <body>, which it empties
# first), so the scene gets its own full-window element and the overlay stays beside it.
_OVERLAY = """<div class="content" style="position:fixed;left:0;top:0;width:100vw;height:100vh"></div>
<div style="position:fixed;left:8px;top:8px;z-index:10;max-width:70%;background:rgba(255,255,255,0.85);
padding:6px 10px;border-radius:4px;font:13px sans-serif;color:#111;pointer-events:none">{body}</div>
"""


def scene_html(plotter, title, legend_lines=()):
    """A self-contained HTML page (str) with the plotter's scene in trame-vtk's offline viewer.

    ``title`` and ``legend_lines`` are shown as an overlay (text actors are not exported);
    drag to rotate, wheel to zoom, shift-drag to pan.
    """
    # deferred: trame-vtk (with VTK) only when an interactive scene is written
    from trame_vtk.tools.vtksz2html import write_html

    out = io.StringIO()
    write_html(_scene_zip(plotter), out)
    page = out.getvalue()
    body = f"<b>{html.escape(title)}</b>" + "".join(f"<br>{html.escape(s)}" for s in legend_lines)
    body += "<br><i>drag: rotate, wheel: zoom, shift-drag: pan</i>"
    page = page.replace("<title>VTK.js | Example - OfflineLocalView</title>", f"<title>{html.escape(title)}</title>", 1)
    i = page.find("<body>")
    if i < 0:
        raise RuntimeError("unexpected viewer template: no <body>")
    i += len("<body>")
    return page[:i] + "\n" + _OVERLAY.format(body=body) + page[i:]


def write_scene(plotter, png_path, html_path=None, title="", legend_lines=()):
    """Screenshot to ``png_path`` and, if given, the interactive page to ``html_path``
    (both written atomically). Returns ``(png_path, html_path)``."""
    png_path = Path(png_path)
    for bar in plotter.scalar_bars.values():  # the colour bar's title clear of its top tick label
        bar.SetVerticalTitleSeparation(12)
    with atomic_path(png_path) as tmp:
        plotter.screenshot(str(tmp))
    if html_path is not None:
        html_path = Path(html_path)
        page = scene_html(plotter, title, legend_lines)
        with atomic_path(html_path) as tmp:
            tmp.write_text(page, encoding="utf-8")
    return png_path, html_path
