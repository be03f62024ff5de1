# record: one JSON per cloud gathering what every stage said about it (subscene record).


def no_reference_reason(video, obj):
    """Why a cloud has no reference to be compared with, or '' when it has one."""
    subject = subject_of(video, obj)
    if controlled_video(subject) is None:
        return f"no reference: the sample sheet has no controlled video of subject '{subject}'"
    return ""


def record_inputs(wildcards):
    recon, ev = cloud_dirs(wildcards.video, wildcards.object, wildcards.variant, wildcards.engine)
    inputs = {"recon_status": f"{recon}/status.json", "cameras": f"{recon}/cameras.csv",
              "scale": f"{ev}/scale.json", "objects": f"results/{wildcards.video}/objects.csv",
              "gt": gt_input(wildcards)}
    if not no_reference_reason(wildcards.video, wildcards.object):
        inputs["eval"] = f"{ev}/eval.json"
    return inputs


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


def reference_record_inputs(wildcards):
    video, (recon, ev) = reference_cloud(wildcards.subject, wildcards.engine)
    return {"clean": f"results/reference/{wildcards.subject}/{wildcards.engine}/clean.json",
            "scale": f"{ev}/scale.json", "cameras": f"{recon}/cameras.csv",
            "recon_status": f"{recon}/status.json", "gt": gt_list(video)}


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
