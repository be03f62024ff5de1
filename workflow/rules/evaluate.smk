# evaluate: register a cloud to its reference and measure C2C distances.


rule evaluate:
    input:
        unpack(evaluate_inputs),
    output:
        EVAL + "/eval.json",
    params:
        options=stage_args("evaluate"),
        mesh=mesh_arg,
    conda:
        CONDA_ENV
    log:
        "logs/evaluate/{video}/{object}/{variant}/{engine}.log",
    benchmark:
        "benchmarks/evaluate/{video}/{object}/{variant}/{engine}.tsv"
    threads: rule_threads("evaluate")
    resources:
        **rule_resources("evaluate"),
    shell:
        "{SUBSCENE} evaluate {input.cloud:q} --reference {input.reference:q} --out {output:q}"
        " {params.options:q} {params.mesh:q} --threads {threads:q}"
        " > {log:q} 2>&1"
