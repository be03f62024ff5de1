# reference: the cleaned controlled cloud of a subject, what the others are compared with.


def reference_cloud(subject, engine):
    """Folders of the controlled cloud that becomes the reference of ``subject``."""
    video = controlled_video(subject)
    if video is None:
        raise ValueError(f"no controlled video for subject '{subject}' in the sample sheet")
    rows = [r for r in ok_objects(video) if r["subject"] == subject]
    if not rows:
        raise ValueError(
            f"the controlled video '{video}' has no tracked object named '{subject}'"
            f" (see results/{video}/objects.csv)"
        )
    return video, cloud_dirs(video, rows[0]["object"], "controlled", engine)


def reference_source(wildcards):
    video, (recon, ev) = reference_cloud(wildcards.subject, wildcards.engine)
    return {"cloud": f"{ev}/scaled.ply", "scale": f"{ev}/scale.json",
            "cameras": f"{recon}/cameras.csv", "status": f"{recon}/status.json",
            "gt": gt_list(video)}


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
