"""Run the real pipeline at a given size and say what every stage costs (issue 11).

Runs Snakemake with the local profile (``workflow/profiles/default``) on a synthetic dataset of
``--size`` texels a side and ``--states`` brushing states, in its own working directory (a
``--configfile`` written there, used alone with ``--replace-workflow-config``; nothing is
written to the checkout's ``results/``), then prints, per stage (the rule's ``benchmark:``
folder):

* jobs, wall seconds (sum over jobs and the longest job), CPU seconds, peak RSS per job (the
  largest and the median ``max_rss`` of the ``benchmark:`` files), MB written (``io_out``).
  Snakemake samples these every 0.5 s for 15 s, then every 30 s, so for longer jobs they miss
  the end: the per-tile jobs also log their own peak (``ru_maxrss``, printed beside it) and CPU
  time (used instead of the sampled one);
* bytes on disk at the end: inputs (``btf/``, the synthetic truth apart), per-tile
  intermediates (``tiles/``, temporary), the per-state parameter sets (``fit/``, ``post/``),
  outputs (``svbrdf/``, ``diagnostics/``) and logs;
* a projection for ``--project-states`` x ``--project-size``^2 texels (default 8 x 512 x 512) on
  N SLURM nodes of ``--node-cores`` cores, from the measured per-texel costs (see
  :func:`project`).

Example (about 8 minutes on an idle 2-core machine)::

    .venv/bin/python benchmarks/scale.py --size 150 --states 2 --out /tmp/scale-150x2

The tables are markdown (``--markdown FILE`` writes them to a file too); ``--json FILE``
writes the raw measurements.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
STATES = ["center_left", "bottom_left", "bottom_center", "bottom_right", "center_right", "top_right",
          "top_center", "top_left"]
DATASET = "scale"

#: the ``benchmark:`` folders of the rules, by stage (the first path component under benchmarks/)
STAGE_OF = {"synthesize": "data", "import": "data", "fit": "fit (per tile)", "ndf": "NDF maps",
            "merge": "merge", "postprocess.tsv": "postprocess", "export": "export", "preview": "preview",
            "diagnostics": "diagnostics", "region": "region"}


def write_config(work, args):
    if args.btf_dir:  # measured-like: import existing files (no synthesis)
        files = {s: args.btf_dir.resolve() / f"{s}.btf" for s in STATES[: args.states]}
        missing = [str(f) for f in files.values() if not f.is_file()]
        if missing:
            raise SystemExit(f"scale.py: error: --btf-dir: no such file {missing[0]}")
        dataset = {"btf": {s: {"path": str(f)} for s, f in files.items()}}
    else:
        dataset = {"synthetic": {"width": args.size, "height": args.size, "seed": args.seed}}
    conf = {
        "datasets": {DATASET: dataset},
        "states": STATES[: args.states],
        "tile_size": args.tile,
        "preset": args.preset,
        "outputs": args.outputs,
        "threads": {"tile": args.threads, "other": 1},
    }
    if args.fit:
        conf["fit"] = dict(kv.split("=", 1) for kv in args.fit)
        conf["fit"] = {k: yaml.safe_load(v) for k, v in conf["fit"].items()}
    path = work / "config.yaml"
    path.write_text(yaml.safe_dump(conf, sort_keys=False))
    return path


def run_pipeline(work, cfg, cores):
    """Snakemake with the local profile; returns (wall seconds, CPU seconds of all children)."""
    cmd = [str(Path(sys.executable).parent / "snakemake"), "--snakefile", str(ROOT / "Snakefile"),
           "--directory", str(work), "--configfile", str(cfg), "--replace-workflow-config",
           "--workflow-profile", str(ROOT / "workflow" / "profiles" / "default"), "--cores", str(cores)]
    t0 = time.perf_counter()
    r0 = os.times()
    with open(work / "snakemake.log", "w") as log:
        proc = subprocess.run(cmd, stdout=log, stderr=subprocess.STDOUT, cwd=work)
    wall = time.perf_counter() - t0
    r1 = os.times()
    if proc.returncode != 0:
        tail = (work / "snakemake.log").read_text(errors="replace")[-3000:]
        raise SystemExit(f"scale.py: error: the pipeline failed (rc {proc.returncode}):\n{tail}")
    return wall, (r1.children_user - r0.children_user) + (r1.children_system - r0.children_system)


def _num(v):
    try:
        return float(v)
    except (TypeError, ValueError):
        return float("nan")


def read_benchmarks(res):
    """One row per job: stage, job name, s, cpu_time, max_rss (MB), io_out (MB), texels."""
    rows = []
    bdir = res / "benchmarks"
    for f in sorted(bdir.rglob("*.tsv")):
        rel = f.relative_to(bdir)
        stage = STAGE_OF.get(rel.parts[0], rel.parts[0])
        with open(f) as fh:
            rec = next(csv.DictReader(fh, delimiter="\t"))
        m = re.search(r"x(\d+)y(\d+)w(\d+)h(\d+)", f.name)
        rows.append({"stage": stage, "job": str(rel.with_suffix("")), "s": _num(rec["s"]),
                     "cpu": _num(rec.get("cpu_time")), "rss": _num(rec.get("max_rss")),
                     "io_out": _num(rec.get("io_out")),
                     "texels": int(m.group(3)) * int(m.group(4)) if m else None})
    return rows


def read_tile_peaks(res):
    """The per-tile jobs' own ``ru_maxrss`` (MiB) and CPU seconds from their logs, by job name."""
    out = {}
    for f in (res / "logs" / "fit").rglob("*.log"):
        text = f.read_text(errors="replace")
        m = re.search(r"peak RSS ([\d.]+) MiB", text)
        c = re.search(r"CPU ([\d.]+) s", text)
        if m:
            out[str(Path("fit") / f.relative_to(res / "logs" / "fit").with_suffix(""))] = (
                float(m.group(1)), float(c.group(1)) if c else None)
    return out


def disk_usage(res):
    """Bytes on disk by kind (files; symlinks only for the imported BTFs)."""
    kinds = {"inputs (btf/)": ["btf"], "synthetic truth (btf/truth/)": [], "per-tile intermediates (tiles/)": ["tiles"],
             "state parameters (fit/, post/)": ["fit", "post"], "outputs (svbrdf/, diagnostics/, region/)":
             ["svbrdf", "diagnostics", "region"], "logs and benchmarks": ["logs", "benchmarks"]}
    out = {k: 0 for k in kinds}
    for f in res.rglob("*"):
        rel = f.relative_to(res).parts
        if not f.is_file() or (f.is_symlink() and rel[0] != "btf"):  # imported BTFs: count the files linked
            continue
        size = f.stat().st_size
        if rel[:2] == ("btf", "truth"):
            out["synthetic truth (btf/truth/)"] += size
            continue
        for k, tops in kinds.items():
            if rel[0] in tops:
                out[k] += size
    return out


def stage_table(rows, peaks):
    stages = {}
    for r in rows:
        stages.setdefault(r["stage"], []).append(r)
    table = []
    for stage, rs in stages.items():
        rss = [r["rss"] for r in rs if not math.isnan(r["rss"])]
        own = [peaks[r["job"]][0] for r in rs if r["job"] in peaks]
        table.append({
            "stage": stage, "jobs": len(rs), "wall_sum": sum(r["s"] for r in rs), "wall_max": max(r["s"] for r in rs),
            "cpu": sum(r["cpu"] for r in rs if not math.isnan(r["cpu"])),
            "rss_max": max(rss) if rss else float("nan"), "rss_median": statistics.median(rss) if rss else float("nan"),
            "own_peak_max": max(own) if own else None,
            "io_out": sum(r["io_out"] for r in rs if not math.isnan(r["io_out"])),
        })
    return table


def tile_cost(rows):
    """CPU seconds of a per-tile job as ``a + b * texels``, fitted over the measured tile jobs.

    ``a`` is what every job pays whatever its size (interpreter, imports, the compiled kernels,
    opening the BTF), ``b`` the cost per texel. With one tile size only, ``a = 0``.
    """
    fit = [r for r in rows if r["stage"] == "fit (per tile)" and not math.isnan(r["cpu"])]
    xs = [r["texels"] for r in fit]
    ys = [r["cpu"] for r in fit]
    if len(set(xs)) < 2:
        return 0.0, sum(ys) / sum(xs)
    mx, my = statistics.fmean(xs), statistics.fmean(ys)
    b = sum((x - mx) * (y - my) for x, y in zip(xs, ys)) / sum((x - mx) ** 2 for x in xs)
    return max(my - b * mx, 0.0), b


def project(table, rows, args, nodes):
    """Wall-clock projection for ``args.project_states`` x ``args.project_size``^2 texels.

    Built from CPU seconds, not the measured wall times (this machine is shared, so its wall
    times include waiting for a core): on a cluster node each single-threaded job is assumed
    to have its core. The per-tile job costs ``a + b * texels`` CPU seconds (:func:`tile_cost`)
    and ``N * node_cores`` of them run at once (side by side in group jobs); every per-state
    job (synthesis, merge, export, preview, each figure) costs its measured CPU seconds times
    the ratio of texels per state, one per slot; the post-processing is one job over all
    states and scales with all texels. Stages follow each other (data -> tiles -> merge ->
    post -> exports and figures), each taking ``ceil(jobs / slots)`` waves of its longest
    (scaled) job; ``--wave-overhead`` seconds of scheduling latency are added per wave.
    Linear scaling of the per-state jobs over-estimates them (their fixed costs are scaled
    too). The real figure depends on the cluster's cores, file system and queue.
    """
    S, side = args.project_states, args.project_size
    f_state = side * side / (args.size * args.size)  # texels of a target state / a measured state
    slots = nodes * args.node_cores
    a, b = tile_cost(rows)
    n_tiles = S * math.ceil(side / args.tile) ** 2
    full_tile = min(args.tile, side) ** 2
    waves = math.ceil(n_tiles / slots)
    t = {"fit (per tile)": waves * (a + b * full_tile + args.wave_overhead)}
    by = {r["stage"]: r for r in table}
    for stage in ("data", "merge", "export", "preview", "diagnostics"):
        if stage not in by:
            continue
        r = by[stage]
        jobs = r["jobs"] / args.states * S
        per_job = r["cpu"] / r["jobs"] * f_state
        t[stage] = math.ceil(jobs / slots) * (per_job + args.wave_overhead)
    if "postprocess" in by:
        t["postprocess"] = by["postprocess"]["cpu"] * f_state * S / args.states + args.wave_overhead
    critical = (t.get("data", 0) + t["fit (per tile)"] + t.get("merge", 0) + t.get("postprocess", 0)
                + max(t.get("export", 0) + t.get("preview", 0), t.get("diagnostics", 0)))
    return t, critical, (a, b)


def fmt_table(header, rows):
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--size", type=int, default=64, help="texels per side of every state (default 64)")
    p.add_argument("--states", type=int, default=1, choices=range(1, 9), metavar="1..8",
                   help="brushing states (default 1)")
    p.add_argument("--tile", type=int, default=32, help="tile_size (default 32, the pipeline's default)")
    p.add_argument("--preset", default="balanced", choices=["fast", "balanced", "accurate"])
    p.add_argument("--fit", nargs="*", default=[], metavar="KEY=VALUE", help="fit: overrides")
    p.add_argument("--threads", type=int, default=1, help="numba threads per tile job (threads.tile)")
    p.add_argument("--cores", type=int, default=2, help="--cores of the Snakemake run (default 2)")
    p.add_argument("--outputs", nargs="+", default=["textures", "previews", "diagnostics"],
                   choices=["textures", "previews", "diagnostics", "renders"])
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--btf-dir", type=Path, default=None,
                   help="import <state>.btf files from here instead of synthesising them (e.g. the btf/ folder "
                        "of an earlier run: the fit without the synthesis); --size must be their size")
    p.add_argument("--out", type=Path, default=None,
                   help="working directory (default: a new temporary one); results go to OUT/results/")
    p.add_argument("--reuse", action="store_true", help="only report on an existing run in --out")
    p.add_argument("--project-states", type=int, default=8)
    p.add_argument("--project-size", type=int, default=512)
    p.add_argument("--node-cores", type=int, default=32, help="cores per SLURM node of the projection")
    p.add_argument("--nodes", type=int, nargs="+", default=[1, 4, 16], help="node counts of the projection")
    p.add_argument("--wave-overhead", type=float, default=0.0,
                   help="seconds of scheduling latency added per wave of jobs in the projection (default 0)")
    p.add_argument("--markdown", type=Path, help="also write the tables to this file")
    p.add_argument("--json", type=Path, help="write the measurements as JSON")
    args = p.parse_args(argv)
    if args.size < 1 or args.tile < 1 or args.cores < 1:
        p.error("--size, --tile and --cores must be >= 1")

    work = args.out or Path(tempfile.mkdtemp(prefix="pilefit-scale-"))
    work.mkdir(parents=True, exist_ok=True)
    if work.resolve() == ROOT.resolve():
        p.error("--out must not be the checkout (results/ would be overwritten)")
    res = work / "results" / DATASET
    wall = cpu = None
    if not args.reuse:
        cfg = write_config(work, args)
        print(f"running the pipeline in {work}: {args.states} state(s) x {args.size} x {args.size} texels, "
              f"tile {args.tile}, preset {args.preset}, --cores {args.cores}", file=sys.stderr, flush=True)
        wall, cpu = run_pipeline(work, cfg, args.cores)
    rows = read_benchmarks(res)
    if not rows:
        raise SystemExit(f"scale.py: error: no benchmark files under {res / 'benchmarks'}")
    peaks = read_tile_peaks(res)
    for r in rows:  # the jobs' own CPU time where they logged it (the benchmark's is sampled)
        own_cpu = peaks.get(r["job"], (None, None))[1]
        if own_cpu is not None:
            r["cpu_sampled"], r["cpu"] = r["cpu"], own_cpu
    table = stage_table(rows, peaks)
    disk = disk_usage(res)

    out = []
    head = (f"{args.states} state(s) x {args.size} x {args.size} texels, tile_size {args.tile}, preset "
            f"{args.preset}, --cores {args.cores}" + (f": end to end {wall:.0f} s wall "
                                                      f"({wall / 60:.1f} min), {cpu:.0f} s CPU" if wall else ""))
    out.append(head)
    out.append("")
    out.append(fmt_table(
        ["stage", "jobs", "wall s (sum)", "longest job s", "CPU s", "peak RSS MB (max / median)",
         "own peak MiB (max)", "MB written"],
        [[r["stage"], r["jobs"], f"{r['wall_sum']:.1f}", f"{r['wall_max']:.1f}", f"{r['cpu']:.1f}",
          f"{r['rss_max']:.0f} / {r['rss_median']:.0f}",
          f"{r['own_peak_max']:.0f}" if r["own_peak_max"] else "-", f"{r['io_out']:.1f}"] for r in table]))
    out.append("")
    inputs = disk["inputs (btf/)"]
    out.append(fmt_table(["on disk at the end", "MB", "share of the input BTFs"],
                         [[k, f"{v / 1e6:.1f}", f"{100 * v / inputs:.1f} %" if inputs else "-"]
                          for k, v in disk.items()]))
    fit = [r for r in rows if r["stage"] == "fit (per tile)"]
    if fit:
        texels = sum(r["texels"] for r in fit)
        cpu_fit = sum(r["cpu"] for r in fit)
        out.append("")
        a, b = tile_cost(rows)
        out.append(f"per-tile stage: {texels} texels in {len(fit)} jobs, {cpu_fit:.1f} CPU s: "
                   f"{texels / cpu_fit:.0f} texels per CPU second; per job {a:.1f} s + {1e3 * b:.2f} ms per texel "
                   f"({1 / b:.0f} texels per CPU second without the fixed part)")
        out.append("")
        proj_rows = []
        for n in args.nodes:
            t, crit, _ = project(table, rows, args, n)
            proj_rows.append([n, n * args.node_cores] + [f"{t.get(s, 0) / 60:.1f}" for s in
                                                         ("data", "fit (per tile)", "merge", "postprocess",
                                                          "export", "preview", "diagnostics")]
                             + [f"{crit / 60:.1f}"])
        out.append(f"projection: {args.project_states} states x {args.project_size} x {args.project_size} texels, "
                   f"nodes of {args.node_cores} cores, {args.wave_overhead:.0f} s per wave (minutes)")
        out.append("")
        out.append(fmt_table(["nodes", "slots", "data", "tiles", "merge", "post", "export", "preview",
                              "diagnostics", "total"], proj_rows))
    text = "\n".join(out)
    print(text)
    if args.markdown:
        args.markdown.write_text(text + "\n")
    if args.json:
        args.json.write_text(json.dumps({"args": {k: str(v) for k, v in vars(args).items()}, "wall": wall, "cpu": cpu,
                                         "stages": table, "jobs": rows, "disk": disk, "tile_peaks": peaks},
                                        indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
