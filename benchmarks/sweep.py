"""Speed / accuracy sweep of the per-texel fit, the stability table and the scaling runs.

One command produces everything (tables, Pareto plot, docs/speed-accuracy.md)::

    .venv/bin/python benchmarks/sweep.py --config benchmarks/sweep.yaml --out benchmarks/out/

(``--quick``: a ~1-2 minute version on fewer texels and points; ``--only sweep|stability|scaling``.)

Each sweep point is one set of fitting options (``pilefit.fit.resolve_options``) applied to one
dataset: the NDF (eq. 7-8), the initial guess (eq. 9-12) and the solver (eq. 13-15), exactly the
stages of :func:`pilefit.fit.fit_btf`, run with one numba thread (``NUMBA_NUM_THREADS=1``, set
before numba is imported) and timed by the process's CPU time, so the time is per core and
does not depend on the other jobs on the machine. The NDF maps depend only on
``(ndf_resolution, ndf_samples, seed)``: they are computed once per dataset and setting, timed,
and that time (per texel) is charged to every point using them. Peak memory is the
``tracemalloc`` peak (NumPy allocations; numba's internal scratch is not traced) over the point.
Datasets (16 x 16 texels by default, cached under ``OUT/data``):

* ``clean``: :func:`pilefit.btf.synthesize_dataset` with :data:`CLEAN_EFFECTS` (1 % noise);
* ``realistic``: the same fabric with :data:`DEFAULT_EFFECTS` (noise, shadowing, interreflection,
  parallax, 64-component DFMF compression);
* ``real``: a crop of the real Alcantara fits (``../shared/data/alcantara-fits``) rendered with
  eq. 5 and 1 % noise (the fits are the ground truth); skipped when the data are absent.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import shutil
import sys
import time
from pathlib import Path

sys.path[:0] = [str(Path(__file__).resolve().parents[1])]  # run as `python benchmarks/sweep.py`: `benchmarks` importable

# benchmarks.common before numpy: it pins numba / BLAS to one core before they load
from benchmarks.common import ROOT, load_config, load_real_fits, make_rendered, make_synthetic  # noqa: E402, I001
import numpy as np  # noqa: E402
from benchmarks import scaling, stability  # noqa: E402
from benchmarks.point import NDFCache, run_point  # noqa: E402
from pilefit import bench  # noqa: E402
from pilefit.atomic import write_text  # noqa: E402
from pilefit.btf import CLEAN_EFFECTS, read_btf  # noqa: E402
from pilefit.fit import DEFAULTS, PRESETS, resolve_options  # noqa: E402


# ----------------------------------------------------------------------------------- datasets
def datasets(cfg, out, names):
    """``{name: (btf path, truth)}`` of the configured datasets (absent real data: skipped)."""
    size, seed, state = cfg["size"], cfg["seed"], cfg["state"]
    res = {}
    for name in names:
        d = out / "data" / f"{name}-{size}-seed{seed}"
        if name == "clean":
            res[name] = make_synthetic(d, size, seed, state, CLEAN_EFFECTS)
        elif name == "realistic":
            res[name] = make_synthetic(d, size, seed, state, None)
        elif name == "real":
            try:
                truth = load_real_fits(cfg["real_fit"], size, cfg["real_offset"])
            except FileNotFoundError as exc:
                print(f"skipping dataset 'real': {exc}")
                continue
            res[name] = (make_rendered(d, truth, CLEAN_EFFECTS, seed), truth)
        else:
            raise ValueError(f"{cfg.get('_path', 'config')}: unknown dataset {name!r}")
    return res


# ----------------------------------------------------------------------------------- points
def point_options(point, cfg):
    """Resolved options and the solver name of a point ``{preset, overrides}``."""
    ov = dict(point.get("overrides", {}))
    solver = ov.get("solver", "lm")
    if solver == "scipy":
        ov.pop("solver")
    ov.setdefault("seed", cfg["seed"])
    ov["threads"] = 1
    return resolve_options(point.get("preset", "balanced"), ov), solver


def sweep_points(cfg):
    """The points of the sweep: the baseline, one axis varied at a time, and the combos.

    Returns a list of ``{"label", "axis", "preset", "overrides"}`` (duplicates removed).
    """
    base = cfg.get("baseline", {"preset": "balanced"})
    pts = [{"label": "baseline", "axis": "baseline", "preset": base.get("preset", "balanced"),
            "overrides": dict(base.get("overrides", {}))}]
    for axis, values in cfg["axes"].items():
        for v in values:
            ov = dict(base.get("overrides", {}))
            if axis == "ndf":
                ov["ndf_resolution"], ov["ndf_samples"] = v
                label = f"ndf={v[0]}x{v[1]}"
            else:
                ov[axis] = v
                label = f"{axis}={v}"
            pts.append({"label": label, "axis": axis, "preset": base.get("preset", "balanced"),
                        "overrides": ov})
    for c in cfg.get("combos", []):
        pts.append({"label": c["label"], "axis": "combo", "preset": c.get("preset", "balanced"),
                    "overrides": dict(c.get("overrides", {}))})
    seen, out = set(), []
    for p in pts:
        ov = dict(p["overrides"])
        solver = ov.pop("solver", "lm")
        opts = json.dumps([solver, sorted(resolve_options(p["preset"], ov).items())], default=str)
        if opts not in seen:
            seen.add(opts)
            out.append(p)
    return out


def run_sweep(cfg, out, data):
    """Run every point on every dataset; write ``sweep.csv``; return the rows."""
    rows = []
    cache = NDFCache()
    memory = {}
    size = cfg["size"]
    sub_rows = max(1, cfg["per_texel_solver_texels"] // size)
    pts = sweep_points(cfg)
    for name, (path, truth) in data.items():
        btf = read_btf(path)
        # warm-up: load every compiled kernel and the file once (not timed)
        for solver in ("lm", "nlopt:LD_LBFGS"):
            o, _ = point_options({"overrides": {"solver": solver, "n_pairs": 256, "ndf_resolution": 8,
                                                "ndf_samples": 1}}, cfg)
            run_point(btf, truth, o, solver, NDFCache(), "warm", 2, 1)
        for pt in pts:
            opts, solver = point_options(pt, cfg)
            # per-texel solvers (nlopt, scipy) are slow: they fit the first rows only, and the LM
            # is measured on the same texels beside them (errors of other texels do not compare)
            runs = [(pt["label"], solver, None)]
            if solver != "lm":
                runs = [(pt["label"], solver, sub_rows)]
                if not any(r["dataset"] == name and r["label"] == LM_SUBSET for r in rows):
                    runs.append((LM_SUBSET, "lm", sub_rows))
            for label, sv, nrows in runs:
                t0 = time.perf_counter()
                row, _ = run_point(btf, truth, opts, sv, cache, name, size, size, rows=nrows, memory=memory,
                                   repeat=cfg.get("repeat", 1) if sv == "lm" else 1)
                row = {"dataset": name, "label": label, "axis": pt["axis"], "solver": sv,
                       **{k: opts[k] for k in ("n_pairs", "ndf_resolution", "ndf_samples", "max_iterations",
                                               "ftol", "xtol", "gtol", "dtype", "mode")},
                       "subset": nrows is not None, **row}
                rows.append(row)
                print(f"[{name}] {label:<28} {row['ms_per_texel']:9.2f} ms/texel  "
                      f"psnr {row['psnr_median']:6.2f}/{row['psnr_p5']:6.2f} held-out {row['psnr_holdout_median']:6.2f} "
                      f"truth {row['truth_psnr_median']:6.2f}  "
                      f"normal {row['normal_deg_median']:.3f} deg  ({time.perf_counter() - t0:.1f} s)", flush=True)
    bench.write_csv(rows, out / "sweep.csv")
    return rows


LM_SUBSET = "solver=lm (subset)"

SWEEP_COLUMNS = ["label", "solver", "ms_per_texel", "peak_mib", "psnr_median", "psnr_p5", "psnr_holdout_median",
                 "truth_psnr_median",
                 "appearance_err_median", "sggx_rel_median", "normal_deg_median",
                 "tangent_deg_median", "sigma_rel_median", "ks_rel_median", "kd_rel_median", "converged_share",
                 "finite_share"]
SWEEP_HEADERS = ["point", "solver", "ms/texel/core", "peak MiB", "PSNR med", "PSNR p5", "held-out PSNR med",
                 "truth PSNR",
                 "appearance err", "S rel", "normal deg",
                 "tangent deg", "sigma rel", "ks rel", "kd rel", "converged", "finite"]


def analyse(cfg, rows, out):
    """Pareto fronts per dataset, the presets chosen on the configured dataset, the plot."""
    err = cfg["pareto"]["error"]
    groups, labels, marks, fronts = {}, {}, {}, {}
    choice = None
    for name in dict.fromkeys(r["dataset"] for r in rows):
        rs = [r for r in rows if r["dataset"] == name and not r["subset"]]
        c = np.array([r["ms_per_texel"] for r in rs])
        e = np.array([r[err] for r in rs])
        groups[name] = (c, e)
        labels[name] = [r["label"] for r in rs]
        fronts[name] = bench.pareto_front(c, e)
        for r, f in zip(rs, fronts[name]):
            r["pareto"] = bool(f)
        if name == cfg["pareto"]["dataset"]:
            idx = bench.choose_presets(c, e, cfg["pareto"]["fast_factor"], cfg["pareto"]["balanced_factor"],
                                       cfg["pareto"].get("accurate_factor", 1.0))
            marks[name] = idx
            choice = {k: rs[i] for k, i in idx.items()}
    bench.pareto_plot(groups, out / "pareto.png", ylabel=f"{err} (lower is better)", labels=labels, marks=marks)
    bench.write_csv(rows, out / "sweep.csv")
    return choice


def preset_overrides(row, defaults):
    """The PRESETS entry (differences from DEFAULTS) reproducing a sweep row."""
    ov = {}
    for k in ("n_pairs", "ndf_resolution", "ndf_samples", "max_iterations", "ftol", "xtol", "dtype", "mode"):
        if row[k] != defaults[k]:
            ov[k] = row[k]
    if row["solver"] != defaults["solver"]:
        ov["solver"] = row["solver"]
    return ov


def check_presets(cfg, out, test_seed):
    """Fit clean and realistic synthetic data of an unseen seed with each preset; rows with pass/fail."""
    size = cfg["check_size"]
    rows = []
    for kind, effects in (("clean", CLEAN_EFFECTS), ("realistic", None)):
        path, truth = make_synthetic(out / "data" / f"check-{kind}-{size}-seed{test_seed}", size, test_seed,
                                     cfg["state"], effects)
        btf = read_btf(path)
        cache = NDFCache()
        for name in PRESETS:
            claims = bench.PRESET_CLAIMS.get(name, {}).get(kind)
            if claims is None:
                continue
            opts = resolve_options(name, {"threads": 1, "seed": test_seed})
            row, _ = run_point(btf, truth, opts, opts["solver"], cache, kind, size, size)
            failed = bench.check_claims(row, claims)
            rows.append({"preset": name, "dataset": kind, **row,
                         "claims": "pass" if not failed else "FAIL: " + "; ".join(failed)})
            print(f"[check seed {test_seed}] {name} on {kind}: {rows[-1]['claims']}", flush=True)
    return rows


# ----------------------------------------------------------------------------------- report
def write_docs(cfg, out, doc_path, command, sweep_rows, choice, check_rows, stab_rows, scale_rows):
    L = ["# Speed and accuracy", "",
         f"Produced by `{command}` ({time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}; "
         f"machine: {os.cpu_count()} cores shared with other jobs).", "",
         "Every point fits the same texels through the three stages of `pilefit.fit.fit_btf` (NDF "
         "eq. 7-8, initial guess eq. 9-12, least squares eq. 13-15) with one numba / BLAS thread: "
         "*ms/texel/core* is the process's CPU time per texel (untraced run; with one thread this is the "
         "wall time on an idle core; the machine's load from other jobs makes the wall time, kept as "
         "`wall_ms_per_texel` in `sweep.csv`, up to ~3x longer). *Peak MiB* is the tracemalloc peak "
         "(NumPy allocations; numba's scratch is not traced) of a second run with the same memory-relevant "
         "settings. *PSNR med / p5*: the angular PSNR per texel over the pairs it was fitted to (median and "
         "5th percentile, dB). *appearance err*: median over texels of RMSE(fitted model - true model) / "
         "max(true model) over all 151 x 151 pairs, both rendered with eq. 5 (`pilefit.bench.appearance_error`); "
         "*truth PSNR* = -20 log10 of it: the accuracy a user sees, independent of the pairs used. *S rel*: "
         "median relative error of the trace-normalised SGGX matrix (`pilefit.bench.sggx_error`, blind to "
         "the model's symmetries). Other errors against the ground truth are medians over texels of "
         "`pilefit.diagnostics.parameter_errors` (normal and tangent angles in degrees, relative errors "
         "of sigma, ks, kd). Every point fits all "
         f"{cfg['size']}x{cfg['size']} texels of its dataset except the per-texel solvers (nlopt, scipy).", ""]
    if sweep_rows:
        err = cfg["pareto"]["error"]
        # the plot travels with the report (benchmarks/out is not committed)
        plot_name = Path(doc_path).stem + "-pareto.png"
        tmp = Path(doc_path).with_name(f".{plot_name}.tmp")
        shutil.copyfile(out / "pareto.png", tmp)
        os.replace(tmp, Path(doc_path).with_name(plot_name))
        sub_n = max(1, cfg["per_texel_solver_texels"] // cfg["size"]) * cfg["size"]
        L += ["Datasets: **clean** -- synthetic fabric, eq. 5 + 1 % noise; **realistic** -- the same fabric "
              "with noise, shadowing, interreflection, parallax and 64-component DFMF compression "
              "(`DEFAULT_EFFECTS`); **real** -- a crop of the real Alcantara fits "
              f"(`{cfg['real_fit']}`), rendered with eq. 5 + 1 % noise.", "",
              f"![Pareto plot: time against {err}]({plot_name})", ""]
        for name in dict.fromkeys(r["dataset"] for r in sweep_rows):
            rs = [dict(r, label=("**" + r["label"] + "**") if r.get("pareto") else
                       (r["label"] + (" *subset*" if r["subset"] else "")))
                  for r in sweep_rows if r["dataset"] == name]
            L += [f"## Sweep: {name}", "", f"Bold: on the Pareto front of time against {err} (computed over "
                  f"the points fitted on all {cfg['size'] ** 2} texels; rows marked *subset* fit only "
                  f"the first {sub_n} texels: the per-texel solvers (nlopt, scipy) and the batched LM on "
                  f"the same texels for comparison).", "",
                  bench.markdown_table(rs, SWEEP_COLUMNS, SWEEP_HEADERS)]
        if choice:
            L += ["## Presets", "",
                  f"Chosen on the **{cfg['pareto']['dataset']}** data from the front of time against {err}: "
                  f"with e* the smallest error measured, `accurate` is the cheapest point within "
                  f"{cfg['pareto'].get('accurate_factor', 1.0)} e*, "
                  f"`balanced` the cheapest within {cfg['pareto']['balanced_factor']} e*, `fast` the cheapest "
                  f"within {cfg['pareto']['fast_factor']} e*.", "",
                  "| preset | point | measured ms/texel/core | PSNR med / p5 | truth PSNR | normal deg | PRESETS entry |",
                  "|---|---|---|---|---|---|---|"]
            for k, r in choice.items():
                L.append(f"| {k} | {r['label']} | {r['ms_per_texel']:.3g} | {r['psnr_median']:.1f} / "
                         f"{r['psnr_p5']:.1f} | {r['truth_psnr_median']:.1f} | {r['normal_deg_median']:.3g} | "
                         f"`{json.dumps(preset_overrides(r, DEFAULTS))}` |")
            L += ["", f"`pilefit.fit.PRESETS` now: `{json.dumps(PRESETS)}`. Rows labelled `preset NAME` in the "
                  "sweep tables measured the presets as they were when the sweep ran:", ""]
            for r in sweep_rows:
                if r["dataset"] == cfg["pareto"]["dataset"] and r["label"].startswith("preset "):
                    L.append(f"- `{r['label']}`: `{json.dumps(preset_overrides(r, DEFAULTS))}`")
            L.append("")
    if check_rows:
        L += ["## Presets on unseen data", "",
              f"Clean and realistic synthetic data of seed {cfg['test_seed']} ({cfg['check_size']}x{cfg['check_size']} texels; "
              "the sweep used seed "
              f"{cfg['seed']}), each preset of `pilefit.fit.PRESETS`, checked against its documented claims "
              "`pilefit.bench.PRESET_CLAIMS` (also `tests/test_bench.py::test_presets_meet_claims`).", "",
              bench.markdown_table(check_rows, ["preset", "dataset", "ms_per_texel", "psnr_median", "psnr_p5",
                                                "truth_psnr_median", "normal_deg_median",
                                                "tangent_deg_median", "sigma_rel_median", "finite_share", "claims"],
                                   ["preset", "data", "ms/texel/core", "PSNR med", "PSNR p5", "truth PSNR",
                                    "normal deg", "tangent deg",
                                    "sigma rel", "finite", "claims"]),
              "Claims (`PRESET_CLAIMS`):", ""]
        for k, v in bench.PRESET_CLAIMS.items():
            for kind, cl in v.items():
                L.append(f"- `{k}` on {kind}: " + ", ".join(f"{a} {b}" for a, b in cl.items()))
        L.append("")
    if stab_rows:
        L += stability.doc_section(stab_rows)
    if scale_rows:
        L += scaling.doc_section(scale_rows)
    write_text(doc_path, "\n".join(L) + "\n")


def read_rows(path):
    """Rows of a CSV written by :func:`pilefit.bench.write_csv`, numbers and booleans parsed back."""
    def parse(v):
        if v in ("True", "False"):
            return v == "True"
        try:
            return int(v)
        except ValueError:
            pass
        try:
            return float(v)
        except ValueError:
            return v

    with open(path, newline="") as fh:
        return [{k: parse(v) for k, v in r.items()} for r in csv.DictReader(fh)]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--config", default=str(ROOT / "benchmarks" / "sweep.yaml"))
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "out"))
    ap.add_argument("--docs", default=None, help="markdown report (default: docs/speed-accuracy.md, "
                                                 "or OUT/speed-accuracy.md with --quick)")
    ap.add_argument("--quick", action="store_true", help="small version (~1-2 min)")
    ap.add_argument("--only", action="append", choices=["data", "sweep", "check", "stability", "scaling"],
                    help="run only these parts (repeatable); 'data' only renders the datasets; the report "
                         "keeps the other parts' last results from OUT")
    a = ap.parse_args(argv)
    cfg = load_config(a.config, a.quick)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    parts = a.only or ["sweep", "check", "stability", "scaling"]
    doc = Path(a.docs) if a.docs else (out / "speed-accuracy.md" if a.quick else ROOT / "docs" / "speed-accuracy.md")
    command = ".venv/bin/python benchmarks/sweep.py --config benchmarks/sweep.yaml --out benchmarks/out/" + (
        " --quick" if a.quick else "")
    t0 = time.perf_counter()
    summary = {"config": {k: v for k, v in cfg.items() if not k.startswith("_")}}
    if parts == ["data"]:
        datasets(cfg, out, cfg["datasets"])
        for kind, eff in (("clean", CLEAN_EFFECTS), ("realistic", None)):
            make_synthetic(out / "data" / f"check-{kind}-{cfg['check_size']}-seed{cfg['test_seed']}",
                           cfg["check_size"], cfg["test_seed"], cfg["state"], eff)
        print(f"datasets under {out / 'data'}")
        return 0
    sweep_rows, choice, check_rows, stab_rows, scale_rows = [], None, [], [], []
    if "sweep" in parts:
        data = datasets(cfg, out, cfg["datasets"])
        sweep_rows = run_sweep(cfg, out, data)
        choice = analyse(cfg, sweep_rows, out)
        summary["choice"] = {k: {"label": r["label"], "options": preset_overrides(r, resolve_options("balanced")),
                                 "ms_per_texel": r["ms_per_texel"]} for k, r in (choice or {}).items()}
    elif (out / "sweep.csv").exists():  # the report keeps the parts not rerun (--only)
        sweep_rows = read_rows(out / "sweep.csv")
        choice = analyse(cfg, sweep_rows, out)
    if "check" in parts:
        check_rows = check_presets(cfg, out, cfg["test_seed"])
        bench.write_csv(check_rows, out / "presets_check.csv")
    elif (out / "presets_check.csv").exists():
        check_rows = read_rows(out / "presets_check.csv")
    if "stability" in parts:
        stab_rows = stability.run(cfg, out)
        bench.write_csv(stab_rows, out / "stability.csv")
    elif (out / "stability.csv").exists():
        stab_rows = read_rows(out / "stability.csv")
    if "scaling" in parts:
        scale_rows = scaling.run(cfg, out)
        bench.write_csv(scale_rows, out / "scaling.csv")
    elif (out / "scaling.csv").exists():
        scale_rows = read_rows(out / "scaling.csv")
    summary["seconds"] = time.perf_counter() - t0
    write_text(out / "summary.json", json.dumps(summary, indent=2, default=str))
    write_docs(cfg, out, doc, command, sweep_rows, choice, check_rows, stab_rows, scale_rows)
    print(f"wrote {doc} and {out} in {summary['seconds']:.0f} s")
    if any(r["claims"] != "pass" for r in check_rows):
        print("some preset misses its documented claims (see presets_check.csv)")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
