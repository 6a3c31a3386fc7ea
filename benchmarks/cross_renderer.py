"""One scene, every renderer: the synthetic anisotropic textures and a real-fit crop rendered by
pilefit, Mitsuba 3, pilefit's evaluation of the exported glTF, three.js, Blender Cycles (and the
Khronos Sample Viewer with ``--sample-viewer``); metrics table and figures (``docs/gltf.md``).

    .venv/bin/python benchmarks/cross_renderer.py --out docs/gltf
"""

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def table(rows):
    out = ["| case | renderer | against | log corr | mean ratio | angle | vs reference | vs known | elongation | rel. RMSE |",
           "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        f = lambda k, fmt: (fmt % r[k]) if k in r else ""  # noqa: E731
        out.append(f"| {r['case']} | {r['renderer']} | {r['reference']} | {r['log_corr']:.4f} | {r['mean_ratio']:.3f} | "
                   f"{r['angle_deg']:.1f} | {f('angle_vs_reference_deg', '%.1f')} | {f('angle_vs_known_deg', '%.1f')} | "
                   f"{r['elongation']:.2f} | {f('rel_rmse', '%.1e')} |")
    return "\n".join(out)


def main(argv=None):
    from pilefit.crossrender import run
    from pilefit.crossrender.figure import comparison_figure

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--size", type=int, default=64, help="image side of the synthetic cases, pixels")
    ap.add_argument("--crop", type=int, default=48, help="side of the real-fit crop, texels (= pixels)")
    ap.add_argument("--fit", default="/work/shared/data/alcantara-fits/top_left.npz", help="real fit (.npz)")
    ap.add_argument("--samples", type=int, default=16, help="Cycles samples per pixel")
    ap.add_argument("--sample-viewer", action="store_true", help="also run the Khronos Sample Viewer")
    ap.add_argument("--out", default=None, help="folder for the figures and metrics.json")
    a = ap.parse_args(argv)
    t0 = time.time()
    with tempfile.TemporaryDirectory() as work:
        fit = a.fit if Path(a.fit).is_file() else None
        cases = run.prepare(work, a.size, fit, crop=a.crop)
        t1 = time.time()
        res = run.render_all(cases, work, ROOT / "tests" / "js", ROOT, samples=a.samples, sample_viewer=a.sample_viewer)
        rows = run.measure(cases)
        print(table(rows))
        print(json.dumps({"export_s": round(t1 - t0, 1), "timings_s": {k: round(v, 1) for k, v in res["timings"].items()},
                          "skipped": res["skipped"], "info": res["info"]}, indent=1))
        if a.out:
            out = Path(a.out)
            out.mkdir(parents=True, exist_ok=True)
            run.save_rows(rows, out / "cross_renderer.json")
            syn = [c for c in cases if c["angle"] is not None]
            comparison_figure(syn, out / "cross_synthetic.png",
                              "synthetic uniform anisotropic texture, highlight at 0 / 30 / 90 deg (point light, orthographic)")
            real = [c for c in cases if c["angle"] is None]
            if real:
                comparison_figure(real, out / "cross_real.png", "real Alcantara fit (top_left), crop")
    return 0


if __name__ == "__main__":
    sys.exit(main())
