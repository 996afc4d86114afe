"""The model card (README.md) of a hub folder: YAML front matter for the Hub (library_name timm,
tags, license), the run's recipe, its probe figures where a probe was run on it, and how to load
it with crobo and with timm.

Probe figures come from `crobo eval probe` results.json files (analysis "probe") in the run
folder, one level inside it, or one level inside its parent (the demo writes runs/demo/probe
beside runs/demo/pretrain), from the entries whose encoder spec names the run folder or its
checkpoint. A relative spec is matched against the end of the run folder's path, since the probe
may have been run from another directory.
"""

from __future__ import annotations

import json
from pathlib import Path

from crobo.evaluation.probe import fmt_interval

# column -> (flat key of results.json, format)
PROBE_COLUMNS = {
    "positions R²": ("positions_r2", ".3f"),
    "colour grid": ("grid_colour_acc", ".1%"),
    "shape grid": ("grid_shape_acc", ".1%"),
    "count": ("count_acc", ".1%"),
    "motion R²": ("motion_r2", ".3f"),
    "feature rank": ("feature_rank", ".1f"),
}
TAGS = ("image-feature-extraction", "timm", "crobo", "robotics", "vision-transformer")


def names_run(spec: str, run_dir: Path) -> bool:
    """Whether an encoder spec of a results.json is this run folder or its checkpoint."""
    p = Path(spec)
    if p.suffix == ".pt" and p.parent.name == "checkpoints":
        p = p.parent.parent
    target = run_dir.resolve()
    if p.is_absolute():
        return p.resolve() == target
    if ".." in p.parts or not p.parts:
        return (Path.cwd() / p).resolve() == target
    return target.parts[-len(p.parts) :] == p.parts


def find_probes(run_dir: Path) -> list[dict]:
    """[{file, label, rows: {label: figures}}] for every probe results.json that scored this run;
    `label` is the run's row."""
    cands = [run_dir / "results.json", *run_dir.glob("*/results.json")]
    cands += [p for p in run_dir.parent.glob("*/results.json") if p.parent != run_dir]
    found = []
    for path in sorted(set(cands)):
        try:
            res = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError, UnicodeDecodeError):
            continue  # not a results file of crobo's; other analyses' files are skipped too
        if not isinstance(res, dict) or res.get("analysis") != "probe":
            continue
        for label, enc in res.get("encoders", {}).items():
            if label in res.get("results", {}) and names_run(str(enc.get("spec", "")), run_dir):
                found.append({"file": str(path), "label": label, "results": res})
                break
    return found


def probe_section(probe: dict) -> str:
    res = probe["results"]
    lines = [
        f"From `{probe['file']}` (`crobo eval probe`, {res.get('probes', ['ridge'])[0]} probe on "
        f"frozen [CLS] features of `{res.get('data')}`; {res.get('intervals', '95% intervals')}). "
        "The other rows were probed beside it.",
        "",
        "| encoder | role | " + " | ".join(PROBE_COLUMNS) + " |",
        "| --- | --- | " + " | ".join("---" for _ in PROBE_COLUMNS) + " |",
    ]
    for label, row in res["results"].items():
        name = f"**{label} (this encoder)**" if label == probe["label"] else label
        cells = [fmt_interval(row, key, spec) for key, spec in PROBE_COLUMNS.values()]
        lines.append(f"| {name} | {row.get('role', '')} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def recipe_lines(crobo: dict) -> list[str]:
    run, vit = crobo.get("run") or {}, crobo["vit"]
    lines = [
        f"- encoder: ViT-{vit['size']}/{vit['patch_size']}"
        + (f" with {vit['blocks']} blocks" if vit.get("blocks") else "")
        + f", trained at {vit['img_size']} px; "
        f"features at {crobo['resolution']} px (Resize({crobo['resize']}, bicubic) -> "
        f"CenterCrop({crobo['resolution']}) -> ImageNet mean/std)",
    ]
    if not run:
        lines.append(f"- source: {crobo['name']} ({crobo['source']}; no crobo run record)")
        return lines
    m, v, d, o = run["model"], run["views"], run["data"], run["optim"]
    steps = f"{run['step']}" + (f" of {run['total_steps']}" if run.get("total_steps") else "")
    lines += [
        f"- method: {run['method']} (mask ratio {m.get('mask_ratio')}, context "
        f"{m.get('context')}, target view {v.get('target')}, norm_pix_loss "
        f"{m.get('norm_pix_loss')}, decoder {m.get('decoder_depth')} x {m.get('decoder_dim')})",
        f"- data: {d.get('source')}"
        + (f" `{d['path']}`" if d.get("path") else "")
        + (f", annotations `{d['annotations']}`" if d.get("annotations") else "")
        + f", frame gap {v.get('frame_gap')}",
        f"- steps: {steps}; global batch {o.get('global_batch')} clips, lr "
        f"{o.get('lr') if o.get('lr') is not None else str(o.get('base_lr')) + ' (base)'}, "
        f"{o.get('epochs')} epochs ({o.get('warmup_epochs')} warm-up), weight decay "
        f"{o.get('weight_decay')}; precision {run.get('precision')}, seed {run.get('seed')}",
    ]
    return lines


def model_card(config: dict, probes: list[dict], hub_id: str, folder: Path) -> str:
    """README.md of a hub folder written by `crobo.hub_export.export_hub`."""
    crobo, pre = config["crobo"], config["pretrained_cfg"]
    side = crobo["resolution"]
    front = ["---", "library_name: timm", f"license: {pre['license']}", "tags:"]
    front += [f"- {t}" for t in TAGS] + ["pipeline_tag: image-feature-extraction", "---", ""]
    body = [
        f"# {hub_id.split('/')[-1]}",
        "",
        f"A crobo visual-state encoder: a `{config['architecture']}`-family timm "
        f"VisionTransformer whose [CLS] token after the final norm ({config['num_features']} "
        "wide) encodes what is where in a scene. No classifier head.",
        "",
        "## Recipe",
        "",
        *recipe_lines(crobo),
        "",
        "## Probe",
        "",
    ]
    if probes:
        body += [probe_section(p) + "\n" for p in probes]
    else:
        body += ["No `crobo eval probe` results were found beside the run.", ""]
    body += [
        "## Load",
        "",
        "```python",
        "import crobo",
        f'enc = crobo.load_encoder("hf-hub:{hub_id}")   # or "local-dir:{folder}"',
        "feats = enc(images)   # uint8 (B, H, W, 3) -> (B, D) [CLS] after the final norm",
        "```",
        "",
        "```python",
        "import timm",
        f'model = timm.create_model("hf-hub:{hub_id}", pretrained=True).eval()',
        "cfg = timm.data.resolve_data_config({}, model=model)   # "
        f"{side} px, bicubic, crop_pct {pre['crop_pct']}, ImageNet mean/std",
        "x = timm.data.create_transform(**cfg)(pil_image).unsqueeze(0)",
        "feats = model.forward_head(model.forward_features(x), pre_logits=True)   # (1, D)",
        "```",
        "",
        f"Both give the same [CLS] from the same image: crobo restates this transform in torch "
        f"(resize to floor({side} / {pre['crop_pct']}), PIL's bicubic, centre crop) within 1 "
        "grey level. At other sides timm "
        "resamples the stored position table bicubically, "
        + (
            "crobo recomputes its sine-cosine table."
            if crobo["vit"]["pos_embed"] == "sincos"
            else "as crobo does."
        ),
        "",
    ]
    return "\n".join(front + body)
