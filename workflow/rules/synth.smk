# Generated demo scenes: the embedded default input and the source of ground truth.


def synth_args(wildcards):
    _, kind, objs = samples.loc[wildcards.video, "source"].split(":")
    s = config["synth"]
    multi = kind == "multi"
    return {
        "kind": kind,
        "objects": objs,
        "frames": s["multi_frames"] if multi else s["frames"],
        "size": s["multi_size"] if multi else s["size"],
    }


rule synth:
    output:
        video="results/synth/{video}/video.mp4",
        gt=directory("results/synth/{video}/gt"),
    params:
        scene=synth_args,
        seed=config["synth"]["seed"],
        fps=config["synth"]["fps"],
    conda:
        CONDA_ENV
    log:
        "logs/synth/{video}.log",
    benchmark:
        "benchmarks/synth/{video}.tsv"
    threads: 1
    resources:
        mem_mb=2000,
        runtime=20,
    shell:
        "subscene synth --kind {params.scene[kind]} --object {params.scene[objects]}"
        " --frames {params.scene[frames]} --size {params.scene[size]} --fps {params.fps}"
        " --seed {params.seed} --out results/synth/{wildcards.video} > {log} 2>&1"
