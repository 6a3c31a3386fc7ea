"""The accuracy each preset of :data:`pilefit.fit.PRESETS` is documented to reach
(``docs/speed-accuracy.md``), and the check of a metrics row against it.

* :data:`PRESET_CLAIMS` -- checked on unseen data by ``tests/test_bench.py`` and by
  ``benchmarks/sweep.py`` (its "Presets on unseen data" table).
* :func:`check_claims` -- the failed claims of a row of :func:`pilefit.bench.point_metrics`.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["PRESET_CLAIMS", "check_claims"]


def _clean(truth_psnr, normal_deg, tangent_deg, sigma_rel):
    """Claims on ``clean`` data: the bounds that differ between presets; the rest are shared."""
    return {"truth_psnr_median_min": truth_psnr, "psnr_median_min": 45.0, "psnr_p5_min": 40.0,
            "normal_deg_median_max": normal_deg, "tangent_deg_median_max": tangent_deg,
            "sigma_rel_median_max": sigma_rel, "finite_share_min": 1.0}


def _realistic(psnr_median):
    """Claims on ``realistic`` data (robustness: the parallax limits every preset alike)."""
    return {"truth_psnr_median_min": 17.0, "psnr_median_min": psnr_median, "psnr_p5_min": 15.0,
            "normal_deg_median_max": 25.0, "sigma_rel_median_max": 0.45, "finite_share_min": 1.0}


#: Accuracy each preset of :data:`pilefit.fit.PRESETS` is documented to reach, per dataset kind:
#: ``clean`` (eq. 5 + 1 % noise, :data:`pilefit.btf.CLEAN_EFFECTS`) and ``realistic`` (every effect
#: of :data:`pilefit.btf.DEFAULT_EFFECTS`), on a synthetic seed the presets were not tuned on.
#: Keys: bounds on the metrics of :func:`pilefit.bench.point_metrics` (``<metric>_min`` / ``<metric>_max``):
#: median PSNR against the true model over all pairs, median / 5th-percentile angular PSNR of the
#: fitted pairs (dB), median normal and tangent errors (degrees), median relative sigma error,
#: share of texels with finite outputs. On ``realistic`` data the parallax of grazing views
#: (``DEFAULT_EFFECTS``) limits every preset to ~21 dB against the truth and ~12-20 degrees of
#: normal error, so the claims there are about robustness, not precision. Set from the measured sweep
#: (``docs/speed-accuracy.md``) with a safety margin; checked by ``tests/test_bench.py``.
PRESET_CLAIMS = {
    "fast": {"clean": _clean(60.0, 0.2, 0.3, 0.01), "realistic": _realistic(19.0)},
    "balanced": {"clean": _clean(72.0, 0.05, 0.1, 0.003), "realistic": _realistic(20.0)},
    "accurate": {"clean": _clean(80.0, 0.03, 0.05, 0.002), "realistic": _realistic(20.0)},
}


def check_claims(row, claims):
    """Failed claims of a metrics row: list of ``"key: measured vs bound"`` strings (empty = pass).

    ``claims`` maps ``<metric>_min`` / ``<metric>_max`` to bounds on ``row[<metric>]``; a
    missing or NaN metric fails.
    """
    failed = []
    for key, bound in claims.items():
        metric, kind = key.rsplit("_", 1)
        if kind not in ("min", "max"):
            raise ValueError(f"check_claims: claim {key!r} must end in _min or _max")
        v = row.get(metric, float("nan"))
        ok = (v >= bound) if kind == "min" else (v <= bound)
        if not (isinstance(v, (int, float, np.floating)) and math.isfinite(v) and ok):
            failed.append(f"{metric}: {v} vs {'>=' if kind == 'min' else '<='} {bound}")
    return failed

