"""benchmarks/scale.py's accounting, on a results tree with known benchmark files and logs.

The pipeline run itself is the benchmark (minutes); here ``--reuse`` reads a fabricated
``results/scale/`` whose numbers are chosen so every figure of the report is known.
"""

import json

import pytest

from benchmarks import scale


def _bench(path, s, cpu, rss, io_out=0.0):
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("s\th:m:s\tmax_rss\tmax_vms\tmax_uss\tmax_pss\tio_in\tio_out\tmean_load\tcpu_time\n"
                    f"{s}\t0:00:00\t{rss}\t0\t0\t0\t0\t{io_out}\t0\t{cpu}\n")


@pytest.fixture
def run_dir(tmp_path):
    res = tmp_path / "results" / "scale"
    # a 40 x 40 state in tiles of 32: one 32x32, two 8x32 / 32x8 and one 8x8 tile; CPU = 2 s + 10 ms per texel
    # (logged by the job; the benchmark file's sampled CPU is wrong on purpose)
    for (x, y, w, h) in [(0, 0, 32, 32), (32, 0, 8, 32), (0, 32, 32, 8), (32, 32, 8, 8)]:
        name = f"x{x:04d}y{y:04d}w{w}h{h}"
        _bench(res / "benchmarks" / "fit" / "center_left" / f"{name}.tsv", s=5.0, cpu=0.5, rss=700, io_out=0.1)
        log = res / "logs" / "fit" / "center_left" / f"{name}.log"
        log.parent.mkdir(parents=True, exist_ok=True)
        log.write_text(f"tile: ...; peak RSS {600 + w * h / 10:.0f} MiB, CPU {2 + 0.01 * w * h:.2f} s\n")
    _bench(res / "benchmarks" / "synthesize" / "center_left.tsv", s=30, cpu=20, rss=900)
    _bench(res / "benchmarks" / "merge" / "center_left.tsv", s=1, cpu=0.5, rss=80)
    _bench(res / "benchmarks" / "postprocess.tsv", s=2, cpu=1.0, rss=90)
    _bench(res / "benchmarks" / "export" / "center_left.tsv", s=1, cpu=0.4, rss=70)
    for kind in ("psnr", "glyphs"):
        _bench(res / "benchmarks" / "diagnostics" / "center_left" / f"{kind}.tsv", s=3, cpu=2.0, rss=200)
    for rel, size in [("btf/center_left.btf", 1000), ("btf/truth/center_left.exr", 10), ("fit/center_left.npz", 100),
                      ("post/center_left.npz", 100), ("svbrdf/center_left.exr", 50)]:
        (res / rel).parent.mkdir(parents=True, exist_ok=True)
        (res / rel).write_bytes(b"\0" * size)
    (res / "tiles" / "center_left").mkdir(parents=True)
    return tmp_path


def test_report_from_benchmark_files(run_dir, capsys):
    out_json = run_dir / "m.json"
    assert scale.main(["--reuse", "--out", str(run_dir), "--size", "40", "--states", "1", "--tile", "32",
                       "--json", str(out_json), "--project-states", "8", "--project-size", "80",
                       "--node-cores", "4", "--nodes", "1", "2"]) == 0
    text = capsys.readouterr().out
    m = json.loads(out_json.read_text())
    stages = {s["stage"]: s for s in m["stages"]}
    fit = stages["fit (per tile)"]
    assert fit["jobs"] == 4 and fit["wall_sum"] == pytest.approx(20.0)
    assert fit["cpu"] == pytest.approx(4 * 2 + 0.01 * 1600)  # the jobs' own CPU, not the sampled 0.5 s
    assert fit["own_peak_max"] == pytest.approx(600 + 102.4, abs=0.5) and fit["rss_max"] == 700
    assert stages["data"]["cpu"] == 20 and stages["diagnostics"]["jobs"] == 2
    assert m["disk"]["inputs (btf/)"] == 1000 and m["disk"]["state parameters (fit/, post/)"] == 200
    assert m["disk"]["synthetic truth (btf/truth/)"] == 10 and m["disk"]["per-tile intermediates (tiles/)"] == 0
    assert "20.0 %" in text  # fit/ + post/ against the inputs
    a, b = scale.tile_cost([r for r in m["jobs"]])
    assert a == pytest.approx(2.0) and b == pytest.approx(0.01)
    assert "2.0 s + 10.00 ms per texel" in text


def test_projection_arithmetic(run_dir):
    rows = scale.read_benchmarks(run_dir / "results" / "scale")
    peaks = scale.read_tile_peaks(run_dir / "results" / "scale")
    for r in rows:
        if r["job"] in peaks:
            r["cpu"] = peaks[r["job"]][1]
    table = scale.stage_table(rows, peaks)

    class A:  # the projection's arguments: 8 states of 80 x 80 (4 x the measured 40 x 40) in tiles of 32
        project_states, project_size, size, states, tile, node_cores, wave_overhead = 8, 80, 40, 1, 32, 4, 0.0

    t, total, (a, b) = scale.project(table, rows, A, nodes=2)
    # 8 states x 3 x 3 tiles = 72 tile jobs on 8 slots: 9 waves of a full tile (2 + 0.01 * 1024 s)
    assert t["fit (per tile)"] == pytest.approx(9 * (2 + 10.24))
    # per-state jobs: CPU x 4 (texels per state), 8 synthesis jobs on 8 slots: one wave
    assert t["data"] == pytest.approx(20 * 4)
    # 16 figure jobs of 2 s x 4 on 8 slots: two waves; post: one job over 8 states
    assert t["diagnostics"] == pytest.approx(2 * 8) and t["postprocess"] == pytest.approx(1.0 * 4 * 8)
    assert total == pytest.approx(t["data"] + t["fit (per tile)"] + t["merge"] + t["postprocess"]
                                  + max(t["export"], t["diagnostics"]))
