"""What the glTF export tells an artist about its approximation error (``extras.pilefit``).

:func:`export_summary` is the material's ``extras.pilefit``: the error's definition
(:func:`error_definition`), its median and 5th percentile over the texels and, per view zenith
ring, the same (:func:`ring_summary`: which views a renderer gets wrong). :func:`view_rings`
groups a set of pairs by their view's ring (the Dome 1 rings) and :func:`ring_psnr` gives each
texel's error per ring (:func:`pilefit.gltf.fit.approximation_error` with ``rings=True``);
:func:`ring_table` prints the rings on the terminal.
"""

from __future__ import annotations

import numpy as np

from ..fit.core import psnr_rmse
from ..terms import TERM_CHANNELS, TERM_NAMES, TERM_WORDS, has_terms

__all__ = ["export_summary", "error_definition", "view_rings", "ring_psnr", "ring_summary", "ring_table"]


def export_summary(source, tex, res, n_pairs):
    """The material's ``extras.pilefit``: ``source`` name, the texture ``tex``, the fit ``res``
    (:func:`pilefit.gltf.fit.fit_texture`: ``error_db``, ``ring_deg``, ``ring_error_db``), its pairs."""
    err = res["error_db"]
    return {"source": source, "error_definition": error_definition(tex),
            "median_error_db": round(float(np.nanmedian(err)), 3), "p5_error_db": round(float(np.nanpercentile(err, 5)), 3),
            "fit_pairs": int(n_pairs), "error_by_view_ring": ring_summary(res["ring_deg"], res["ring_error_db"])}


def error_definition(tex):
    """The ``extras.pilefit.error_definition`` text: the reference names the texture's terms, if any."""
    head = "20 log10(max / RMSE) of (f_gltf n.l) against "
    if not has_terms(tex):
        return head + "(f_eq5 cos_i) over the Dome 1 pairs, dB"
    words = [TERM_WORDS[t][1] for t in TERM_NAMES if TERM_CHANNELS[t] in tex]
    return (head + "(f cos_i) over the Dome 1 pairs, dB, f = eq. 5 with the texture's light-transport terms ("
            + ", ".join(words) + "; glTF has no such terms: fitted into the standard material)")




def view_rings(wo, step_deg=1.0):
    """The view zenith rings of a set of pairs: ``(ring_deg (R,), ring_of (P,) int)``.

    ``wo`` (P, 3) view directions; a ring holds the views whose zenith angle rounds to the same
    multiple of ``step_deg`` (the Dome 1 rings: 0, 11.25, 24, 37, 45, 52.5, 60, 67.5, 75 deg);
    ``ring_deg`` their mean zenith angles, ascending.
    """
    theta = np.degrees(np.arccos(np.clip(np.asarray(wo, dtype=np.float64)[:, 2], -1.0, 1.0)))
    keys, ring_of = np.unique(np.round(theta / step_deg).astype(np.int64), return_inverse=True)
    ring_deg = np.array([theta[ring_of == r].mean() for r in range(len(keys))])
    return ring_deg, ring_of.ravel()


def ring_psnr(target, approx, ring_of, n_rings):
    """Per texel and ring, ``20 log10(max / RMSE)`` over the ring's pairs, ``max`` over all of them:
    ``target``, ``approx`` (N, P, C), ``ring_of`` (P,) (:func:`view_rings`); returns (N, n_rings) dB.
    One peak for every ring, so the texel's mean square error is the rings' pair-weighted mean."""
    peak = np.max(target, axis=(1, 2))
    return np.stack([psnr_rmse(target[:, ring_of == r], approx[:, ring_of == r], peak)[0] for r in range(n_rings)], -1)


def ring_summary(ring_deg, ring_db):
    """``[{theta_deg, median_error_db, p5_error_db}]`` per ring: ``ring_deg`` (R,), ``ring_db`` (..., R) dB,
    the median and 5th percentile over the texels (NaN: an invalid texel, left out)."""
    flat = np.asarray(ring_db, dtype=np.float64).reshape(-1, len(ring_deg))
    return [{"theta_deg": round(float(t), 2), "median_error_db": round(float(m), 3), "p5_error_db": round(float(p), 3)}
            for t, m, p in zip(ring_deg, np.nanmedian(flat, 0), np.nanpercentile(flat, 5, axis=0))]


def ring_table(summary):
    """The per-ring lines of an export's summary (``error_by_view_ring``), for the terminal."""
    rows = summary.get("error_by_view_ring") or []
    return ["  view theta " + " ".join(f"{r['theta_deg']:6.1f}" for r in rows) + " deg",
            "  median     " + " ".join(f"{r['median_error_db']:6.1f}" for r in rows) + " dB",
            "  5th pct    " + " ".join(f"{r['p5_error_db']:6.1f}" for r in rows) + " dB"]
