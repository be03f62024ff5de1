# Laptop / workstation: snakemake --profile profiles/local
cores: 2
printshellcmds: true
keep-going: true
rerun-incomplete: true
