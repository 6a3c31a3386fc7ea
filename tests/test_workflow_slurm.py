"""The tiny config on a real single-node SLURM cluster on localhost (SPEC section 7).

Needs munge and SLURM from Debian's packages (``make sysdeps`` installs them as root; the test is
skipped otherwise). It writes a slurm.conf for one node on localhost to
/etc/slurm/slurm.conf (only if no other one is there; removed afterwards; state and logs in a
temporary directory), starts munged (unless one runs), slurmctld and slurmd,
runs the workflow with ``--workflow-profile workflow/profiles/slurm`` (``--executor slurm``),
checks that the textures equal those of a local run, and stops exactly the daemons it started.
"""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import time
from pathlib import Path

import pytest

from test_workflow import ROOT, snakemake, write_config
from test_workflow_run import assert_same_textures, textures

pytestmark = [pytest.mark.slow, pytest.mark.slurm]

def _have_slurm():
    return all(shutil.which(b) for b in ("slurmctld", "slurmd", "sbatch", "squeue", "munged"))


def _install():
    """Skip the test when SLURM is missing (``make sysdeps`` installs it, as root with apt)."""
    if not _have_slurm():
        pytest.skip("SLURM is not installed (`make sysdeps` installs munge and slurm as root with apt-get)")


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


#: Where srun inside a job finds the config: the executor's job step drops ``SLURM_CONF`` from
#: the environment of srun, so the file must be at Debian's default path.
SYSTEM_CONF = Path("/etc/slurm/slurm.conf")
MARKER = "# written by pilefit's tests/test_workflow_slurm.py; removed when the test ends"


def _slurm_conf(d, node):
    mem_mb = int(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2**20 * 0.8)
    cpus = os.cpu_count() or 1
    for sub in ("state", "spool"):
        (d / sub).mkdir(parents=True, exist_ok=True)
    conf = SYSTEM_CONF
    if conf.exists() and MARKER not in conf.read_text(errors="replace"):
        pytest.skip(f"{conf} exists (a real SLURM configuration): not touching it")
    conf.parent.mkdir(parents=True, exist_ok=True)
    conf.write_text(f"""\
{MARKER}
ClusterName=pilefit-test
SlurmctldHost={node}(127.0.0.1)
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
SlurmctldPort=16817
SlurmdPort=16818
StateSaveLocation={d}/state
SlurmdSpoolDir={d}/spool
SlurmctldPidFile={d}/slurmctld.pid
SlurmdPidFile={d}/slurmd.pid
SlurmctldLogFile={d}/slurmctld.log
SlurmdLogFile={d}/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU_Memory
MpiDefault=none
ReturnToService=2
SchedulerType=sched/builtin
NodeName={node} NodeAddr=127.0.0.1 CPUs={cpus} RealMemory={mem_mb} State=UNKNOWN
PartitionName=debug Nodes={node} Default=YES MaxTime=INFINITE State=UP
""")
    return conf


@pytest.fixture
def slurm_cluster(tmp_path_factory):
    _install()
    d = tmp_path_factory.mktemp("slurm")
    node = socket.gethostname().split(".")[0]
    conf = _slurm_conf(d, node)
    env = {**os.environ, "SLURM_CONF": str(conf)}
    started = []
    try:
        if not _munge_ok():
            key = Path("/etc/munge/munge.key")
            if not key.exists():
                if shutil.which("mungekey"):
                    subprocess.run(["mungekey", "--create"], check=True, capture_output=True)
                else:
                    key.write_bytes(os.urandom(1024))
                    key.chmod(0o400)
            Path("/run/munge").mkdir(parents=True, exist_ok=True)
            started.append(subprocess.Popen(["munged", "-F", "--force"], stdout=subprocess.DEVNULL,
                                            stderr=open(d / "munged.log", "w")))
            _wait(_munge_ok, 30, "munged")
        started.append(subprocess.Popen(["slurmctld", "-D", "-f", str(conf)], env=env,
                                        stdout=subprocess.DEVNULL, stderr=open(d / "slurmctld.err", "w")))
        started.append(subprocess.Popen(["slurmd", "-D", "-f", str(conf), "-N", node], env=env,
                                        stdout=subprocess.DEVNULL, stderr=open(d / "slurmd.err", "w")))

        def idle():
            out = subprocess.run(["sinfo", "-h", "-o", "%T"], env=env, capture_output=True, text=True)
            return out.returncode == 0 and out.stdout.strip().startswith("idle")

        try:
            _wait(idle, 60, "the SLURM node to become idle")
        except AssertionError:
            logs = "\n".join((d / f).read_text()[-2000:] for f in ("slurmctld.log", "slurmd.log", "slurmctld.err",
                                                                     "slurmd.err") if (d / f).exists())
            raise AssertionError(f"SLURM did not start:\n{logs}") from None
        yield env
    finally:
        if conf.exists() and MARKER in conf.read_text(errors="replace"):
            conf.unlink()
        for p in reversed(started):  # only the daemons this fixture started, by their handle
            p.terminate()
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


def test_tiny_config_on_slurm_equals_local(slurm_cluster, tmp_path):
    env = slurm_cluster
    local, cluster = tmp_path / "local", tmp_path / "slurm"
    local.mkdir()
    cluster.mkdir()
    cfg = write_config(tmp_path / "config.yaml", outputs=["textures"])
    snakemake(local, "--cores", "2", configfile=cfg)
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
