# Validation of config and sample sheet, and the input functions every rule shares.
import json
from pathlib import Path

import pandas as pd
from snakemake.utils import validate

validate(config, schema="../schemas/config.schema.yaml")

_SAMPLE_COLUMNS = ["video", "source", "role", "subject", "gt", "measurements"]


def _load_samples(path):
    if not Path(path).is_file():
        raise ValueError(f"sample sheet not found: {path} (config key 'samples')")
    df = pd.read_csv(path, sep="\t", dtype=str, keep_default_na=False, comment="#")
    for column in _SAMPLE_COLUMNS:
        if column not in df.columns:
            if column in ("video", "source", "role"):
                raise ValueError(f"{path}: sample sheet lacks the column '{column}'")
            df[column] = ""
    dup = df["video"][df["video"].duplicated()].tolist()
    if dup:
        raise ValueError(f"{path}: video names must be unique; repeated: {dup}")
    for row in df.itertuples():
        if row.source.startswith("synth:"):
            parts = row.source.split(":")
            if len(parts) != 3 or parts[1] not in ("controlled", "uncontrolled", "multi", "orbit"):
                raise ValueError(
                    f"{path}: video '{row.video}': source '{row.source}' must be "
                    "synth:<controlled|uncontrolled|multi|orbit>:<object[,object]>"
                )
    validate(df, schema="../schemas/samples.schema.yaml")
    return df.set_index("video", drop=False)


samples = _load_samples(config["samples"])
VIDEOS = samples.index.tolist()
ENGINES = config["reconstruct"]["engines"]
# For --sdm conda: every shell rule runs in the environment that mirrors requirements.txt.
CONDA_ENV = "../../envs/subscene.yaml"
# Per-cloud folders: reconstruction, then everything measured on it.
EVAL = "results/{video}/eval/{object}/{variant}/{engine}"
RECON = "results/{video}/recon/{object}/{variant}/{engine}"


wildcard_constraints:
    video="|".join(map(str, VIDEOS)) or "NONE",
    object=r"id\d+",
    engine="incremental|global",
    variant="raw|masked|masked_colmap|controlled",


def is_synth(video):
    return samples.loc[video, "source"].startswith("synth:")


def video_file(wildcards):
    if is_synth(wildcards.video):
        return f"results/synth/{wildcards.video}/video.mp4"
    return samples.loc[wildcards.video, "source"]


def gt_dir(video):
    """Ground-truth folder of a video, or '' when it has none."""
    if is_synth(video):
        return f"results/synth/{video}/gt"
    return samples.loc[video, "gt"]


def gt_input(wildcards):
    g = gt_dir(wildcards.video)
    return [g] if g else []


def measurements_file(video):
    m = samples.loc[video, "measurements"]
    if m:
        return m
    g = gt_dir(video)
    return f"{g}/measurements.json" if g else ""


def variants(video):
    if samples.loc[video, "role"] == "controlled":
        return ["controlled"]
    return ["raw", "masked", "masked_colmap"]


def controlled_video(subject):
    rows = samples[(samples["role"] == "controlled") & (samples["subject"] == subject)]
    return rows.index[0] if len(rows) else None


def objects_table(video):
    """objects.csv of a video, after its checkpoint ran."""
    if workflow.remote_exec:
        # In a cluster job: the main process submitted it after the checkpoint had run, but
        # the job's own DAG never sees the checkpoint finish, so asking it would leave the
        # job's input incomplete (params that read `input` then fail).
        path = checkpoints.objects.rule.expand_output({"video": video})[0][0]
    else:
        path = checkpoints.objects.get(video=video).output[0]
    return pd.read_csv(path, keep_default_na=False, dtype=str)


def ok_objects(video):
    t = objects_table(video)
    return t[t["status"] == "ok"]


def subject_of(video, obj):
    t = objects_table(video)
    row = t[t["object"] == obj]
    return row["subject"].iloc[0] if len(row) else ""


def gt_id_of(video, obj):
    t = objects_table(video)
    row = t[t["object"] == obj]
    return int(row["gt_id"].iloc[0]) if len(row) else -1


def tracking_outputs():
    out = []
    for v in VIDEOS:
        # objects.csv too: the DAG then holds every video's checkpoint from the start; else
        # Snakemake meets them one per DAG update, through the tables' input functions.
        out += [f"results/{v}/merged.txt", f"results/{v}/merges.csv", f"results/{v}/gantt.png",
                f"results/{v}/objects.csv"]
        if gt_dir(v):
            out.append(f"results/{v}/tracking_metrics.csv")
    return out
