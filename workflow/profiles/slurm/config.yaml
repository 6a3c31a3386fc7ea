# SLURM: `snakemake --workflow-profile workflow/profiles/slurm` (snakemake-executor-plugin-slurm).
# Tested against a single-node SLURM on localhost without accounting (slurmdbd): hence squeue as
# the status command and no account. Set `cores` so that no (group) job asks for more CPUs than a node.
executor: slurm
jobs: 32
cores: 2
rerun-incomplete: true
show-failed-logs: true
latency-wait: 30
slurm-status-command: squeue
slurm-no-account: true
slurm-init-seconds-before-status-checks: 2
default-resources:
  mem_mb: 1000
  runtime: 30
