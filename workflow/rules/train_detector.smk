# train_detector: one detector for the whole sample sheet, taught by its controlled videos
# (the object on a turntable before black: boxes and masks without hand work), one class per
# subject. `detect.backend: trained` runs it on every video; it never sees the frames of the
# uncontrolled or multi videos it is measured on.


rule train_detector:
    input:
        videos=lambda wc: list(training_videos().values()),
    output:
        model=f"{DETECTOR}/model.onnx",
        names=f"{DETECTOR}/names.txt",
        info=f"{DETECTOR}/train.json",
        loss=report(f"{DETECTOR}/loss.png", category="Detection",
                    caption="../report/train_detector.rst"),
    params:
        sources=training_sources,
        options=stage_args("train_detector"),
    conda:
        CONDA_ENV
    log:
        "logs/train_detector.log",
    benchmark:
        "benchmarks/train_detector.tsv"
    threads: rule_threads("train_detector")
    resources:
        **rule_resources("train_detector"),
    shell:
        "{SUBSCENE} train-detector {params.sources:q} --out {DETECTOR:q}"
        " {params.options:q} --threads {threads:q} > {log:q} 2>&1"
