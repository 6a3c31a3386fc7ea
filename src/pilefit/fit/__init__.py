"""Per-texel fitting of eq. 5 (paper section 4.2).

Pipeline per tile: :func:`estimate_ndf` (eq. 7-8) -> :func:`initial_guess` (eq. 9-12 and
linear ks, kd) -> :func:`fit_tile` (eq. 13-15; batched LM or nlopt), optionally with the
light-transport terms (:func:`fit_terms`, :mod:`pilefit.terms`) and model selection;
:func:`fit_block` runs the three in memory (the pipeline's per-tile job). The state-level
stage (:mod:`pilefit.fit.state`): :func:`pool_state` (the state's pooled estimates, computed
once and passed to every tile) and :func:`fit_btf` (a whole BTF: the pool, then the tiles).
Array-level cores: :func:`fit_pairs`, :func:`axes_from_ndf`, :func:`ndf_from_function`.
Options: :mod:`pilefit.fit.options`.
"""

# Every name is imported on first use (PEP 562), so that a light submodule (``pilefit.fit.options``,
# ``pilefit.fit.pairs``, ``pilefit.fit.pool``: what the workflow checks at parse time) does not
# pull in numba and the compiled kernels.
from .._lazy import lazy_exports

_WHERE = {
    "fit_pairs": "core", "psnr_rmse": "core", "validate_pairs": "core",
    "axes_from_ndf": "init", "initial_guess": "init", "linear_albedo": "init",
    "estimate_ndf": "ndf", "ndf_from_function": "ndf", "ndf_sample_pairs": "ndf",
    "DEFAULTS": "options", "PRESETS": "options", "resolve_options": "options",
    "select_models": "select", "fit_terms": "terms_fit", "fit_btf": "state", "pool_state": "state",
    "fit_block": "tile", "fit_tile": "tile", "read_pairs": "pairs", "tile_grid": "pairs",
}

__all__ = [
    "DEFAULTS", "PRESETS", "resolve_options",
    "estimate_ndf", "ndf_from_function", "ndf_sample_pairs",
    "initial_guess", "axes_from_ndf", "linear_albedo",
    "fit_pairs", "fit_tile", "fit_block", "fit_btf", "pool_state", "read_pairs", "tile_grid",
    "select_models", "fit_terms", "psnr_rmse", "validate_pairs",
]


__getattr__, __dir__ = lazy_exports(__name__, _WHERE)
