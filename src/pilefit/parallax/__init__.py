"""Parallax: the pile stands above the plane the BTF was rectified against.

The texel at position ``x`` (columns, rows) of view ``v`` shows the surface point ``X`` whose
pile stands ``h(X)`` texels above the plane, seen along the view direction::

    x = X - h(X) t_v,        t_v = tan(theta_o) (cos phi_o, -sin phi_o)      (texels, col / row)

One package, three jobs:

* the geometry -- :mod:`~pilefit.parallax.taps`: the shift ``t_v`` of each view per texel of
  height (:func:`view_shifts`), the bilinear taps at the displaced positions, whole-texel views;
* the estimate -- :mod:`~pilefit.parallax.estimate` (the plane sweep of :func:`estimate_height`),
  :mod:`~pilefit.parallax.refine` (each view's own shift, :func:`refine_view_shifts`),
  :mod:`~pilefit.parallax.resample` (:func:`write_height_map`, :func:`save_height_map`, :func:`register_block`);
* the read -- :mod:`~pilefit.parallax.read`: a BTF read through its height map
  (:class:`RegisteredBTF`, :func:`open_fitted`), without the views in which a texel is hidden
  (:mod:`~pilefit.parallax.visibility`, :func:`visible_views`), with the map files of
  :mod:`~pilefit.parallax.heightmap` (:func:`read_height_map`, checked against their BTF).

Every name below is importable from ``pilefit.parallax``; each is imported on first use.
"""

from .._lazy import lazy_exports

_WHERE = {
    "RegistrationError": "taps", "view_shifts": "taps", "bilinear_taps": "taps", "whole_views": "taps",
    "registration_taps": "taps", "registration_positions": "taps", "WHOLE_TOL": "taps",
    "sample_bilinear": "sampling", "view_images": "sampling",
    "estimate_height": "estimate", "estimate_memory": "estimate",
    "refine_view_shifts": "refine", "MIN_VIEW_GAIN": "refine",
    "register_values": "resample", "register_block": "resample", "btf_view_images": "resample",
    "write_height_map": "resample", "save_height_map": "resample", "register_btf_file": "resample",
    "detect_parallax": "resample", "describe_registration": "resample",
    "read_height_map": "heightmap", "check_height_map": "heightmap", "source_record": "heightmap",
    "height_bound": "heightmap", "HeightMapWarning": "heightmap", "SOURCE_HEAD_BYTES": "heightmap",
    "visible_views": "visibility", "OCCLUSION_EPS": "visibility", "MIN_STRETCH": "visibility",
    "RegisteredBTF": "read", "open_fitted": "read", "TEXELS_PER_READ": "read",
}

__all__ = sorted(_WHERE)

__getattr__, __dir__ = lazy_exports(__name__, _WHERE)
