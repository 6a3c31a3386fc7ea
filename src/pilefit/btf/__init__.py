"""Measured BTF input (SPEC section 3): directions, Bonn DFMF files, interpolation, synthesis.

* :func:`dome1_directions` -- the 151 Bonn Dome 1 directions.
* :func:`read_btf` / :class:`BTF` -- memory-mapped DFMF reader (block, pairs, image decoders).
* :func:`write_btf` -- truncated-SVD DFMF writer, block by block (atomic).
* :class:`BTFInterpolator` -- barycentric light x view interpolation (9 terms), for eq. 7.
* :func:`synthesize_dataset`, :func:`render_btf_values` -- synthetic brushed fabric with truth.

Value convention: stored values are ``f cos(theta_i)`` unless ``BTF.cosine_divided``;
:func:`to_brdf` / ``brdf=True`` gives ``f``.
"""

from .directions import DOME1_RINGS, dome1_directions, from_spherical, stereographic, to_spherical
from .colour import COLOUR_MODELS
from .dfmf_layout import BTFError
from .dfmf_read import BTF, btf_header, read_btf, to_brdf
from .dfmf_write import write_btf, write_btf_factors
from .interp import BTFInterpolator, interpolate_values

__all__ = [
    "DOME1_RINGS", "dome1_directions", "from_spherical", "to_spherical", "stereographic",
    "BTF", "BTFError", "COLOUR_MODELS", "read_btf", "write_btf", "write_btf_factors", "btf_header", "to_brdf",
    "BTFInterpolator", "interpolate_values",
    "synthesize_dataset", "render_btf_values", "synthetic_params", "DEFAULT_EFFECTS", "CLEAN_EFFECTS",
]


def __getattr__(name):  # synthesis pulls in the kernels and textures: import it lazily
    if name in ("synthesize_dataset", "render_btf_values", "synthetic_params", "DEFAULT_EFFECTS",
                "CLEAN_EFFECTS"):
        from . import synth
        return getattr(synth, name)
    raise AttributeError(f"module 'pilefit.btf' has no attribute {name!r}")
