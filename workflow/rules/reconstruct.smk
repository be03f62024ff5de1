# One SfM run per object, variant and engine. The variants read the same sampled views:
#   raw            untouched frames            (objects/{object}/raw)
#   masked         black outside the box       (objects/{object}/images)
#   masked_colmap  untouched + COLMAP masks    (objects/{object}/raw + masks)
#   controlled     untouched frames of a controlled (black background) video


def recon_images(wildcards):
    return f"results/{wildcards.video}/objects/{wildcards.object}"


def recon_args(wildcards):
    r = config["reconstruct"]
    base = f"results/{wildcards.video}/objects/{wildcards.object}"
    images = f"{base}/images" if wildcards.variant == "masked" else f"{base}/raw"
    args = [images, "--engine", wildcards.engine, "--matcher", r["matcher"],
            "--camera-model", r["camera_model"], "--max-features", str(r["max_features"]),
            "--dense", r["dense"]]
    if wildcards.variant == "masked_colmap":
        args += ["--masks", f"{base}/masks"]
    g = gt_dir(wildcards.video)
    if r["known_intrinsics"] and g:
        args += ["--intrinsics", f"{g}/camera.json"]
    return " ".join(args)


rule reconstruct:
    input:
        recon_images,
    output:
        status="results/{video}/recon/{object}/{variant}/{engine}/status.json",
        cloud="results/{video}/recon/{object}/{variant}/{engine}/cloud.ply",
        cameras="results/{video}/recon/{object}/{variant}/{engine}/cameras.csv",
        sparse=directory("results/{video}/recon/{object}/{variant}/{engine}/sparse"),
    params:
        args=recon_args,
        out="results/{video}/recon/{object}/{variant}/{engine}",
        known_intrinsics=config["reconstruct"]["known_intrinsics"],
    conda:
        CONDA_ENV
    log:
        "logs/reconstruct/{video}/{object}/{variant}/{engine}.log",
    benchmark:
        "benchmarks/reconstruct/{video}/{object}/{variant}/{engine}.tsv"
    threads: 2
    resources:
        mem_mb=6000,
        runtime=120,
    shell:
        "subscene reconstruct {params.args} --out {params.out} > {log} 2>&1"
