"""Whether registering a BTF pays: a subsample fitted as it is and through the height map.

The parallax estimate (:func:`pilefit.parallax.estimate_height`) selects its model by
cross-view consistency alone, and on fine-grained real texture that test is fooled: clean
renderings of the real Alcantara fits, without any parallax, lower their cross-view cost by
0.37-0.41 (median) at heights of -0.1 to -0.4 texel, more than the estimate's ``min_gain`` of
0.3, and a fit through that map loses 22-24 dB of held-out PSNR (56 -> 32 dB on an 8 x 6 crop).
The fit itself is the judge that cannot be fooled this way: :func:`registration_gain` fits a
seeded subsample of texels twice, from the BTF and from its registered view, with the same
pairs, and compares their held-out PSNR; :func:`check_registration` keeps the registration
only where it gains at least ``min_fit_gain_db``.
"""

from __future__ import annotations

import numpy as np

from .options import resolve_options
from .pool import pool_blocks
from .tile import fit_block

__all__ = ["CHECK_OPTIONS", "registration_gain", "check_registration"]

#: The check's fit: the ``fast`` preset, eq. 5 alone, uniform pairs, 10 % held out. Fixed, so
#: that the register stage does not depend on the fit's knobs (changing them re-fits, it does
#: not re-register).
CHECK_OPTIONS = {"terms": "none", "pair_weights": "uniform", "holdout": 0.1}


def registration_gain(plain, registered, n_texels=64, seed=0):
    """Held-out PSNR of a subsample fitted from a BTF and from its registered view.

    Parameters
    ----------
    plain : pilefit.btf.BTF   the BTF as it is.
    registered : BTF-like   the same BTF read through its height map
        (:class:`pilefit.parallax.RegisteredBTF`).
    n_texels : int >= 1   texels of the subsample (:func:`pilefit.fit.pool.pool_blocks`, seeded).
    seed : int   the subsample's seed.

    Returns
    -------
    dict: ``gain_db`` (median over the texels valid in both fits of the registered minus the
    plain held-out PSNR, dB; 0 where no texel is valid in both), ``plain_db`` and
    ``registered_db`` (their medians, NaN without valid texels), ``texels`` (valid in both).
    """
    opts = resolve_options("fast", CHECK_OPTIONS)
    pp, pr = [], []
    for (x, y, w, h) in pool_blocks(plain.width, plain.height, n_texels, seed):
        a = fit_block(plain, x, y, w, h, opts)
        b = fit_block(registered, x, y, w, h, opts)
        ok = (np.asarray(a["valid"]) > 0) & (np.asarray(b["valid"]) > 0)
        ok &= np.isfinite(a["psnr_holdout"]) & np.isfinite(b["psnr_holdout"])
        pp.append(np.asarray(a["psnr_holdout"], np.float64)[ok])
        pr.append(np.asarray(b["psnr_holdout"], np.float64)[ok])
    pp, pr = np.concatenate(pp), np.concatenate(pr)
    if len(pp) == 0:  # guard: nothing valid to compare (flat or empty data)
        return {"gain_db": 0.0, "plain_db": float("nan"), "registered_db": float("nan"), "texels": 0}
    return {"gain_db": float(np.median(pr - pp)), "plain_db": float(np.median(pp)),
            "registered_db": float(np.median(pr)), "texels": int(len(pp))}


def check_registration(plain, registered, est, min_fit_gain_db=0.5, n_texels=64, seed=0):
    """Keep a parallax estimate only where registering gains held-out PSNR.

    Parameters
    ----------
    plain, registered : the BTF and its registered view (:func:`registration_gain`).
    est : dict   :func:`pilefit.parallax.estimate_height`'s result for ``plain``.
    min_fit_gain_db : float   the least median held-out PSNR gain (dB) that keeps the estimate.
    n_texels : int   texels of the subsample; 0: no check (the estimate is kept).

    Returns
    -------
    dict: ``est`` itself where kept (with ``fit_check`` added), else the estimate declined:
    model ``'none'``, height and view offsets 0 and a note that says why.
    """
    if n_texels <= 0 or est["model"] == "none":
        return est
    g = registration_gain(plain, registered, n_texels, seed)
    why = (f"a subsample of {g['texels']} texels fitted through the height map gains {g['gain_db']:+.2f} dB "
           f"of held-out PSNR ({g['plain_db']:.2f} -> {g['registered_db']:.2f} dB)")
    if g["texels"] > 0 and g["gain_db"] >= min_fit_gain_db:
        return dict(est, fit_check=g, note=f"{est['note']}; {why}")
    zero = np.zeros_like(est["height"])
    return dict(est, height=zero, relative=zero.copy(), offset=0.0, tilt=np.zeros(2),
                view_offset=np.zeros_like(est["view_offset"]), model="none", fit_check=g,
                note=f"not worth it: the cross-view estimate (model {est['model']}, median height "
                     f"{float(np.median(est['height'])):.2f} texels) found parallax, but {why}, "
                     f"less than min_fit_gain_db {min_fit_gain_db}: height set to 0")


def registration_steps(knobs):
    """The config's ``register`` knobs split into the estimate's and the check's.

    Parameters
    ----------
    knobs : dict   the checked section (:func:`pilefit.workflow_config.check_register_knobs`).

    Returns
    -------
    (estimate_kw, select): keyword arguments of :func:`pilefit.parallax.estimate_height` and the
    ``select`` callable of :func:`pilefit.parallax.detect_parallax` /
    :func:`pilefit.parallax.write_height_map` (:func:`check_registration` with
    ``min_fit_gain_db`` and ``fit_check_texels``).
    """
    k = dict(knobs)
    gain, n = float(k.pop("min_fit_gain_db", 0.5)), int(k.pop("fit_check_texels", 64))
    k.pop("enabled", None)
    kw = dict(max_tan=k["max_tan"], z_range=(k["z_min"], k["z_max"]), z_step=k["z_step"], window=k["window"],
              min_confidence=k["min_confidence"], min_gain=k["min_gain"], view_search=k["view_search"],
              smoothness=k["smoothness"], contrast_window=k["contrast_window"])

    def select(plain, registered, est):
        return check_registration(plain, registered, est, min_fit_gain_db=gain, n_texels=n)

    return kw, select
