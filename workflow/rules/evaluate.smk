# scale → reference (controlled videos) → evaluate → one record per cloud.

EVAL = "results/{video}/eval/{object}/{variant}/{engine}"
RECON = "results/{video}/recon/{object}/{variant}/{engine}"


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


def reference_source(wildcards):
    video = controlled_video(wildcards.subject)
    if video is None:
        raise ValueError(f"no controlled video for subject '{wildcards.subject}' in the sample sheet")
    t = ok_objects(video)
    rows = t[t["subject"] == wildcards.subject]
    if rows.empty:
        raise ValueError(
            f"the controlled video '{video}' has no tracked object named '{wildcards.subject}'"
            f" (see results/{video}/objects.csv)"
        )
    obj = rows["object"].iloc[0]
    base = f"results/{video}/eval/{obj}/controlled/{wildcards.engine}"
    return {"cloud": f"{base}/scaled.ply", "scale": f"{base}/scale.json",
            "cameras": f"results/{video}/recon/{obj}/controlled/{wildcards.engine}/cameras.csv"}


rule reference:
    input:
        unpack(reference_source),
    output:
        cloud="results/reference/{subject}/{engine}/reference.ply",
        report="results/reference/{subject}/{engine}/clean.json",
    conda:
        CONDA_ENV
    log:
        "logs/reference/{subject}/{engine}.log",
    benchmark:
        "benchmarks/reference/{subject}/{engine}.tsv"
    threads: 2
    resources:
        mem_mb=4000,
        runtime=30,
    shell:
        # Camera centres are in SfM units; the cloud is already in mm.
        "subscene reference {input.cloud} --cameras {input.cameras}"
        " --camera-scale $(python -c \"import json,sys; print(json.load(open(sys.argv[1])).get('scale_factor') or 1)\" {input.scale})"
        " --out {output.cloud} --report {output.report} > {log} 2>&1"


def evaluate_inputs(wildcards):
    subject = subject_of(wildcards.video, wildcards.object)
    inputs = {"cloud": EVAL.format(**wildcards) + "/scaled.ply",
              "scale": EVAL.format(**wildcards) + "/scale.json",
              "reference": f"results/reference/{subject}/{wildcards.engine}/reference.ply"}
    inputs["gt"] = gt_input(wildcards)
    return inputs


def mesh_arg(wildcards, input):
    if not input.gt:
        return ""
    subject = subject_of(wildcards.video, wildcards.object)
    mesh = Path(input.gt[0]) / "meshes" / f"{subject}.ply"
    return f"--mesh {mesh}" if mesh.is_file() else ""


rule evaluate:
    input:
        unpack(evaluate_inputs),
    output:
        EVAL + "/eval.json",
    params:
        model=config["evaluate"]["model"],
        k=config["evaluate"]["k"],
        mesh=mesh_arg,
    conda:
        CONDA_ENV
    log:
        "logs/evaluate/{video}/{object}/{variant}/{engine}.log",
    benchmark:
        "benchmarks/evaluate/{video}/{object}/{variant}/{engine}.tsv"
    threads: 2
    resources:
        mem_mb=4000,
        runtime=30,
    shell:
        "subscene evaluate {input.cloud} --reference {input.reference} --out {output}"
        " --model {params.model} --k {params.k} {params.mesh} > {log} 2>&1"
