"""Bonn DFMF ``.btf`` files: the public names of the reader and writer in one place.

The format is split by job (this module only re-exports, so ``pilefit.btf.dfmf.read_btf``
and the like keep working):

* :mod:`pilefit.btf.dfmf_layout` -- the layout (documented there), :class:`BTFError`;
* :mod:`pilefit.btf.dfmf_parse` -- bounds-checked parsing of the header and factors;
* :mod:`pilefit.btf.dfmf_read` -- :func:`read_btf`, :class:`BTF`, :func:`btf_header`;
* :mod:`pilefit.btf.dfmf_decode` -- the decode kernels, :func:`to_brdf`;
* :mod:`pilefit.btf.dfmf_pairs` -- the seeded pair draws of :class:`BTF`;
* :mod:`pilefit.btf.colour` -- the colour models (:data:`COLOUR_MODELS`, :data:`DRR_EPS`);
* :mod:`pilefit.btf.lowrank` -- the block-by-block SVDs;
* :mod:`pilefit.btf.dfmf_write` -- :func:`write_btf`, :func:`write_btf_factors`.
"""

from __future__ import annotations

from .colour import COLOUR_MODELS, DRR_EPS
from .dfmf_layout import BTFError
from .dfmf_decode import to_brdf
from .dfmf_read import BTF, btf_header, read_btf
from .dfmf_write import EXACT_SVD_MAX, write_btf, write_btf_factors

__all__ = [
    "BTF",
    "BTFError",
    "read_btf",
    "write_btf",
    "write_btf_factors",
    "btf_header",
    "to_brdf",
    "COLOUR_MODELS",
    "DRR_EPS",
    "EXACT_SVD_MAX",
]
