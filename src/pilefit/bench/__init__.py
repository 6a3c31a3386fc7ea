"""Helpers of the speed / accuracy benchmarks (``benchmarks/sweep.py``), one module per job:

* :mod:`.claims` -- :data:`PRESET_CLAIMS`, the accuracy each preset of :data:`pilefit.fit.PRESETS`
  is documented to reach (``docs/speed-accuracy.md``), checked on unseen data by
  ``tests/test_bench.py``; :func:`check_claims`.
* :mod:`.metrics` -- :func:`point_metrics` (one row of the sweep), :func:`psnr_stats`,
  :func:`all_finite`, :func:`sggx_error`, :func:`appearance_error`, :data:`ERROR_KEYS`.
* :mod:`.pareto` -- :func:`pareto_front`, :func:`choose_presets`: the measured front of
  (time, error) and the rule that picks ``fast``, ``balanced``, ``accurate`` from it.
* :mod:`.report` -- :func:`markdown_table`, :func:`write_csv`, :func:`pareto_plot` (atomic writers).
* :mod:`.baseline` -- :func:`fit_pairs_scipy`, the per-texel ``scipy.optimize.least_squares``
  baseline on eq. 5 with the same parameters as the LM.
* :mod:`.timing` -- :func:`best_time`.

Every name is re-exported here: ``from pilefit import bench; bench.point_metrics(...)``.
"""

from __future__ import annotations

from .baseline import fit_pairs_scipy
from .claims import PRESET_CLAIMS, check_claims
from .metrics import ERROR_KEYS, all_finite, appearance_error, point_metrics, psnr_stats, sggx_error
from .pareto import choose_presets, pareto_front
from .report import markdown_table, pareto_plot, write_csv
from .timing import best_time

__all__ = [
    "PRESET_CLAIMS", "ERROR_KEYS", "psnr_stats", "all_finite", "sggx_error", "appearance_error", "point_metrics",
    "pareto_front", "choose_presets", "check_claims", "markdown_table", "write_csv", "best_time",
    "pareto_plot", "fit_pairs_scipy",
]
