"""The side-by-side figure of the comparison: one row per case, one column per renderer, then the
luminance differences against each renderer's reference."""

from __future__ import annotations

import numpy as np

from ..atomic import atomic_path
from ..diagnostics import to_srgb
from ..model import luminance

__all__ = ["comparison_figure"]

_DIFFS = (("Mitsuba", "pilefit eq. 5"), ("three.js", "glTF (pilefit)"), ("Blender", "glTF (pilefit)"),
          ("Blender (blender convention)", "glTF (pilefit)"), ("Sample Viewer", "glTF (pilefit)"))


def comparison_figure(cases, path, title=""):
    """Save the figure of ``cases`` (each with ``images``, name -> (h, w, 3)) as a PNG at ``path``.

    Every row shares one exposure (the 99.5th percentile of its pilefit eq. 5 image maps to
    white, sRGB); the differences are luminance, signed, scaled by the same value.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(dict.fromkeys(n for c in cases for n in c["images"]))
    diffs = [(a, b) for a, b in _DIFFS if a in names]
    ncol = len(names) + len(diffs)
    fig, axes = plt.subplots(len(cases), ncol, figsize=(1.45 * ncol, 1.6 * len(cases) + 0.4), squeeze=False)
    for r, c in enumerate(cases):
        scale = float(np.percentile(luminance(c["images"]["pilefit eq. 5"]), 99.5)) or 1.0
        for k, name in enumerate(names):
            ax = axes[r, k]
            if name not in c["images"]:
                ax.set_axis_off()
                continue
            ax.imshow(to_srgb(c["images"][name], scale=scale), interpolation="nearest")
            if r == 0:
                ax.set_title(name, fontsize=6.5)
        for k, (a, b) in enumerate(diffs):
            ax = axes[r, len(names) + k]
            if a not in c["images"]:
                ax.set_axis_off()
                continue
            d = luminance(c["images"][a]) - luminance(c["images"][b])
            ax.imshow(d / scale, cmap="coolwarm", vmin=-0.25, vmax=0.25, interpolation="nearest")
            if r == 0:
                ax.set_title(f"{a} - {b}\n(+-25 %)", fontsize=5.5)
        axes[r, 0].set_ylabel(c["name"], fontsize=6)
        for ax in axes[r]:
            ax.set_xticks([])
            ax.set_yticks([])
    fig.suptitle(title, fontsize=8)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)
    return path
