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

from .core import fit_pairs, psnr_rmse, validate_pairs
from .init import axes_from_ndf, initial_guess, linear_albedo
from .ndf import estimate_ndf, ndf_from_function, ndf_sample_pairs
from .options import DEFAULTS, PRESETS, resolve_options
from .select import select_models
from .terms_fit import fit_terms
from .state import fit_btf, pool_state
from .tile import fit_block, fit_tile, read_pairs, tile_grid

__all__ = [
    "DEFAULTS", "PRESETS", "resolve_options",
    "estimate_ndf", "ndf_from_function", "ndf_sample_pairs",
    "initial_guess", "axes_from_ndf", "linear_albedo",
    "fit_pairs", "fit_tile", "fit_block", "fit_btf", "pool_state", "read_pairs", "tile_grid",
    "select_models", "fit_terms", "psnr_rmse", "validate_pairs",
]
