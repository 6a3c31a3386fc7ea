# Local run: `snakemake --workflow-profile workflow/profiles/default` (used by `make run`).
cores: 2
rerun-incomplete: true
show-failed-logs: true
latency-wait: 5
default-resources:
  mem_mb: 1000
  runtime: 30
