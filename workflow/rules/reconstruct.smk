# reconstruct: one SfM run per object, variant and engine. The variants read the same views:
#   raw            untouched frames            (objects/{object}/raw)
#   masked         black outside the box       (objects/{object}/images)
#   masked_colmap  untouched + COLMAP masks    (objects/{object}/raw + masks)
#   controlled     untouched frames of a controlled (black background) video


def recon_images(wildcards):
    return f"results/{wildcards.video}/objects/{wildcards.object}"


def recon_args(wildcards, input):
    """Image folder, masks and known intrinsics of one variant, as arguments."""
    images = f"{input[0]}/images" if wildcards.variant == "masked" else f"{input[0]}/raw"
    args = [images]
    if wildcards.variant == "masked_colmap":
        args += ["--masks", f"{input[0]}/masks"]
    if wildcards.variant in ("masked", "masked_colmap"):
        args += ["--occluders", f"{input[0]}/occluders.png"]
    if wildcards.variant != "masked":
        # only the masked views are cut out in black; elsewhere black is the scene's own
        args += ["--cut-margin", "0"]
    g = gt_dir(wildcards.video)
    if config["reconstruct"]["known_intrinsics"] and g:
        args += ["--intrinsics", f"{g}/camera.json"]
    return args


rule reconstruct:
    input:
        recon_images,
    output:
        status=RECON + "/status.json",
        cloud=RECON + "/cloud.ply",
        cameras=RECON + "/cameras.csv",
        sparse=directory(RECON + "/sparse"),
    params:
        args=recon_args,
        out=RECON,
        options=stage_args("reconstruct", extra_option="--colmap-option"),
        # Both engines of one frame set match the same features: the first job extracts and
        # matches into this file, the other copies it (a lock orders two jobs running at once).
        database=features_db,
        # raw and masked_colmap read the same frames: SIFT runs once on them, unmasked
        features=lambda wildcards: optional("--features", raw_features_db(wildcards)),
    conda:
        CONDA_ENV
    log:
        "logs/reconstruct/{video}/{object}/{variant}/{engine}.log",
    benchmark:
        "benchmarks/reconstruct/{video}/{object}/{variant}/{engine}.tsv"
    threads: rule_threads("reconstruct")
    resources:
        **rule_resources("reconstruct"),
    shell:
        "{SUBSCENE} reconstruct {params.args:q} --out {params.out:q} --engine {wildcards.engine:q}"
        " --threads {threads:q} --database {params.database:q} {params.features:q}"
        " {params.options:q} > {log:q} 2>&1"
