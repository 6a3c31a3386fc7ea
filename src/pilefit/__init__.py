"""pilefit: fit the pile-fabric SVBRDF of Velinov & Hullin 2016 to measured BTFs.

Library layout (see ``README.md``): :mod:`pilefit.model` (eq. 5), :mod:`pilefit.kernels`
(compiled hot loops), :mod:`pilefit.btf` (measured data), :mod:`pilefit.fit` (eq. 7-15),
:mod:`pilefit.post` (section 4.3), :mod:`pilefit.textures` (output layout),
:mod:`pilefit.render` and :mod:`pilefit.brush` (section 5), :mod:`pilefit.diagnostics`.
The library never imports Snakemake.
"""

__version__ = "0.1.0"

from pathlib import Path as _Path

from ._numba_cache import configure as _configure_numba_cache

_configure_numba_cache(_Path(__file__).parent)
