# train_detector: one detector for the whole sample sheet, taught by its controlled videos
# (the object on a turntable before black: boxes and masks without hand work), one class per
# subject. `detect.backend: trained` runs it on every video; it never sees the frames of the
# uncontrolled or multi videos it is measured on.

DETECTOR = "results/detector"


def training_videos():
    return {v: f"results/synth/{v}/video.mp4" if is_synth(v) else row["source"]
            for v, row in SAMPLES.items() if row["role"] == "controlled"}


def training_sources(wildcards, input):
    args = []
    for video, path in zip(training_videos(), input.videos):
        args += ["--controlled", f"{SAMPLES[video]['subject'] or video}={path}"]
    return args


def detector_model():
    """The detector folder that `detect.backend: trained` runs: config `detect.model` when
    set (a detector trained elsewhere), else the one this workflow trains."""
    return config["detect"].get("model") or DETECTOR


def detector_files(wildcards):
    if config["detect"]["backend"] != "trained":
        return []
    if config["detect"].get("model"):
        return []
    return [f"{DETECTOR}/model.onnx", f"{DETECTOR}/names.txt"]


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
