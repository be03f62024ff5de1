# record: one JSON per cloud gathering what every stage said about it.


def true_dimensions(video, subject):
    g = gt_dir(video)
    path = Path(g) / "objects.json" if g else None
    if path is None or not path.is_file():
        return None
    for obj in json.loads(path.read_text()).values():
        if obj.get("name") == subject and obj.get("size_mm"):
            length, width, height = obj["size_mm"]
            return {"length": length, "width": width, "height": height}
    return None


def record_inputs(wildcards):
    # Looks unused, but asking the objects checkpoint here makes Snakemake re-evaluate this
    # input function after the checkpoint; without it `input.gt` goes missing in the rule.
    subject = subject_of(wildcards.video, wildcards.object)  # noqa: F841
    e = EVAL.format(**wildcards)
    r = RECON.format(**wildcards)
    return {"status": f"{r}/status.json", "cameras": f"{r}/cameras.csv",
            "scale": f"{e}/scale.json", "eval": f"{e}/eval.json",
            "gt": gt_input(wildcards)}


rule record:
    input:
        unpack(record_inputs),
    output:
        EVAL + "/record.json",
    run:
        from subscene.report.tables import make_record

        subject = subject_of(wildcards.video, wildcards.object)
        # One evaluate run measures against the reference and, where a mesh exists, the truth.
        has_gt = "mean_gt" in json.loads(Path(input.eval).read_text())
        camera = Path(input.gt[0]) / "camera.json" if input.gt else None
        make_record(
            Path(output[0]), video=wildcards.video, object=wildcards.object, subject=subject,
            scene_kind=samples.loc[wildcards.video, "role"], variant=wildcards.variant,
            engine=wildcards.engine, recon_status=Path(input.status),
            cameras=Path(input.cameras), scale=Path(input.scale), eval_ref=Path(input.eval),
            eval_gt=Path(input.eval) if has_gt else None, clean=None, dimensions=None,
            true_dimensions=true_dimensions(wildcards.video, subject),
            true_intrinsics=camera if camera is not None and camera.is_file() else None,
        )


def reference_record_inputs(wildcards):
    src = reference_source(wildcards)
    return {"cloud": f"results/reference/{wildcards.subject}/{wildcards.engine}/reference.ply",
            "clean": f"results/reference/{wildcards.subject}/{wildcards.engine}/clean.json",
            "scale": src["scale"], "cameras": src["cameras"],
            "status": str(Path(src["cameras"]).with_name("status.json"))}


rule reference_record:
    input:
        unpack(reference_record_inputs),
    output:
        "results/reference/{subject}/{engine}/record.json",
    run:
        from subscene.report.tables import make_record

        video = controlled_video(wildcards.subject)
        # The cleaning stage measured the object upright (turntable normal or camera-orbit
        # axis as "up"); that is the box the paper's Table 3 compares with the manual sizes.
        dims = json.loads(Path(input.clean).read_text()).get("dimensions")
        make_record(
            Path(output[0]), video=video, object="reference", subject=wildcards.subject,
            scene_kind="controlled", variant="reference", engine=wildcards.engine,
            recon_status=Path(input.status), cameras=Path(input.cameras),
            scale=Path(input.scale), eval_ref=None, eval_gt=None, clean=Path(input.clean),
            dimensions=dims, true_dimensions=true_dimensions(video, wildcards.subject),
        )
