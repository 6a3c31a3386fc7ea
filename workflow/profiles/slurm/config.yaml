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
  # a constant, as in the local profile: Snakemake's default disk resource reads input.size_mb,
  # which `--report` evaluates inside its event loop (a "coroutine ... never awaited" warning per file)
  disk_mb: 1000
# Batching: the tile jobs go in group jobs of up to 32 tiles each (one SLURM job; inside it up to
# `cores` tiles run side by side), so a 512 x 512 state at tile_size 32 is 8 SLURM jobs, not 256.
# One SLURM job per tile: `--group-components tiles=1`. mem_mb and runtime of a tile job are
# computed from its size and the fitting options (docs/scaling.md); the group job asks for what
# its parallel tiles need. Rules marked `localrule` (import, merge, region) run on this node.
groups:
  - fit_tile=tiles
  - ndf_maps=tiles
group-components:
  - tiles=32
