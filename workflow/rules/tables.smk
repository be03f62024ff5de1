# tables: the paper's tables and figures over every record.


def all_records(wildcards):
    """A record per cloud of every object with a subject (NA where it has no reference), and
    one per reference cloud."""
    records = []
    subjects = set()
    for video in VIDEOS:
        for row in ok_objects(video):
            if not row["subject"]:
                continue
            if controlled_video(row["subject"]) is not None:
                subjects.add(row["subject"])
            for variant in variants(video):
                for engine in ENGINES:
                    records.append(f"{cloud_dirs(video, row['object'], variant, engine)[1]}/record.json")
    for subject in sorted(subjects):
        for engine in ENGINES:
            records.append(f"results/reference/{subject}/{engine}/record.json")
    return records


def all_reconstructions(wildcards):
    """Objects without a subject are still reconstructed, only not evaluated."""
    return [f"{cloud_dirs(video, row['object'], variant, engine)[0]}/status.json"
            for video in VIDEOS for row in ok_objects(video)
            for variant in variants(video) for engine in ENGINES]


rule tables:
    input:
        records=all_records,
        recons=all_reconstructions,
        ids=expand("results/{video}/ids.csv", video=VIDEOS),
    output:
        csv=report("results/tables/reconstruction.csv", category="Reconstruction",
                   caption="../report/reconstruction.rst"),
        summary=report("results/tables/summary.md", category="Reconstruction",
                       caption="../report/summary.rst"),
        figures=report(directory("results/figures"), patterns=["{name}.png"],
                       category="Figures", caption="../report/figures.rst"),
    params:
        options=stage_args("tables"),
        ids=lambda wc, input: [arg for f in input.ids for arg in ("--id-table", f)],
        tables=lambda wc, output: str(Path(output.csv).parent),
    conda:
        CONDA_ENV
    log:
        "logs/tables.log",
    benchmark:
        "benchmarks/tables.tsv"
    threads: rule_threads("tables")
    resources:
        **rule_resources("tables"),
    shell:
        "{SUBSCENE} tables {input.records:q} --out-tables {params.tables:q}"
        " --out-figures {output.figures:q} {params.ids:q} {params.options:q} > {log:q} 2>&1"
