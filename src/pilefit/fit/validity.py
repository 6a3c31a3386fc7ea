"""How much of a fit is usable: the share of valid texels and why the others are not.

A fit whose texels are all invalid (a BTF with implausible values, say factors of 1e30) still
writes a texture (the documented fallback in every texel) and exits 0. :func:`validity_warning`
turns the ``valid`` and ``invalid_reason`` channels (:data:`pilefit.fit.core.INVALID_REASONS`)
into a warning naming the file and the count of each reason, for the callers to print.
"""

from __future__ import annotations

import numpy as np

from .core import INVALID_REASONS

__all__ = ["MIN_VALID_SHARE", "invalid_counts", "validity_warning"]

#: Below this share of valid texels a fit is reported (a measured state has a few invalid
#: texels at most: dust, saturated pixels).
MIN_VALID_SHARE = 0.5


def invalid_counts(params):
    """``{reason text: texel count}`` of the invalid texels of a fit, most frequent first.

    Parameters
    ----------
    params : dict   a fit's params: ``valid`` and, where present, ``invalid_reason`` (codes of
        :data:`pilefit.fit.core.INVALID_REASONS`; without it every invalid texel counts as
        ``'invalid'``).
    """
    valid = np.asarray(params["valid"]).ravel() != 0
    if "invalid_reason" not in params:
        n = int((~valid).sum())
        return {"invalid": n} if n else {}
    codes = np.asarray(params["invalid_reason"]).ravel()[~valid].astype(np.int64)
    found, counts = np.unique(codes, return_counts=True)
    order = np.argsort(-counts, kind="stable")
    return {INVALID_REASONS.get(int(found[i]), f"reason {int(found[i])}"): int(counts[i]) for i in order}


def validity_warning(params, source, min_share=MIN_VALID_SHARE):
    """A warning when fewer than ``min_share`` of a fit's texels are valid, else None.

    Parameters
    ----------
    params : dict   the fit (``valid``, ``invalid_reason``: :func:`invalid_counts`)
    source : str   the fitted file, named in the warning
    min_share : float   see :data:`MIN_VALID_SHARE`

    Returns
    -------
    str or None, e.g. ``'warning: X.btf: 0 of 256 texels valid (256 implausible value
    (magnitude above 1e+08)); their parameters are the fallback'``.
    """
    valid = np.asarray(params["valid"]).ravel() != 0
    n, ok = valid.size, int(valid.sum())
    if n == 0 or ok >= min_share * n:
        return None
    reasons = ", ".join(f"{c} {r}" for r, c in invalid_counts(params).items())
    return (f"warning: {source}: {ok} of {n} texels valid ({reasons}); the invalid texels hold the "
            "fallback parameters, not a fit")
