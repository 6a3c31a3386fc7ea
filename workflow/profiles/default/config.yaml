# Local run: `snakemake --workflow-profile workflow/profiles/default` (used by `make run`).
cores: 2
rerun-incomplete: true
show-failed-logs: true
latency-wait: 5
default-resources:
  mem_mb: 1000
  runtime: 30
  # a constant: Snakemake's default disk resource reads input.size_mb, which `--report`
  # evaluates inside its event loop, printing a "coroutine ... never awaited" warning per report file
  disk_mb: 1000
