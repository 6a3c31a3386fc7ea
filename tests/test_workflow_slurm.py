"""The tiny config on a real single-node SLURM cluster on localhost (SPEC section 7).

Provisioning is not done here: ``make sysdeps`` installs munge and SLURM from Debian's packages
and ``make slurm-conf`` (.ci/slurm-conf.sh; both run as root by ``make test``) writes a munge key
and /etc/slurm/slurm.conf for one node on localhost. Without them the test is skipped, saying
which is missing. It starts munged (unless one runs), slurmctld and slurmd with that conf,
runs the workflow with ``--workflow-profile workflow/profiles/slurm`` (``--executor slurm``),
checks that the textures equal those of a local run, and stops exactly the daemons it started.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import time
from pathlib import Path

import pytest

from test_workflow import ROOT, write_config
from test_workflow_run import assert_same_textures, textures

pytestmark = [pytest.mark.slow, pytest.mark.slurm]

#: Where srun inside a job finds the config: the executor's job step drops ``SLURM_CONF`` from
#: the environment of srun, so the file is at Debian's default path.
SYSTEM_CONF = Path("/etc/slurm/slurm.conf")
#: The first line of the conf that .ci/slurm-conf.sh writes.
MARKER = "# written by pilefit's .ci/slurm-conf.sh (make slurm-conf) for tests/test_workflow_slurm.py"


def _provisioned():
    """The conf's settings ``{key: value}`` (first word of a line); skips when something is missing."""
    missing = [b for b in ("slurmctld", "slurmd", "sbatch", "squeue", "sinfo", "munged", "munge") if not shutil.which(b)]
    if missing:
        pytest.skip(f"SLURM is not installed ({', '.join(missing)} not found; `make sysdeps` installs munge and "
                    "slurm as root with apt-get)")
    if not SYSTEM_CONF.is_file():
        pytest.skip(f"no {SYSTEM_CONF} (`make slurm-conf` writes one for a node on localhost, as root)")
    text = SYSTEM_CONF.read_text(errors="replace")
    if text.splitlines()[:1] != [MARKER]:
        pytest.skip(f"{SYSTEM_CONF} is not the one `make slurm-conf` writes (a real SLURM configuration): "
                    "not running a test cluster on it")
    if not Path("/etc/munge/munge.key").is_file():
        pytest.skip("no /etc/munge/munge.key (`make slurm-conf` creates one, as root)")
    settings = {}
    for line in text.splitlines():
        if "=" in line and not line.startswith("#"):
            key, value = line.split()[0].split("=", 1)
            settings.setdefault(key, value)
    return settings


def _wait(predicate, timeout, what):
    deadline = time.time() + timeout
    while time.time() < deadline:
        if predicate():
            return
        time.sleep(0.5)
    raise AssertionError(f"timed out waiting for {what}")


def _munge_ok():
    try:
        enc = subprocess.run(["munge", "-n"], capture_output=True, timeout=10)
        return enc.returncode == 0 and subprocess.run(["unmunge"], input=enc.stdout, capture_output=True,
                                                      timeout=10).returncode == 0
    except (OSError, subprocess.TimeoutExpired):
        return False


@pytest.fixture
def slurm_cluster(tmp_path_factory):
    settings = _provisioned()
    d = tmp_path_factory.mktemp("slurm")
    node, conf = settings["NodeName"], SYSTEM_CONF
    env = {**os.environ, "SLURM_CONF": str(conf)}
    started = []
    try:
        if not _munge_ok():
            Path("/run/munge").mkdir(parents=True, exist_ok=True)  # munged's socket (a runtime folder)
            started.append(subprocess.Popen(["munged", "-F", "--force"], stdout=subprocess.DEVNULL,
                                            stderr=open(d / "munged.log", "w")))
            _wait(_munge_ok, 30, "munged")
        # -c: a clean start, without the jobs and node states of an earlier run
        started.append(subprocess.Popen(["slurmctld", "-D", "-c", "-f", str(conf)], env=env,
                                        stdout=subprocess.DEVNULL, stderr=open(d / "slurmctld.err", "w")))
        started.append(subprocess.Popen(["slurmd", "-D", "-f", str(conf), "-N", node], env=env,
                                        stdout=subprocess.DEVNULL, stderr=open(d / "slurmd.err", "w")))

        def idle():
            out = subprocess.run(["sinfo", "-h", "-o", "%T"], env=env, capture_output=True, text=True)
            return out.returncode == 0 and out.stdout.strip().startswith("idle")

        try:
            _wait(idle, 60, "the SLURM node to become idle")
        except AssertionError:
            logs = [Path(settings.get(k, "")) for k in ("SlurmctldLogFile", "SlurmdLogFile")]
            logs += [d / "slurmctld.err", d / "slurmd.err"]
            text = "\n".join(f"{p}:\n{p.read_text(errors='replace')[-2000:]}" for p in logs if p.is_file())
            raise AssertionError(f"SLURM did not start:\n{text}") from None
        yield env
    finally:
        for p in reversed(started):  # only the daemons this fixture started, by their handle
            p.terminate()
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


def test_tiny_config_on_slurm_equals_local(slurm_cluster, full_run, tmp_path):
    """The textures of the tiny config on SLURM are those of the local run (the session's), bit for bit."""
    env = slurm_cluster
    local, _ = full_run
    cluster = tmp_path / "slurm"
    cluster.mkdir()
    cfg = write_config(tmp_path / "config.yaml", outputs=["textures"])
    cmd_env = {**os.environ, **env}
    proc = subprocess.run(
        [str(Path(__import__("sys").executable).parent / "snakemake"), "--snakefile", str(ROOT / "Snakefile"),
         "--directory", str(cluster), "--configfile", str(cfg),
         "--workflow-profile", str(ROOT / "workflow" / "profiles" / "slurm")],
        env=cmd_env, capture_output=True, text=True, timeout=1200)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, out[-6000:]
    assert "slurm" in out.lower()
    assert_same_textures(textures(local), textures(cluster))
