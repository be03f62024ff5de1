# evaluate: register a cloud to its reference and measure C2C distances.


def evaluate_inputs(wildcards):
    subject = subject_of(wildcards.video, wildcards.object)
    return {"cloud": f"{EVAL.format(**wildcards)}/scaled.ply",
            "scale": f"{EVAL.format(**wildcards)}/scale.json",
            "reference": f"results/reference/{subject}/{wildcards.engine}/reference.ply",
            "reference_report": f"results/reference/{subject}/{wildcards.engine}/clean.json",
            "gt": gt_input(wildcards)}


def mesh_arg(wildcards, input):
    args = mesh_option(input.get("gt", []), subject_of(wildcards.video, wildcards.object))
    # the reference's own registration to the mesh starts this cloud's
    return args + ["--reference-report", input.reference_report] if args else []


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
