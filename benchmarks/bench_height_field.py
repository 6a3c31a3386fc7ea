"""Benchmark: pile with a height field, compressed before registration, against the issue's targets.

Run: ``.venv/bin/python benchmarks/bench_height_field.py [--size 64] [--amplitude 2] [--seed 0]
[--state center_right] [--preset balanced] [--work DIR]``

One synthetic state written as a capture is: the default effects (noise, shadowing,
interreflection) plus the physical ``height_field`` (heights ``amplitude / 4 .. amplitude``
texels above the 0.5 texel plane, each view showing the first surface point along its ray),
compressed to DFMF K = 64 *before* any registration (``pilefit synth --height-field``). Then,
through the library calls the pipeline makes, one after the other in this process:

- the height map (:func:`pilefit.parallax.write_height_map`, the ``register`` stage), its
  median / p90 absolute error against the true height and the share of texels at a bound;
- fits (:func:`pilefit.fit.fit_btf`, the preset, one tile per 32 x 32): the file as it is;
  through the estimated map (hidden views dropped, the default); the same with hidden views
  kept; everything on (``terms: all``, ``pair_weights: view_noise``) through the map; and
  everything on through the TRUE height map (what a perfect estimate would give).

Per fit: medians over the texels of the normal / tangent errors (degrees), sigma / ks relative
errors (:func:`pilefit.diagnostics.parameter_errors`), the held-out PSNR median and the share
of texels >= 20 dB, and the time beside the plain fit's (the ratio). The last lines print the
targets of the height-field work (normal <= 2 deg, tangent <= 3 deg, sigma <= 6 %, ks <= 12 %,
held-out PSNR >= 30 dB with >= 99 % of texels >= 20 dB, height error <= 0.15 texel, cost <=
2x) beside the best row, met or not.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from pilefit.btf import read_btf
from pilefit.btf.synth import FABRICS, fits_to_params, synthesize_dataset, write_rendered_btf
from pilefit.btf.effects import resolve_height_field
from pilefit.btf.synth_height import height_map
from pilefit.btf.synth_render import DEFAULT_EFFECTS
from pilefit.diagnostics import parameter_errors
from pilefit.fit import fit_btf
from pilefit.fit.options import resolve_options
from pilefit.parallax import RegisteredBTF, read_height_map, write_height_map
from pilefit.textures import read_texture, write_texture

TARGETS = {"normal": 2.0, "tangent": 3.0, "sigma": 0.06, "ks": 0.12, "held-out": 30.0, "held-out >= 20 dB": 0.99,
           "height": 0.15, "cost": 2.0}


def _truth(path):
    t = read_texture(path)
    return t[0] if isinstance(t, tuple) else t


def _row(name, btf, truth, opts, base_time=None):
    t0 = time.perf_counter()
    p, _ = fit_btf(btf, opts, tile=32)
    dt = time.perf_counter() - t0
    e = parameter_errors(p, truth)
    held = np.asarray(p.get("psnr_holdout", p["psnr"]), dtype=np.float64)
    row = {"normal": float(np.median(e["normal_deg"])), "tangent": float(np.median(e["tangent_deg"])),
           "sigma": float(np.median(e["sigma_rel"])), "ks": float(np.median(e["ks_rel"])),
           "held-out": float(np.median(held)), "held-out >= 20 dB": float(np.mean(held >= 20)), "seconds": dt}
    ratio = "" if base_time is None else f" ({dt / base_time:.2f}x)"
    print(f"{name:44s} normal {row['normal']:5.2f} deg  tangent {row['tangent']:5.2f} deg  sigma "
          f"{100 * row['sigma']:5.1f} %  ks {100 * row['ks']:5.1f} %  held-out {row['held-out']:5.1f} dB "
          f"(>= 20 dB: {100 * row['held-out >= 20 dB']:5.1f} %)  {dt:6.1f} s{ratio}", flush=True)
    return row


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--size", type=int, default=64)
    ap.add_argument("--amplitude", type=float, default=2.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--state", default="center_right")
    ap.add_argument("--preset", default="balanced")
    ap.add_argument("--work", type=Path, default=None, help="keep the synthetic data here (reused when present)")
    ap.add_argument("--real", type=Path, default=None, metavar="FITS.npz",
                    help="the truth: a --size crop (from the top left) of this real fit file, e.g. "
                         "the Alcantara top_left.npz, instead of the built-in fabric")
    ap.add_argument("--contrast-window", type=float, default=2.0, help="the estimate's contrast_window")
    ap.add_argument("--fabric", choices=FABRICS, default="blobs",
                    help="the built-in fabric (make run's dataset is suede)")
    a = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        work = a.work or Path(tmp)
        data = work / f"hf{a.size}-a{a.amplitude:g}-s{a.seed}{'-' + a.real.stem if a.real else '-' + a.fabric}"
        btf_path, truth_path = data / f"{a.state}.btf", data / "truth" / f"{a.state}.exr"
        if a.real and not btf_path.exists():  # a real fit's crop under the same height field and effects
            t0 = time.perf_counter()
            truth_path.parent.mkdir(parents=True, exist_ok=True)
            eff = dict(DEFAULT_EFFECTS, height_field={"amplitude": a.amplitude, "seed": a.seed})
            params = fits_to_params(a.real, crop=(0, 0, a.size, a.size))
            res = write_rendered_btf(btf_path, params, effects=eff, seed=a.seed, n_components=eff["compression"])
            hf = resolve_height_field(eff["height_field"])
            true = height_map(a.size, a.size, hf["amplitude"], hf["seed"], hf["tilt"], offset=eff["parallax"])
            write_texture(truth_path, dict(params, psnr=res["psnr"], height=true.astype(np.float32)))
            print(f"rendered the {a.size} x {a.size} crop of {a.real} in {time.perf_counter() - t0:.1f} s", flush=True)
        if not btf_path.exists():
            t0 = time.perf_counter()
            synthesize_dataset(data, width=a.size, height=a.size, states=[a.state], seed=a.seed, fabric=a.fabric,
                               effects=dict(DEFAULT_EFFECTS, height_field={"amplitude": a.amplitude, "seed": a.seed}))
            print(f"synthesised {a.size} x {a.size} texels in {time.perf_counter() - t0:.1f} s", flush=True)
        truth = _truth(truth_path)
        true_h = np.asarray(truth["height"], dtype=np.float64)
        src = read_btf(btf_path)
        t0 = time.perf_counter()
        est = write_height_map(src, work / "height.exr", contrast_window=a.contrast_window)
        t_reg = time.perf_counter() - t0
        h, e, _ = read_height_map(work / "height.exr", src)
        err = np.abs(h - true_h)
        at_bound = float(np.mean((h <= -1.0 + 1e-6) | (h >= 5.0 - 1e-6)))
        print(f"height map: model {est['model']}, {t_reg:.1f} s; |error| median {np.median(err):.3f} texel, "
              f"p90 {np.percentile(err, 90):.3f}; true height {true_h.min():.2f}..{true_h.max():.2f}, spread (std) "
              f"{true_h.std():.3f}, best constant's median error {np.median(np.abs(true_h - np.median(true_h))):.3f}; "
              f"texels at a search bound {100 * at_bound:.1f} %", flush=True)
        plain = resolve_options(a.preset)
        everything = resolve_options(a.preset, {"terms": "all", "pair_weights": "view_noise"})
        base = _row("as is", src, truth, plain)
        rows = [base]
        rows.append(_row("through the estimated map", RegisteredBTF(src, h, e), truth, plain, base["seconds"]))
        rows.append(_row("through the estimated map, hidden views kept", RegisteredBTF(src, h, e, hidden="keep"),
                         truth, plain, base["seconds"]))
        best = _row("everything on, through the estimated map", RegisteredBTF(src, h, e), truth, everything,
                    base["seconds"])
        rows.append(best)
        rows.append(_row("everything on, through the TRUE height", RegisteredBTF(src, true_h), truth, everything,
                         base["seconds"]))
        best = dict(best, height=float(np.median(err)), cost=(best["seconds"] + t_reg) / base["seconds"])
        print("\ntargets (everything on, through the estimated map; cost: fit + height map over the plain fit):")
        for k, target in TARGETS.items():
            v = best[k]
            ok = v >= target if k.startswith("held-out") else v <= target
            shown = f"{100 * v:.1f} %" if k in ("sigma", "ks", "held-out >= 20 dB") else f"{v:.3g}"
            print(f"  {k:18s} {shown:>10s}  target {'>=' if k.startswith('held-out') else '<='} "
                  f"{100 * target if k in ('sigma', 'ks', 'held-out >= 20 dB') else target:g}"
                  f"{' %' if k in ('sigma', 'ks', 'held-out >= 20 dB') else ''}: {'met' if ok else 'NOT met'}")


if __name__ == "__main__":
    main()
