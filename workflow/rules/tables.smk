# tables: the paper's tables and figures over every record.


def all_records(wildcards):
    records = []
    subjects = set()
    for video in VIDEOS:
        for row in ok_objects(video).itertuples():
            if not row.subject or controlled_video(row.subject) is None:
                continue
            subjects.add(row.subject)
            for variant in variants(video):
                for engine in ENGINES:
                    records.append(f"results/{video}/eval/{row.object}/{variant}/{engine}/record.json")
    for subject in sorted(subjects):
        for engine in ENGINES:
            records.append(f"results/reference/{subject}/{engine}/record.json")
    return records


def all_reconstructions(wildcards):
    """Objects without a subject are still reconstructed, only not evaluated."""
    out = []
    for video in VIDEOS:
        for row in ok_objects(video).itertuples():
            for variant in variants(video):
                for engine in ENGINES:
                    out.append(f"results/{video}/recon/{row.object}/{variant}/{engine}/status.json")
    return out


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
    conda:
        CONDA_ENV
    log:
        "logs/tables.log",
    benchmark:
        "benchmarks/tables.tsv"
    shell:
        "subscene tables {input.records} --out-tables results/tables --out-figures {output.figures}"
        " $(for f in {input.ids}; do echo --id-table $f; done) > {log} 2>&1"
