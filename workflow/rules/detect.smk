# detect: boxes frame by frame (MOT text + class labels).


def detect_model_args(wildcards):
    d = config["detect"]
    args = []
    if d["backend"] == "trained":
        args += ["--model", detector_model()]
    elif d.get("model"):
        args += ["--model", d["model"]]
    if d.get("config"):
        args += ["--config", d["config"]]
    if d.get("score") is not None:
        args += ["--score-threshold", str(d["score"])]
    if d.get("classes"):
        args += ["--classes", ",".join(map(str, d["classes"]))]
    return " ".join(args)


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
        extra=detect_model_args,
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
        "subscene detect {input.video} --out {output.mot} --backend {params.backend}"
        " --nms-iou {params.nms} --stride {params.stride} {params.extra}"
        " > {log} 2>&1"
