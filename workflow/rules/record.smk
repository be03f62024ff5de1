# record: one JSON per cloud gathering what every stage said about it (subscene record).


rule record:
    input:
        unpack(record_inputs),
    output:
        EVAL + "/record.json",
    params:
        role=lambda wc: SAMPLES[wc.video]["role"],
        eval=lambda wc, input: optional("--eval", input.get("eval")),
        gt=lambda wc, input: optional("--gt", (input.get("gt") or [""])[0]),
        no_reference=lambda wc: optional("--no-reference", no_reference_reason(wc.video, wc.object)),
    conda:
        CONDA_ENV
    log:
        "logs/record/{video}/{object}/{variant}/{engine}.log",
    benchmark:
        "benchmarks/record/{video}/{object}/{variant}/{engine}.tsv"
    threads: rule_threads("record")
    resources:
        **rule_resources("record"),
    shell:
        "{SUBSCENE} record --out {output:q} --video {wildcards.video:q} --object {wildcards.object:q}"
        " --variant {wildcards.variant:q} --engine {wildcards.engine:q} --scene-kind {params.role:q}"
        " --objects {input.objects:q} --recon-status {input.recon_status:q}"
        " --cameras {input.cameras:q} --scale {input.scale:q} {params.eval:q} {params.gt:q}"
        " {params.no_reference:q} > {log:q} 2>&1"


rule reference_record:
    input:
        unpack(reference_record_inputs),
    output:
        "results/reference/{subject}/{engine}/record.json",
    params:
        video=lambda wc: controlled_video(wc.subject),
        gt=lambda wc, input: optional("--gt", (input.get("gt") or [""])[0]),
    conda:
        CONDA_ENV
    log:
        "logs/record/reference/{subject}/{engine}.log",
    benchmark:
        "benchmarks/record/reference/{subject}/{engine}.tsv"
    threads: rule_threads("reference_record")
    resources:
        **rule_resources("reference_record"),
    shell:
        "{SUBSCENE} record --out {output:q} --video {params.video:q} --object reference"
        " --variant reference --engine {wildcards.engine:q} --scene-kind controlled"
        " --subject {wildcards.subject:q} --recon-status {input.recon_status:q}"
        " --cameras {input.cameras:q} --scale {input.scale:q} --clean {input.clean:q}"
        " {params.gt:q} > {log:q} 2>&1"
