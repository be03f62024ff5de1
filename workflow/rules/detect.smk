# detect: boxes frame by frame (MOT text + class labels).


def detect_model(wildcards):
    d = config["detect"]
    model = detector_model() if d["backend"] == "trained" else d.get("model")
    return optional("--model", model)


rule detect:
    input:
        video=video_file,
        detector=detector_files,
    output:
        mot="results/{video}/detections.txt",
        labels="results/{video}/detections.labels.csv",
    params:
        backend=config["detect"]["backend"],
        nms=config["detect"]["nms"],
        stride=config["detect"]["stride"],
        model=detect_model,
        model_config=optional("--config", config["detect"].get("config")),
        score=optional("--score-threshold", config["detect"].get("score")),
        classes=optional("--classes", config["detect"].get("classes")),
    conda:
        CONDA_ENV
    log:
        "logs/detect/{video}.log",
    benchmark:
        "benchmarks/detect/{video}.tsv"
    threads: 2
    resources:
        mem_mb=3000,
        runtime=60,
    shell:
        "{SUBSCENE} detect {input.video:q} --out {output.mot:q} --backend {params.backend:q}"
        " --nms-iou {params.nms:q} --stride {params.stride:q} {params.model:q}"
        " {params.model_config:q} {params.score:q} {params.classes:q} > {log:q} 2>&1"
