"""One scene, every renderer: the synthetic anisotropic textures and a real-fit crop rendered by
pilefit, Mitsuba 3, pilefit's evaluation of the exported glTF, three.js, Blender Cycles (and the
the Khronos Sample Viewer); metrics table and figures (``docs/gltf.md``).

    .venv/bin/python benchmarks/cross_renderer.py --out docs/gltf
"""

import argparse
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def table(rows):
    """The rows of :func:`pilefit.crossrender.run.measure` as a Markdown table."""
    out = ["| case | renderer | against | log corr | mean ratio | angle | vs reference | vs known | elongation | rel. RMSE |",
           "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        def f(k, fmt):
            return (fmt % r[k]) if k in r else ""
        out.append(f"| {r['case']} | {r['renderer']} | {r['reference']} | {r['log_corr']:.4f} | {r['mean_ratio']:.3f} | "
                   f"{r['angle_deg']:.1f} | {f('angle_vs_reference_deg', '%.1f')} | {f('angle_vs_known_deg', '%.1f')} | "
                   f"{r['elongation']:.2f} | {f('rel_rmse', '%.1e')} |")
    return "\n".join(out)


def main(argv=None):
    from pilefit.crossrender import run

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--size", type=int, default=64, help="image side of the synthetic cases, pixels")
    ap.add_argument("--crop", type=int, default=48, help="side of the real-fit crop, texels (= pixels)")
    ap.add_argument("--fit", default=str(ROOT.parent / "shared" / "data" / "alcantara-fits" / "top_left.npz"),
                    help="real fit (.npz) or pilefit texture (.exr); skipped when absent")
    ap.add_argument("--samples", type=int, default=16, help="Cycles samples per pixel")
    ap.add_argument("--no-sample-viewer", dest="sample_viewer", action="store_false",
                    help="leave out the Khronos Sample Viewer (about a minute in software WebGL2)")
    ap.add_argument("--out", default=None, help="folder for the figures and cross_renderer.json")
    a = ap.parse_args(argv)
    t0 = time.time()
    with tempfile.TemporaryDirectory() as work:
        fit = a.fit if Path(a.fit).is_file() else None
        cases, rows, res = run.compare(work, a.size, fit, crop=a.crop, samples=a.samples,
                                       sample_viewer=a.sample_viewer, log=print)
        print(table(rows))
        print("timings (s):", {k: round(v, 1) for k, v in res["timings"].items()}, f"total {time.time() - t0:.1f}")
        if a.out:
            title = f"real fit ({Path(fit).stem}), {a.crop} x {a.crop} crop" if fit else ""
            for p in run.save(a.out, cases, rows, res, real_title=title):
                print("wrote", p)
    return 0


if __name__ == "__main__":
    sys.exit(main())
