# scale: a cloud in millimetres from the measured pairs.


def measurements_input(wildcards):
    m = measurements_file(wildcards.video)
    return [m] if m else gt_input(wildcards)


rule scale:
    input:
        cloud=RECON + "/cloud.ply",
        status=RECON + "/status.json",
        sparse=RECON + "/sparse",
        objects="results/{video}/objects.csv",
        measurements=measurements_input,
    output:
        cloud=EVAL + "/scaled.ply",
        report=EVAL + "/scale.json",
    params:
        measurements=lambda wc: measurements_file(wc.video),
        object_id=lambda wc: gt_id_of(wc.video, wc.object),
        holdout=f"--holdout {config['scale']['holdout']}" if config["scale"]["holdout"] else "",
    conda:
        CONDA_ENV
    log:
        "logs/scale/{video}/{object}/{variant}/{engine}.log",
    benchmark:
        "benchmarks/scale/{video}/{object}/{variant}/{engine}.tsv"
    shell:
        "subscene scale {input.cloud} --model {input.sparse} --recon-status {input.status}"
        " --measurements '{params.measurements}'"
        " --object-id {params.object_id} {params.holdout} --out {output.cloud}"
        " --report {output.report} > {log} 2>&1"
