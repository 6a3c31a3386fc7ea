"""Ablation study of the fit: what registration and the light-transport terms each buy.

One command regenerates ``docs/ablation.md`` (also ``make ablation``)::

    .venv/bin/python benchmarks/ablation.py

(``--size N``: texels per side, default :data:`SIZE`; ``--quick``: a tiny version for the tests, written to
``OUT/ablation.md``; ``--out``: the data cache and the CSV, default ``benchmarks/out/ablation``;
``--datasets A,B``: only these of :data:`DATASETS`, e.g. the pile height field at the issue's
64 x 64 texels, ``--size 64 --datasets "default + height field" --docs docs/ablation-64.md``.)

Rows (:data:`CONFIGS`) are fit configurations, each the ``balanced`` preset plus option
overrides and, for the registration rows, :mod:`pilefit.parallax` before the fit:

* ``today`` -- the ``balanced`` preset as it is (plain eq. 5);
* ``+ registration`` -- the height is estimated from the file's view images
  (:func:`pilefit.parallax.estimate_height`, periodic borders as the synthetic fabric is) and the
  fit reads the source through it (:class:`pilefit.parallax.RegisteredBTF`), as the pipeline's
  ``register`` stage and tiles do; where the model selection of the estimate finds no parallax
  (height 0) the source is fitted as is;
* ``+ masking``, ``+ multiscatter``, ``+ lobe2`` -- the fit option ``terms`` (the default
  ``term_scope: sample``: one weight per term for the state, from a subsample; per-texel
  selection by the default ``term_selection``);
* ``+ all terms, selection`` -- ``terms: all`` with ``term_selection: bic``;
* ``+ registration, view-noise pairs`` -- registration and ``pair_weights: view_noise`` (the fit
  pairs drawn by the inverse noise variance of their view, :mod:`pilefit.fit.pool`);
* ``everything on, per-texel term weights`` -- everything but with ``term_scope: texel`` (each
  texel fits its own term weights);
* ``everything on, uniform pairs`` -- everything but with uniformly drawn pairs;
* ``everything on`` -- registration, all terms with selection, view-noise pairs (the must-show
  row: the last).

A row whose options this version of :data:`pilefit.fit.options.DEFAULTS` lacks is listed as
not available, not measured.

Datasets (:data:`DATASETS`, one brushed state, synthesised by
:func:`pilefit.btf.synthesize_dataset` and cached under ``OUT/data``): the realistic default
(:data:`DEFAULT_EFFECTS`: noise, shadowing, interreflection, parallax, DFMF K = 64), each effect
alone on top of :data:`CLEAN_EFFECTS` (1 % noise, lossless; the noise floor and the compression
together), the clean data, and the default data with the physical parallax (a pile height field,
``docs/registration.md``). The must-show targets of the issue are checked on the everything-on
row (:data:`MUST_SHOW`), and on the clean data every configuration must keep today's accuracy.

Every fit is :func:`pilefit.fit.fit_btf` over one tile (the state's pooled estimates, then the pipeline's per-tile stage: NDF, initial guess,
least squares, held-out PSNR) with one numba / BLAS thread, all rows of a dataset one after the
other in the same process; time is the process's CPU time (per core). Errors against the
synthetic truth: :func:`pilefit.diagnostics.parameter_errors`.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

sys.path[:0] = [str(Path(__file__).resolve().parents[1])]  # run as `python benchmarks/ablation.py`

# benchmarks.common before numpy: it pins numba / BLAS to one core before they load
from benchmarks.common import ROOT, make_synthetic  # noqa: E402, I001
import numpy as np  # noqa: E402
from pilefit import bench  # noqa: E402
from pilefit.atomic import write_text  # noqa: E402
from pilefit.btf import CLEAN_EFFECTS, DEFAULT_EFFECTS, read_btf  # noqa: E402
from pilefit.diagnostics import error_summary, parameter_errors  # noqa: E402
from pilefit.fit import fit_btf  # noqa: E402
from pilefit.fit.options import DEFAULTS, resolve_options  # noqa: E402
from pilefit.parallax import btf_view_images, estimate_height  # noqa: E402
from pilefit.parallax import RegisteredBTF  # noqa: E402
from pilefit.terms import TERM_BITS  # noqa: E402

__all__ = ["CONFIGS", "DATASETS", "MUST_SHOW", "COLUMNS", "run", "main"]

#: The fit configurations: label, registration on/off, option overrides of the preset.
CONFIGS = [
    {"label": "today", "register": False, "overrides": {}},
    {"label": "+ registration", "register": True, "overrides": {}},
    {"label": "+ masking", "register": False, "overrides": {"terms": "masking"}},
    {"label": "+ multiscatter", "register": False, "overrides": {"terms": "multiscatter"}},
    {"label": "+ lobe2", "register": False, "overrides": {"terms": "lobe2"}},
    {"label": "+ all terms, selection", "register": False,
     "overrides": {"terms": "all", "term_selection": "bic"}},
    {"label": "+ registration, view-noise pairs", "register": True, "overrides": {"pair_weights": "view_noise"}},
    {"label": "everything on, per-texel term weights", "register": True,
     "overrides": {"terms": "all", "term_selection": "bic", "term_scope": "texel", "pair_weights": "view_noise"}},
    {"label": "everything on, uniform pairs", "register": True, "overrides": {"terms": "all", "term_selection": "bic"}},
    {"label": "everything on", "register": True,
     "overrides": {"terms": "all", "term_selection": "bic", "pair_weights": "view_noise"}},
]

#: Texels per side of the study (whole study about 10 minutes on 2 shared cores).
SIZE = 24

#: Amplitude of the pile height field of the last dataset (texels; ``docs/registration.md``).
HEIGHT_AMPLITUDE = 2.0

#: The synthetic datasets: name -> effects (None: DEFAULT_EFFECTS).
DATASETS = {
    "default": None,
    "shadowing only": dict(CLEAN_EFFECTS, shadowing=DEFAULT_EFFECTS["shadowing"]),
    "interreflection only": dict(CLEAN_EFFECTS, interreflection=DEFAULT_EFFECTS["interreflection"]),
    "parallax only": dict(CLEAN_EFFECTS, parallax=DEFAULT_EFFECTS["parallax"]),
    # the storage effects of the default data: the sensor's noise floor and the DFMF truncation
    "noise floor + compression only": dict(CLEAN_EFFECTS, noise_floor=DEFAULT_EFFECTS["noise_floor"],
                                           compression=DEFAULT_EFFECTS["compression"]),
    "clean": CLEAN_EFFECTS,
    # the physical parallax (a pile height field, not a rounded shift per view), for the registration
    "default + height field": dict(DEFAULT_EFFECTS, height_field={"amplitude": HEIGHT_AMPLITUDE}),
}

# the targets both lists share: (row key, comparison, bound, text)
_NORMAL = ("normal_deg_median", "<=", 2.0, "median normal error <= 2 deg")
_TANGENT = ("tangent_deg_median", "<=", 3.0, "median tangent error <= 3 deg")
_SHARE_20DB = ("holdout_20db_share", ">=", 0.99, ">= 99 % of texels with held-out PSNR >= 20 dB")
_COST = ("cost_ratio", "<=", 2.0, "cost <= 2x balanced (registration + fit against today's fit)")

#: The issue's must-show targets of the everything-on row on the default data:
#: (row key, comparison, bound, text).
MUST_SHOW = [
    _NORMAL,
    _TANGENT,
    ("sigma_rel_median", "<=", 0.05, "median sigma error <= 5 %"),
    ("ks_rel_median", "<=", 0.10, "median ks error <= 10 %"),
    ("kd_rel_median", "<=", 0.25, "median kd error <= 25 %"),
    ("psnr_holdout_median", ">=", 28.0, "held-out PSNR median >= 28 dB"),
    _SHARE_20DB,
    _COST,
]

#: Datasets the must-show is checked on: the issue's (the default data) and the physical parallax.
MUST_SHOW_DATA = ("default", "default + height field")

#: The targets for a pile that stands above the plane, on the everything-on row of the
#: **default + height field** data (the registration's height estimate against the truth too).
MUST_SHOW_PILE = [
    _NORMAL,
    _TANGENT,
    ("sigma_rel_median", "<=", 0.06, "median sigma error <= 6 %"),
    ("ks_rel_median", "<=", 0.12, "median ks error <= 12 %"),
    ("psnr_holdout_median", ">=", 30.0, "held-out PSNR median >= 30 dB"),
    _SHARE_20DB,
    ("height_err_median", "<=", 0.15, "height error median <= 0.15 texel"),
    _COST,
]
PILE_DATA = "default + height field"

#: Clean data: a configuration keeps the clean-data accuracy when each median parameter error is
#: at most CLEAN_FACTOR x today's + CLEAN_SLACK (same units) and the held-out PSNR median is at
#: most CLEAN_DB below today's.
CLEAN_FACTOR, CLEAN_DB = 1.5, 0.5
CLEAN_SLACK = {"normal_deg_median": 0.01, "tangent_deg_median": 0.01, "sigma_rel_median": 1e-3,
               "ks_rel_median": 1e-3, "kd_rel_median": 5e-3}

COLUMNS = ["label", "normal_deg_median", "normal_deg_p95", "tangent_deg_median", "sigma_rel_median",
           "ks_rel_median", "kd_rel_median", "psnr_median", "psnr_holdout_median", "holdout_20db_share",
           "masking_share", "multiscatter_share", "lobe2_share", "masking_median", "multiscatter_median",
           "lobe2_median", "ms_per_texel", "register_ms_per_texel", "height_err_median"]
HEADERS = ["configuration", "normal deg", "normal p95", "tangent deg", "sigma rel", "ks rel", "kd rel",
           "fit PSNR", "held-out PSNR", "held-out >= 20 dB", "masking share", "multiscatter share",
           "lobe2 share", "s median", "m median", "w median", "ms/texel/core", "of which registration",
           "height error"]


def available(cfg):
    """Whether this version's fit options have every key the configuration overrides."""
    return all(k in DEFAULTS for k in cfg["overrides"])


def metrics(fit, truth):
    """One table row's numbers from a fit (h, w, ...) and its truth."""
    e = error_summary(parameter_errors(fit, truth))
    row = {}
    for k in bench.ERROR_KEYS:
        row[f"{k}_median"] = e[k]["median"]
        row[f"{k}_p95"] = e[k]["p95"]
    row["psnr_median"] = bench.psnr_stats(fit["psnr"])[0]
    held = np.asarray(fit.get("psnr_holdout", np.nan), dtype=np.float64)
    ok = np.isfinite(held)
    row["psnr_holdout_median"] = bench.psnr_stats(held, ok)[0] if ok.any() else float("nan")
    row["holdout_20db_share"] = float(np.mean(held >= 20.0)) if ok.any() else float("nan")
    row["finite_share"] = float(np.mean(bench.all_finite(fit)))
    bits = np.asarray(fit["terms"]).astype(np.int64) if "terms" in fit else None
    for name, bit in TERM_BITS.items():
        if bits is None:
            continue  # no term fitted: the cells stay empty
        sel = (bits & bit) > 0
        row[f"{name}_share"] = float(np.mean(sel))
        v = np.asarray(fit.get(name, np.zeros(sel.shape)), dtype=np.float64)
        row[f"{name}_median"] = float(np.median(v[sel])) if sel.any() else float("nan")
    return row


def registration(src_path):
    """Registration as the pipeline does it: ``(the BTF to fit, CPU s, note, height (H, W))``.

    The height is estimated from the file's view images (:func:`pilefit.parallax.btf_view_images`,
    computed on the factors) and the fit reads the source through it
    (:class:`pilefit.parallax.RegisteredBTF`, periodic borders as the synthetic fabric is), as
    the pipeline's tiles do; the estimate is timed (CPU), the registered reads are the fit's.
    Where the estimate is height 0 everywhere (no parallax found) the source is fitted as is.
    """
    btf = read_btf(src_path)
    c0 = time.process_time()
    est = estimate_height(btf_view_images(btf), btf.views, mode="wrap")
    cpu = time.process_time() - c0
    if not np.any(est["height"]) and not np.any(est["view_offset"]):
        return btf, cpu, est["note"], est["height"]
    note = (f"height median {np.median(est['height']):.3f} texels, "
            f"plane offset {est['offset']:.3f}; {est['note']}")
    return RegisteredBTF(btf, est["height"], est["view_offset"], mode="wrap"), cpu, note, est["height"]


def run(size, state, seed, out, preset="balanced", datasets=None, configs=None, repeat=1, log=print):
    """Fit every configuration on every dataset; returns ``(rows, notes)``.

    ``rows``: one dict per (dataset, configuration) with the keys of :data:`COLUMNS` (missing
    where not measured) plus ``dataset``, ``available``, ``texels``.
    ``repeat``: rounds on the datasets of :data:`MUST_SHOW_DATA`, each fitting every
    configuration once (and registering once); the shortest CPU time of each counts (the
    results are the same bit for bit); one round elsewhere.
    """
    datasets = DATASETS if datasets is None else datasets
    configs = CONFIGS if configs is None else configs
    rows, notes = [], {}
    base = {"threads": 1, "seed": seed}
    # warm-up (not timed): every compiled kernel of every available configuration, on 2 x 2 texels
    # (of a file of at most 24 x 24: a lossless 64 x 64 one would take minutes to write)
    warm = min(size, SIZE)
    path, _ = make_synthetic(out / "data" / f"clean-{warm}-seed{seed}-{state}", warm, seed, state, CLEAN_EFFECTS)
    btf = read_btf(path)
    for cfg in configs:
        if available(cfg):
            fit_btf(btf, resolve_options(preset, dict(base, **cfg["overrides"])), tile=2, region=(0, 0, 2, 2))
    if any(c["register"] for c in configs):  # the registration's kernels, on 8 x 8 texels
        registration(path)
    for name, eff in datasets.items():
        tag = "".join(c if c.isalnum() else "-" for c in name)
        path, truth = make_synthetic(out / "data" / f"{tag}-{size}-seed{seed}-{state}", size, seed, state,
                                     eff)
        true_height = _true_height(path, state)
        n = size * size
        live = [cfg for cfg in configs if available(cfg)]
        fits, cpu = {}, {cfg["label"]: math.inf for cfg in live}
        reg, reg_cpu = None, math.inf
        # rounds: every configuration once per round, the shortest CPU time of each counts, so
        # a slow spell of the machine hits all configurations alike (the results are the same
        # bit for bit in every round)
        for _ in range(repeat if name in MUST_SHOW_DATA else 1):
            if any(c["register"] for c in live):  # the same registration for every row using it
                reg = registration(path)
                reg_cpu = min(reg_cpu, reg[1])
                notes[name] = reg[2] + ("; the fit reads the source through the height map"
                                        if isinstance(reg[0], RegisteredBTF) else
                                        "; nothing resampled, the source fitted as is")
            for cfg in live:
                opts = resolve_options(preset, dict(base, **cfg["overrides"]))
                fbtf = reg[0] if cfg["register"] else read_btf(path)
                c0 = time.process_time()
                fits[cfg["label"]] = fit_btf(fbtf, opts, tile=size, region=(0, 0, size, size))[0]
                cpu[cfg["label"]] = min(cpu[cfg["label"]], time.process_time() - c0)
        for cfg in configs:
            row = {"dataset": name, "label": cfg["label"], "available": available(cfg), "texels": n}
            if not row["available"]:
                missing = [k for k in cfg["overrides"] if k not in DEFAULTS]
                row["label"] += f" (not available: no option {', '.join(missing)})"
                rows.append(row)
                continue
            row.update(metrics(fits[cfg["label"]], truth))
            row["truth_kd_median"] = float(np.median(truth["kd"]))
            row["truth_ks_median"] = float(np.median(truth["ks"]))
            r_cpu = reg_cpu if cfg["register"] else 0.0
            row["ms_per_texel"] = 1e3 * (cpu[cfg["label"]] + r_cpu) / n
            row["register_ms_per_texel"] = 1e3 * r_cpu / n
            if cfg["register"] and true_height is not None:  # the estimate against the pile's truth
                row["height_err_median"] = float(np.median(np.abs(reg[3] - true_height)))
            rows.append(row)
            log(f"[{name}] {cfg['label']:<24} normal {row['normal_deg_median']:6.2f} deg  "
                f"tangent {row['tangent_deg_median']:6.2f}  held-out {row['psnr_holdout_median']:6.2f} dB  "
                f"{row['ms_per_texel']:6.2f} ms/texel", flush=True)
    return rows, notes


def _true_height(btf_path, state):
    """The truth's ``height`` map beside a synthetic file (the pile height field), or None."""
    from pilefit.textures import read_texture

    truth = read_texture(Path(btf_path).parent / "truth" / f"{state}.exr")
    return np.asarray(truth["height"], dtype=np.float64) if "height" in truth else None


def _passes(value, op, bound):
    if not (isinstance(value, (int, float)) and math.isfinite(value)):
        return False
    return value <= bound if op == "<=" else value >= bound


def _judge(by, name, targets):
    """``(text, value, passed)`` per target for the everything-on row of dataset ``name`` (its
    cost against the same dataset's ``today`` row); None where either row was not measured."""
    top, today = by.get((name, CONFIGS[-1]["label"])), by.get((name, CONFIGS[0]["label"]))
    if top is None or today is None:
        return None
    top = dict(top, cost_ratio=top["ms_per_texel"] / today["ms_per_texel"])
    return [(text, top.get(key, float("nan")), _passes(top.get(key), op, bound)) for key, op, bound, text in targets]


def verdicts(rows):
    """The must-show checks of the everything-on row, and the clean-data checks.

    Returns ``(must, clean, pile)``: ``must`` maps each of :data:`MUST_SHOW_DATA` measured to a list of
    ``(text, value, passed)``; ``clean`` a list of ``(configuration, what got worse, kept)``;
    ``pile`` the same list for :data:`MUST_SHOW_PILE` on :data:`PILE_DATA` (empty: not measured).
    """
    by = {(r["dataset"], r["label"]): r for r in rows if r.get("available")}
    must = {name: _judge(by, name, MUST_SHOW) for name in MUST_SHOW_DATA}
    must = {name: checks for name, checks in must.items() if checks is not None}
    clean = []
    ref = by.get(("clean", CONFIGS[0]["label"]))
    if ref is not None:
        for r in rows:
            if r["dataset"] != "clean" or not r.get("available") or r["label"] == ref["label"]:
                continue
            bad = [k.replace("_median", "") for k, slack in CLEAN_SLACK.items()
                   if not _passes(r[k], "<=", CLEAN_FACTOR * ref[k] + slack)]
            if not _passes(r["psnr_holdout_median"], ">=", ref["psnr_holdout_median"] - CLEAN_DB):
                bad.append("held-out PSNR")
            clean.append((r["label"], ", ".join(bad) or "-", not bad))
    return must, clean, _judge(by, PILE_DATA, MUST_SHOW_PILE) or []


#: Cell formats of the tables (others: 3 significant digits).
_FORMATS = {"normal_deg_median": ".2f", "normal_deg_p95": ".1f", "tangent_deg_median": ".2f", "psnr_median": ".1f",
            "psnr_holdout_median": ".1f", "holdout_20db_share": ".3f", "masking_share": ".3f",
            "multiscatter_share": ".3f", "lobe2_share": ".3f", "ms_per_texel": ".2f", "register_ms_per_texel": ".2f",
            "height_err_median": ".3f"}


def _cells(row):
    """A row with the columns of :data:`_FORMATS` as formatted strings."""
    out = dict(row)
    for k, f in _FORMATS.items():
        if isinstance(out.get(k), float) and math.isfinite(out[k]):
            out[k] = format(out[k], f)
    return out


def write_docs(path, command, rows, notes, size, state, seconds, preset, repeat=1):
    must, clean, pile = verdicts(rows)
    kd_true = next((r["truth_kd_median"] for r in rows if "truth_kd_median" in r), None)
    ks_true = next((r["truth_ks_median"] for r in rows if "truth_ks_median" in r), None)
    n_avail = sum(1 for c in CONFIGS if available(c))
    L = ["# Ablation: registration and light-transport terms", "",
         f"Produced by `{command}`" + (" or `make ablation`" if command.endswith("ablation.py") else "")
         + f" ({time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, "
         f"{seconds / 60:.1f} min wall on a machine with {os.cpu_count()} cores shared with other jobs).", "",
         f"One brushed state (`{state}`), {size} x {size} texels, the 151 x 151 Dome 1 pairs; every "
         f"configuration is the `{preset}` preset plus option overrides, fitted by `pilefit.fit.fit_btf` "
         "(the pipeline's per-tile stage) with one numba / BLAS thread; all configurations of a dataset "
         "run one after the other in the same process, so their times compare. *ms/texel/core*: CPU "
         "time per texel of the fit, plus, for the registration rows, of the height estimate (*of which "
         "registration*; as in the pipeline, the fit then reads the source through the height map, and "
         "those reads are the fit's time). The lossless datasets "
         "(those on top of `CLEAN_EFFECTS`) are full-rank DFMF files (K = texels), whose pairs cost more "
         "to decode than the K = 64 files': compare times within a dataset. On the must-show datasets "
         f"(**{'**, **'.join(MUST_SHOW_DATA)}**) the fits ran in {repeat} round(s), each fitting every "
         "configuration once and registering once, and the shortest CPU time of each counts (a slow spell "
         "of the machine then hits every configuration alike).", "",
         "Errors against the synthetic truth are medians over texels of "
         "`pilefit.diagnostics.parameter_errors` (normal, tangent: degrees; sigma, ks, kd: relative); "
         "*normal p95* the 95th percentile. *fit PSNR*: median angular PSNR over the fitted pairs; "
         "*held-out PSNR*: median of the `psnr_holdout` channel (10 % extra pairs the fit never saw), "
         "*held-out >= 20 dB* the share of texels reaching 20 dB. *masking / multiscatter / lobe2 share*: "
         "share of texels whose `terms` channel has the term's bit (1, 2, 4); *s / m / w median*: the fitted "
         "`masking` / `multiscatter` / `lobe2` weight, median over the texels that kept the term (the synthetic "
         f"truth: shadowing s = {DEFAULT_EFFECTS['shadowing']}, interreflection m = "
         f"{DEFAULT_EFFECTS['interreflection']}, the same formulas as the terms; no second lobe). Empty: not "
         "fitted."
         + (f" The fabric's true kd is small (median {kd_true:.3g} against ks {ks_true:.3g}): kd rel is "
            "relative to these small values, and a kd fitted as 0 gives kd rel = 1." if kd_true is not None
            else ""), ""]
    if n_avail < len(CONFIGS):
        miss = sorted({k for c in CONFIGS for k in c["overrides"] if k not in DEFAULTS})
        L += [f"**Not measured**: {len(CONFIGS) - n_avail} of the {len(CONFIGS)} configurations need the fit "
              f"option(s) {', '.join('`' + m + '`' for m in miss)}, which this version of "
              "`pilefit.fit.options.DEFAULTS` does not have.", ""]
    L += ["Datasets: **default** -- `DEFAULT_EFFECTS` (1 % noise + floor, shadowing 0.5, interreflection "
          "0.05, parallax 0.5 texel per unit tan as a whole-texel shift of each view, DFMF K = 64); "
          "**shadowing / interreflection / parallax only** -- that effect at its default strength on top of "
          "`CLEAN_EFFECTS` (1 % noise, lossless); **noise floor + compression only** -- the default data's "
          "absolute noise floor (2e-4) and DFMF K = 64 on top of `CLEAN_EFFECTS`; **clean** -- "
          "`CLEAN_EFFECTS`, nothing to explain; "
          "**default + height field** -- `DEFAULT_EFFECTS` with the physical parallax of "
          "`docs/registration.md` (a pile height field of "
          f"{HEIGHT_AMPLITUDE / 4:g} to {HEIGHT_AMPLITUDE:g} texels above the 0.5 texel plane, "
          "each view showing the first surface point along its ray).", ""]
    for name in dict.fromkeys(r["dataset"] for r in rows):
        rs = [r for r in rows if r["dataset"] == name]
        L += [f"## {name}", "", bench.markdown_table([_cells(r) for r in rs], COLUMNS, HEADERS)]
        if name in notes:
            L += [f"Registration: {notes[name]}.", ""]
    L += ["## Must-show (everything on)", "",
          "The issue's targets for the everything-on row on the **default** data; the same on the data "
          "with the physical parallax (**default + height field**) beside them, where measured.", ""]
    if must:
        names = list(must)
        L += ["| target | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]
        for i, (t, _, _) in enumerate(must[names[0]]):
            L.append(f"| {t} | " + " | ".join(f"{must[n][i][1]:.4f} {'pass' if must[n][i][2] else '**FAIL**'}"
                                           for n in names) + " |")
        L += ["", "*cost*: ms/texel/core of the everything-on row (registration estimate + resampling + fit) "
              "over the `today` row's, both measured in this run on the same data.", ""]
        if "whole-texel" in notes.get("default", ""):
            L += ["On the default data the registration found the synthetic parallax's whole-texel shift of each "
                  "view (`round(0.5 tan theta_o)` texels, `pilefit.btf.synth_render.parallax_offsets`) and undid it "
                  "exactly; a real pile's parallax is not a whole-texel translation per view, so the "
                  "**default + height field** column is the closer test of what registration buys on "
                  "measured data.", ""]
    else:
        L += ["Not measured: the everything-on configuration is not available in this version.", ""]
    if pile:
        L += ["## Must-show for a pile above the plane (everything on, default + height field)", "",
              "The targets for pile that stands above the plane, on the everything-on row of the "
              "**default + height field** data; *height error*: median over the texels of the "
              "registration's estimate against the true height map (texels).", "",
              "| target | value | verdict |", "|---|---|---|"]
        L += [f"| {t} | {v:.4f} | {'pass' if ok else '**FAIL**'} |" for t, v, ok in pile]
        L.append("")
    L += ["## Clean data: accuracy kept", "",
          f"A configuration keeps the clean-data accuracy when each median parameter error is at most "
          f"{CLEAN_FACTOR} x today's + a small slack ({', '.join(f'{k[:-7]} {v:g}' for k, v in CLEAN_SLACK.items())}) "
          f"and its held-out PSNR median at most {CLEAN_DB} dB below today's.", ""]
    if clean:
        L += ["| configuration | worse than allowed | verdict |", "|---|---|---|"]
        L += [f"| {lab} | {bad} | {'kept' if ok else 'LOST'} |" for lab, bad, ok in clean]
        L.append("")
    else:
        L += ["Not measured: the **clean** dataset is not in this run.", ""]
    write_text(path, "\n".join(L) + "\n")
    return must, clean, pile


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--size", type=int, default=None, help=f"texels per side (default {SIZE}; 6 with --quick)")
    ap.add_argument("--state", default="center_right", help="brushed state of the synthetic fabric")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "out" / "ablation"),
                    help="data cache and ablation.csv")
    ap.add_argument("--docs", default=None, help="markdown report (default docs/ablation.md; OUT/ablation.md "
                                                 "with --quick)")
    ap.add_argument("--repeat", type=int, default=None,
                    help="rounds on the must-show datasets (every configuration fitted once per round), "
                         "the shortest CPU time of each counts (default 4; 1 with --quick)")
    ap.add_argument("--datasets", default=None,
                    help=f"comma-separated datasets of the study (default all: {', '.join(DATASETS)})")
    ap.add_argument("--quick", action="store_true",
                    help="tiny version for the tests: 6 x 6 texels, the fast preset, default and clean data")
    a = ap.parse_args(argv)
    size = a.size if a.size is not None else (6 if a.quick else SIZE)
    if size < 2:
        ap.error(f"--size must be >= 2, got {size}")
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    preset = "fast" if a.quick else "balanced"
    names = ["default", "clean"] if a.quick else list(DATASETS)
    if a.datasets is not None:
        names = [x.strip() for x in a.datasets.split(",") if x.strip()]
        unknown = [x for x in names if x not in DATASETS]
        if unknown or not names:
            ap.error(f"--datasets: unknown {unknown or 'empty list'}; known: {', '.join(DATASETS)}")
    datasets = {k: DATASETS[k] for k in names}
    doc = Path(a.docs) if a.docs else (out / "ablation.md" if a.quick else ROOT / "docs" / "ablation.md")
    command = ".venv/bin/python benchmarks/ablation.py" + (f" --size {size}" if a.size is not None else "") + (
        " --quick" if a.quick else "") + (f' --datasets "{a.datasets}"' if a.datasets is not None else "") + (
        f" --docs {a.docs}" if a.docs else "") + (f" --repeat {a.repeat}" if a.repeat is not None else "")
    t0 = time.perf_counter()
    repeat = a.repeat if a.repeat is not None else (1 if a.quick else 4)
    if repeat < 1:
        ap.error(f"--repeat must be >= 1, got {repeat}")
    try:
        rows, notes = run(size, a.state, a.seed, out, preset=preset, datasets=datasets, repeat=repeat)
    except (ValueError, OSError) as exc:  # bad state, seed, a full disk: one line, no traceback
        print(f"ablation: error: {exc}", file=sys.stderr)
        return 2
    seconds = time.perf_counter() - t0
    bench.write_csv(rows, out / "ablation.csv")
    must, clean, pile = write_docs(doc, command, rows, notes, size, a.state, seconds, preset, repeat)
    if not must:
        print("must-show: the everything-on configuration is not available in this version")
    for name, checks in must.items():
        print(f"must-show (everything on, {name} data):")
        for t, v, ok in checks:
            print(f"  {'pass' if ok else 'FAIL'}  {t}: {v:.4f}")
    if pile:
        print(f"must-show for a pile above the plane (everything on, {PILE_DATA} data):")
        for t, v, ok in pile:
            print(f"  {'pass' if ok else 'FAIL'}  {t}: {v:.4f}")
    for lab, bad, ok in clean:
        print(f"  clean data, {lab}: {'kept' if ok else 'LOST (' + bad + ')'}")
    print(f"wrote {doc} and {out / 'ablation.csv'} in {seconds:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
