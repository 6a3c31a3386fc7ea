"""The optional `exports` output kind: its jobs are in the DAG only when asked for (dry runs)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
SNAKEMAKE = Path(sys.executable).parent / "snakemake"


def _dry_run(tmp_path, **changes):
    conf = yaml.safe_load((ROOT / "tests" / "data" / "tiny.yaml").read_text())
    conf.update(changes)
    cfg = tmp_path / "c.yaml"
    cfg.write_text(yaml.safe_dump(conf))
    proc = subprocess.run([str(SNAKEMAKE), "--snakefile", str(ROOT / "Snakefile"), "--directory", str(tmp_path),
                           "--configfile", str(cfg), "-n", "--cores", "1"], capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return proc.stdout


def test_exports_are_off_by_default(tmp_path):
    out = _dry_run(tmp_path)
    assert "export_mitsuba" not in out and "export_gltf" not in out


def test_exports_output_kind_and_formats(tmp_path):
    out = _dry_run(tmp_path, outputs=["exports"])
    assert "export_mitsuba" in out and "export_gltf" in out and "compare_renderers" in out
    assert "diagnostics" not in out.split("Job stats")[-1]  # only what the exports need
    stats = out.split("Job stats")[-1]
    assert [ln.split() for ln in stats.splitlines() if "compare_renderers" in ln][0][-1] == "1"  # once a dataset
    out = _dry_run(tmp_path, outputs=["exports"], export={"formats": ["gltf"]})
    assert "export_gltf" in out and "export_mitsuba" not in out and "compare_renderers" not in out
