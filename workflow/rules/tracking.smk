# detect → track → merge, with the track profiles and metrics that judge them.


def detect_model_args(wildcards):
    d = config["detect"]
    args = []
    if d.get("model"):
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


rule track:
    input:
        video=video_file,
        detections="results/{video}/detections.txt",
    output:
        mot="results/{video}/tracks.txt",
        labels="results/{video}/tracks.labels.csv",
    params:
        max_age=config["track"]["max_age"],
        n_init=config["track"]["n_init"],
        max_iou_distance=config["track"]["max_iou_distance"],
        max_cosine_distance=config["track"]["max_cosine_distance"],
        nn_budget=config["track"]["nn_budget"],
        appearance="" if config["track"]["appearance"] else "--no-appearance",
    conda:
        CONDA_ENV
    log:
        "logs/track/{video}.log",
    benchmark:
        "benchmarks/track/{video}.tsv"
    threads: 1
    resources:
        mem_mb=3000,
        runtime=60,
    shell:
        "subscene track {input.video} --detections {input.detections} --out {output.mot}"
        " --max-age {params.max_age} --n-init {params.n_init}"
        " --max-iou-distance {params.max_iou_distance}"
        " --max-cosine-distance {params.max_cosine_distance} --nn-budget {params.nn_budget}"
        " {params.appearance} --threads {threads} > {log} 2>&1"


rule merge:
    input:
        "results/{video}/tracks.txt",
    output:
        mot="results/{video}/merged.txt",
        log="results/{video}/merges.csv",
    params:
        gaps=",".join(map(str, config["merge"]["gaps"])),
        iou=config["merge"]["iou"],
    conda:
        CONDA_ENV
    log:
        "logs/merge/{video}.log",
    benchmark:
        "benchmarks/merge/{video}.tsv"
    shell:
        "subscene merge {input} --out {output.mot} --gaps {params.gaps} --iou {params.iou}"
        " --log {output.log} > {log} 2>&1"


rule gantt:
    input:
        before="results/{video}/tracks.txt",
        after="results/{video}/merged.txt",
        gt=gt_input,
    output:
        png=report("results/{video}/gantt.png", category="Tracking", subcategory="{video}",
                   caption="../report/gantt.rst"),
        table="results/{video}/ids.csv",
    params:
        gt=lambda wc, input: f"--gt {input.gt[0]}/gt.txt" if input.gt else "",
    conda:
        CONDA_ENV
    log:
        "logs/gantt/{video}.log",
    benchmark:
        "benchmarks/gantt/{video}.tsv"
    shell:
        "subscene gantt --before {input.before} --after {input.after} --out {output.png}"
        " --table {output.table} {params.gt} > {log} 2>&1"


rule tracking_metrics:
    input:
        before="results/{video}/tracks.txt",
        after="results/{video}/merged.txt",
        gt=gt_input,
    output:
        report("results/{video}/tracking_metrics.csv", category="Tracking",
               subcategory="{video}", caption="../report/tracking_metrics.rst"),
    conda:
        CONDA_ENV
    log:
        "logs/metrics/{video}.log",
    benchmark:
        "benchmarks/metrics/{video}.tsv"
    shell:
        "subscene metrics --gt {input.gt[0]}/gt.txt --tracks before={input.before}"
        " --tracks after={input.after} --out {output} > {log} 2>&1"
