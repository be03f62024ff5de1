# reference: the cleaned controlled cloud of a subject, what the others are compared with.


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
