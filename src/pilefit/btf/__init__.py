"""Measured BTF input (SPEC section 3): directions, Bonn DFMF files, interpolation, synthesis.

* :func:`dome1_directions` -- the 151 Bonn Dome 1 directions.
* :func:`read_btf` / :class:`BTF` -- memory-mapped DFMF reader (block, pairs, image decoders).
* :func:`write_btf` -- truncated-SVD DFMF writer, block by block (atomic).
* :class:`BTFInterpolator` -- barycentric light x view interpolation (9 terms), for eq. 7.
* :func:`synthesize_dataset`, :func:`render_btf_values` -- synthetic brushed fabric with truth.

Value convention: stored values are ``f cos(theta_i)`` unless ``BTF.cosine_divided``;
:func:`to_brdf` / ``brdf=True`` gives ``f``.
"""

# Every name is imported on first use (PEP 562), so a light submodule (``pilefit.btf.effects``,
# ``pilefit.btf.directions``) does not pull in numba, SciPy and the compiled readers.
from .._lazy import lazy_exports

_WHERE = {
    "DOME1_RINGS": "directions", "dome1_directions": "directions", "from_spherical": "directions",
    "stereographic": "directions", "to_spherical": "directions",
    "COLOUR_MODELS": "colour", "BTFError": "dfmf_layout",
    "BTF": "dfmf_read", "btf_header": "dfmf_read", "read_btf": "dfmf_read", "to_brdf": "dfmf_decode",
    "write_btf": "dfmf_write", "write_btf_factors": "dfmf_write",
    "BTFInterpolator": "interp", "interpolate_values": "interp",
    "DEFAULT_EFFECTS": "effects", "CLEAN_EFFECTS": "effects",
    "synthesize_dataset": "synth", "render_btf_values": "synth", "synthetic_params": "synth",
}

__all__ = [
    "DOME1_RINGS", "dome1_directions", "from_spherical", "to_spherical", "stereographic",
    "BTF", "BTFError", "COLOUR_MODELS", "read_btf", "write_btf", "write_btf_factors", "btf_header", "to_brdf",
    "BTFInterpolator", "interpolate_values",
    "synthesize_dataset", "render_btf_values", "synthetic_params", "DEFAULT_EFFECTS", "CLEAN_EFFECTS",
]


__getattr__, __dir__ = lazy_exports(__name__, _WHERE)
