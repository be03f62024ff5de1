# reconstruct: one SfM run per object, variant and engine. What a variant reads from the
# object's folder (images, masks, occluders, whether the views are cut out) is
# subscene.core.vocab.VARIANTS; `subscene reconstruct OBJECT_DIR --variant NAME` picks it.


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
