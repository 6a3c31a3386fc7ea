"""Every knob of the per-texel fit, its default, and the presets ``fast``, ``balanced``, ``accurate``.

:func:`resolve_options` is the one place where options are merged and validated; every
other function of :mod:`pilefit.fit` takes the resolved dict.

Knobs
-----
n_pairs : int
    Light-view pairs per texel used by the least squares (SPEC 4: the paper used random
    64 x 64 = 4096 subsets). ``0`` means all pairs.
holdout : float
    Held-out pairs per texel as a fraction of ``n_pairs`` (default 0.1; 0: none). They are
    extra pairs, disjoint from the fit pairs and drawn from the pairs the fit does not use
    (seed and texel position, :meth:`pilefit.btf.BTF.holdout_indices`), so the fit is the same
    bit for bit whatever ``holdout`` is; the fitted eq. 5 predicts them and their PSNR is the
    ``psnr_holdout`` channel. NaN ("not measured") when ``n_pairs = 0`` or too few pairs remain
    (:func:`pilefit.fit.pairs.holdout_size`).
ndf_resolution : int
    Side of the parabolic NDF map of eq. 8 (paper: 64).
ndf_samples : int
    Stratified Monte Carlo samples of ``wi`` per map cell for the integral of eq. 7.
solver : str
    ``'lm'`` (batched Levenberg-Marquardt, numba, variable projection of ks, kd) or
    ``'nlopt:ALGORITHM'`` with an nlopt algorithm name, e.g. ``'nlopt:LD_LBFGS'``
    (analytic gradient) or ``'nlopt:LN_BOBYQA'`` (derivative-free): one of
    :func:`nlopt_algorithms` (not those needing a subsidiary optimizer, :data:`NLOPT_UNUSABLE`).
max_iterations : int
    Iteration cap of the solver (LM iterations; nlopt function evaluations are capped at
    ``20 * max_iterations``).
ftol, xtol, gtol : float
    Relative cost reduction, relative step and gradient tolerances (MINPACK meaning).
mode : str
    ``'rgb'`` fits kd, ks per channel with one shared geometry; ``'luminance'`` fits the
    luminance and rescales kd, ks by the texel's mean chromaticity (the authors' tools).
dtype : str
    ``'float64'`` or ``'float32'``: storage of the pairs (arithmetic is float64).
model_selection : str
    ``'none'`` (always the anisotropic eq. 5), ``'bic'`` (lowest Bayesian information
    criterion among diffuse / isotropic / anisotropic) or ``'psnr_target'`` (the simplest
    model reaching ``psnr_target``).
psnr_target : float
    dB, used by ``model_selection='psnr_target'``.
terms : str
    Light-transport terms beyond eq. 5 to try per texel (:mod:`pilefit.terms`): ``'none'``
    (eq. 5 alone, the paper's model), ``'masking'`` (grazing masking-shadowing),
    ``'multiscatter'`` (a multiple-scattering fill), ``'lobe2'`` (a second, broader specular
    lobe), ``'all'``, names joined by ``+``, or ``'auto'``: the state's pooled subsample
    (:func:`pilefit.fit.state.pool_state`) is fitted with every term and the tiles fit only the
    terms it shows to matter (kept by at least half of the subsample and explaining at least
    :data:`pilefit.fit.pool.AUTO_MIN_GAIN_DB` of its residual), eq. 5 alone otherwise
    (:func:`pilefit.fit.pool.resolve_auto`); the default of ``pilefit fit`` and the pipeline,
    :data:`DETECT_DEFAULTS`. Each texel keeps a term only where ``term_selection`` says it pays
    (:func:`pilefit.fit.terms_fit.fit_terms`); LM solver only.
terms_ftol : float
    ``ftol`` of the terms fit (:func:`pilefit.fit.terms_fit.fit_terms`), which starts from
    the converged eq. 5 solution: measured on the realistic default data (``docs/light-transport.md``),
    1e-6 needs a third fewer LM iterations than 1e-10 and moves no median error by more
    than 0.001 deg or 0.1 %.
term_selection : str
    ``'bic'`` (a term stays where its Wald statistic beats the BIC's price of a parameter and
    the final model beats eq. 5 by the BIC), ``'holdout'`` (the candidate that predicts the
    held-out pairs best; needs ``holdout > 0``) or ``'always'`` (every identifiable term).
term_scope : str
    ``'sample'`` (one weight per term for the whole state: the median over a seeded
    subsample of ``term_pool_texels`` texels, each fitted with its own weights; every texel
    is then refitted with them fixed, :func:`pilefit.fit.state.pool_state`) or ``'texel'``
    (each texel fits its own weights). Measured on the realistic default data
    (``docs/light-transport.md``): ``'sample'`` is both more accurate and cheaper.
term_pool_texels : int
    Texels of the subsample that gives the state's pooled estimates (the term weights of
    ``term_scope: sample``, the view noise of ``pair_weights: view_noise``), taken as seeded
    random 8 x 8 blocks; all texels when the state has fewer (:mod:`pilefit.fit.pool`).
pair_weights : str
    ``'uniform'`` (the fit pairs drawn uniformly, the paper's) or ``'view_noise'`` (drawn with
    probability proportional to ``1 / rms^2`` of their view's zenith-angle bin, the rms noise
    measured on the subsample's residuals: inverse-variance weighting, for registered,
    compressed data whose grazing views are noisier; :mod:`pilefit.fit.pool`), or ``'auto'``:
    ``'view_noise'`` where the subsample's noisiest view bin is at least
    :data:`pilefit.fit.pool.AUTO_NOISE_RATIO` times its quietest, ``'uniform'`` otherwise.
fresnel_ior : float or None
    Must be ``None`` (F = 1, as the authors rendered); a dielectric Fresnel factor is
    not supported by the compiled kernels and is rejected with a ValueError.
seed : int
    Seed of every random choice; combined with the texel's (x, y) so results do not
    depend on the tile size.
sigma_bounds : (float, float)
    Lower and upper bound of the fitted SGGX standard deviations (log-parameterised).
chunk_texels : int
    Texels processed per chunk by the file-level wrappers (bounds peak memory).
threads : int
    numba threads (0: numba's default).
"""

from __future__ import annotations

import copy
import math
import re

from ..terms import parse_terms

__all__ = ["DEFAULTS", "PRESETS", "MAXIMA", "resolve_options", "parse_override", "nlopt_algorithms",
           "NLOPT_UNUSABLE"]

DEFAULTS = {
    "n_pairs": 4096,
    "holdout": 0.1,
    "ndf_resolution": 64,
    "ndf_samples": 4,
    "solver": "lm",
    "max_iterations": 200,
    "ftol": 1e-10,
    "xtol": 1e-10,
    "gtol": 1e-12,
    "mode": "rgb",
    "dtype": "float64",
    "model_selection": "none",
    "psnr_target": 30.0,
    "terms": "none",
    "term_selection": "bic",
    "terms_ftol": 1e-6,
    "term_scope": "sample",
    "term_pool_texels": 64,
    "pair_weights": "uniform",
    "fresnel_ior": None,
    "seed": 0,
    "sigma_bounds": (1e-3, 1e3),
    "chunk_texels": 1024,
    "threads": 0,
}

#: Upper bounds of the integer knobs: far beyond any useful value (the paper: 64 x 64 NDF
#: maps, 4096 pairs of the 22,801 of Dome 1), low enough that a typo cannot ask for
#: petabytes. Memory within these bounds is checked against the machine by the command
#: line before a fit (:func:`pilefit.fit.pairs.fit_memory`).
MAXIMA = {
    "n_pairs": 10_000_000,
    "ndf_resolution": 4096,
    "ndf_samples": 65536,
    "max_iterations": 1_000_000,
    "chunk_texels": 1 << 20,
    "term_pool_texels": 1 << 24,
    "threads": 4096,
    "seed": 2**63 - 1,
}

#: Chosen from the measured Pareto front of time against accuracy (benchmarks/sweep.py,
#: docs/speed-accuracy.md); their documented accuracy is pilefit.bench.PRESET_CLAIMS.
PRESETS = {
    "fast": {"n_pairs": 256, "ndf_resolution": 16, "ndf_samples": 1, "max_iterations": 25,
             "ftol": 1e-6, "dtype": "float32"},
    "balanced": {},
    "accurate": {"n_pairs": 0, "terms_ftol": 1e-10, "term_pool_texels": 256},
}

#: Knobs that change only speed or peak memory, never a result: the fits and the NDF maps are
#: the same bit for bit whatever their values (tests/test_workflow_config.py). The pipeline
#: leaves them out of every stage's params, so changing them re-runs nothing.
SPEED_KNOBS = ("chunk_texels", "threads")

#: The knobs :func:`pilefit.fit.ndf.estimate_ndf` (eq. 7-8) reads besides the speed knobs: the
#: params of the pipeline's NDF maps diagnostic (tests/test_workflow_config.py records the keys
#: it reads). The per-tile fit reads every knob.
NDF_KNOBS = ("ndf_resolution", "ndf_samples", "seed")

#: What ``pilefit fit`` and the pipeline put over the preset unless the user sets the key: detect
#: the light-transport terms and the view noise from the state's pooled subsample and switch
#: them on only where the data need them (:func:`pilefit.fit.pool.resolve_auto`). The library's
#: own :data:`DEFAULTS` stay the paper's eq. 5 with uniform pairs.
DETECT_DEFAULTS = {"terms": "auto", "pair_weights": "auto"}

__all__ += ["SPEED_KNOBS", "NDF_KNOBS", "DETECT_DEFAULTS"]

_CHOICES = {
    "mode": ("rgb", "luminance"),
    "dtype": ("float64", "float32"),
    "model_selection": ("none", "bic", "psnr_target"),
    "term_selection": ("bic", "holdout", "always"),
    "term_scope": ("sample", "texel"),
    "pair_weights": ("uniform", "view_noise", "auto"),
}


#: nlopt's algorithm names (``GN_*``, ``GD_*``, ``LN_*``, ``LD_*``, ``G_*``, ``AUGLAG*``); the
#: schema's ``fit.solver`` pattern admits upper-case names, this list decides.
_NLOPT_NAME = re.compile(r"^((GN|GD|LN|LD|G)_[A-Z0-9_]+|AUGLAG(_EQ)?)$")

#: Algorithms nlopt cannot run on their own (a subsidiary local optimizer is required) or that
#: this build of nlopt lacks (``invalid_argument`` on every call): every texel would fail.
NLOPT_UNUSABLE = ("AUGLAG", "AUGLAG_EQ", "G_MLSL", "G_MLSL_LDS", "LD_LBFGS_NOCEDAL")


def nlopt_algorithms():
    """The nlopt algorithm names the ``'nlopt:NAME'`` solver accepts, sorted.

    The module's integer constants of the algorithm-name shape (:data:`_NLOPT_NAME`) below
    ``nlopt.NUM_ALGORITHMS``, less :data:`NLOPT_UNUSABLE`; return codes (``SUCCESS``), classes
    (``opt``) and dunder names are not algorithms.
    """
    # deferred: nlopt only to check an nlopt:* solver name
    import nlopt

    return sorted(n for n in dir(nlopt) if _NLOPT_NAME.match(n) and n not in NLOPT_UNUSABLE
                  and type(getattr(nlopt, n)) is int and 0 <= getattr(nlopt, n) < nlopt.NUM_ALGORITHMS)


def _check_solver(value):
    if value == "lm":
        return value
    if isinstance(value, str) and value.startswith("nlopt:"):
        name = value.split(":", 1)[1]
        known = nlopt_algorithms()
        if name not in known:
            raise ValueError(f"option 'solver': {name!r} is not an nlopt algorithm this solver can run; "
                             f"choose one of {', '.join(known)}")
        return value
    raise ValueError(f"option 'solver': expected 'lm' or 'nlopt:ALGORITHM', got {value!r}")


def _as_type(key, value, proto):
    """Coerce ``value`` to the type of the default ``proto``; ValueError naming ``key``."""
    try:
        if key == "fresnel_ior":
            if value is None or (isinstance(value, str) and value.lower() in ("none", "null", "")):
                return None
            raise ValueError("a Fresnel factor is not supported by the compiled kernels; use None")
        if isinstance(proto, bool):
            if isinstance(value, str):
                return value.lower() in ("1", "true", "yes")
            return bool(value)
        if isinstance(proto, int):
            if isinstance(value, float) and not value.is_integer():
                raise ValueError("not an integer")
            return int(value)
        if isinstance(proto, float):
            return float(value)
        if isinstance(proto, tuple):
            if isinstance(value, str):
                value = [v for v in value.replace("(", "").replace(")", "").split(",") if v.strip()]
            vals = tuple(float(v) for v in value)
            if len(vals) != len(proto):
                raise ValueError(f"expected {len(proto)} numbers")
            return vals
        return str(value)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"option {key!r}: bad value {value!r} ({exc})") from None


def parse_override(text):
    """``'key=value'`` (from ``--set``) -> ``(key, value string)``; ValueError if malformed."""
    if "=" not in text:
        raise ValueError(f"--set expects key=value, got {text!r}")
    k, v = text.split("=", 1)
    return k.strip(), v.strip()


def resolve_options(preset=None, overrides=None):
    """Merge ``DEFAULTS``, a preset and overrides into a validated options dict.

    Parameters
    ----------
    preset : str or None
        One of ``PRESETS`` (``None`` = ``'balanced'``).
    overrides : dict or iterable of 'key=value' strings, optional
        Values may be strings (as from the command line); they are coerced to the type
        of the default.

    Returns
    -------
    dict with exactly the keys of ``DEFAULTS``.

    Raises
    ------
    ValueError
        Unknown preset, unknown key or bad value (the message names the key).
    """
    name = "balanced" if preset is None else preset
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; choose one of {sorted(PRESETS)}")
    opts = copy.deepcopy(DEFAULTS)
    opts.update(PRESETS[name])
    if overrides is None:
        overrides = {}
    if not isinstance(overrides, dict):
        overrides = dict(parse_override(s) for s in overrides)
    for key, value in overrides.items():
        if key not in DEFAULTS:
            raise ValueError(f"unknown option {key!r}; known: {sorted(DEFAULTS)}")
        opts[key] = _as_type(key, value, DEFAULTS[key]) if key != "solver" else value
    opts["solver"] = _check_solver(opts["solver"])
    try:
        if str(opts["terms"]).strip().lower() == "auto":  # decided per state from the pooled subsample
            opts["terms"] = "auto"
        else:
            opts["terms"] = "+".join(parse_terms(opts["terms"])) or "none"  # canonical spelling
    except ValueError as exc:
        raise ValueError(f"option 'terms': {exc}") from None
    if opts["terms"] not in ("none", "auto") and opts["solver"] != "lm":
        raise ValueError(f"option 'terms': the light-transport terms are fitted by the 'lm' solver only, "
                         f"not {opts['solver']!r}")
    for key, choices in _CHOICES.items():
        if opts[key] not in choices:
            raise ValueError(f"option {key!r}: expected one of {choices}, got {opts[key]!r}")
    for key in ("ndf_resolution", "ndf_samples", "max_iterations", "chunk_texels", "term_pool_texels"):
        if opts[key] < 1:
            raise ValueError(f"option {key!r} must be >= 1, got {opts[key]}")
    for key in ("n_pairs", "threads", "seed"):
        if opts[key] < 0:
            raise ValueError(f"option {key!r} must be >= 0, got {opts[key]}")
    for key, hi in MAXIMA.items():
        if opts[key] > hi:
            raise ValueError(f"option {key!r} must be <= {hi}, got {opts[key]}")
    if not 0 <= opts["holdout"] <= 1:
        raise ValueError(f"option 'holdout' must be a fraction of n_pairs in [0, 1], got {opts['holdout']}")
    for key in ("ftol", "xtol", "gtol", "terms_ftol", "psnr_target"):
        if not math.isfinite(opts[key]) or (key != "psnr_target" and not opts[key] >= 0):
            raise ValueError(f"option {key!r} must be a finite number"
                             + (" >= 0" if key != "psnr_target" else "") + f", got {opts[key]}")
    lo, hi = opts["sigma_bounds"]
    if not (0 < lo < hi < math.inf):
        raise ValueError(f"option 'sigma_bounds' must satisfy 0 < lo < hi, got {opts['sigma_bounds']}")
    return opts
