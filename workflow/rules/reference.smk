# reference: the cleaned controlled cloud of a subject, what the others are compared with.


rule reference:
    input:
        unpack(reference_source),
    output:
        cloud="results/reference/{subject}/{engine}/reference.ply",
        report="results/reference/{subject}/{engine}/clean.json",
    params:
        options=stage_args("reference"),
        mesh=lambda wc, input: mesh_option(input.get("gt", []), wc.subject),
    conda:
        CONDA_ENV
    log:
        "logs/reference/{subject}/{engine}.log",
    benchmark:
        "benchmarks/reference/{subject}/{engine}.tsv"
    threads: rule_threads("reference")
    resources:
        **rule_resources("reference"),
    shell:
        # Camera centres are in SfM units; the scale report turns them into mm like the cloud.
        "{SUBSCENE} reference {input.cloud:q} --cameras {input.cameras:q}"
        " --scale-report {input.scale:q} --out {output.cloud:q} --report {output.report:q}"
        " {params.mesh:q} {params.options:q} --threads {threads:q} > {log:q} 2>&1"
