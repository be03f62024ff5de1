# Run on a SLURM cluster: snakemake --profile profiles/slurm
# Each heavy rule declares threads, mem_mb and runtime (minutes); SLURM jobs get exactly those.
executor: slurm
jobs: 50
latency-wait: 60
retries: 1
printshellcmds: true
default-resources:
  mem_mb: 2000
  runtime: 30
  slurm_partition: ""   # set your partition here or with --default-resources
