"""`crobo compare`: run the representation analyses for several encoders, write one HTML report.

    crobo compare --encoders runs/crobo runs/tobo dinov2_vits14_pretrain.pth random:small \\
        --videos DAVIS/ --data data/clevr --out out/compare --bc results/bc_dmc results/bc_kitchen

Each analysis writes its own folder under --out (straightness/, probe/, recon/<encoder>/, the
same files as the single commands); report.html holds the tables and every figure embedded as
base64 PNG, so the one file opens anywhere. Reconstructions need a crobo pre-training run (its
decoder); other encoders are listed as not applicable. `--bc` adds the tables and learning
curves of finished `crobo eval bc` runs (one section per output folder).
"""

from __future__ import annotations

import base64
import html
import json
import time
from pathlib import Path

from crobo.errors import CheckpointError, CroboError
from crobo.evaluation import probe, recon, straightness
from crobo.evaluation.bc.summary import table_cells
from crobo.evaluation.clips import find_clips, image_clips
from crobo.evaluation.common import labels_for, load_encoders, write_json

ANALYSES = ("straightness", "probe", "recon")

CSS = """body{font-family:system-ui,sans-serif;max-width:1100px;margin:2em auto;padding:0
1em;color:#222}
table{border-collapse:collapse;margin:1em 0}th,td{border:1px solid #ccc;padding:4px
8px;text-align:right}
th{background:#f3f3f3}td:first-child,th:first-child{text-align:left}img{max-width:100%;margin:.5em
0}
.note{color:#666;font-size:90%}code{background:#f6f6f6;padding:0 3px}"""


def _img(path: Path, alt: str) -> str:
    data = base64.b64encode(path.read_bytes()).decode()
    alt = html.escape(alt)
    img = f'<img alt="{alt}" src="data:image/png;base64,{data}">'
    return f'<figure>{img}<figcaption class="note">{alt}</figcaption></figure>'


def _table(head: list[str], rows: list[list[str]]) -> str:
    h = "".join(f"<th>{html.escape(c)}</th>" for c in head)
    body = "".join(
        "<tr>" + "".join(f"<td>{html.escape(str(c))}</td>" for c in r) + "</tr>" for r in rows
    )
    return f"<table><tr>{h}</tr>{body}</table>"


def _f(x, fmt: str = ".2f") -> str:
    return "n/a" if x is None or x != x else format(x, fmt)


def section_encoders(labels: list[str], encoders) -> str:
    rows = []
    for lb, e in zip(labels, encoders):
        cfg = e.load_info.get("config") or {}
        arch = f"{cfg.get('size', '?')}/{cfg.get('patch_size', '?')}" if cfg else e.vit.cfg.size
        extras = ", ".join(
            x
            for x in (
                f"{cfg.get('pos_embed')} positions" if cfg else "",
                f"{cfg.get('num_registers')} registers" if cfg.get("num_registers") else "",
                "layer scale" if cfg.get("layer_scale") else "",
            )
            if x
        )
        rows.append(
            [
                lb,
                e.load_info.get("spec", e.name),
                arch,
                e.embed_dim,
                extras,
                e.load_info.get("used", ""),
            ]
        )
    return "<h2>Encoders</h2>" + _table(
        ["label", "spec", "ViT", "dim", "parts", "tensors loaded"], rows
    )


def section_straightness(res: dict, out: Path, plots: int) -> str:
    s = res["summary"]
    rows = [[lb, _f(r["mean"]), _f(r["ci95"]), r["n"]] for lb, r in s.items()]
    p = res["protocol"]
    parts = [
        "<h2>Perceptual straightness</h2>",
        '<p class="note">Mean local curvature of the [CLS] trajectory (degrees; lower is '
        "straighter, random "
        f"high-dimensional steps give about 90). First {p['frames']} frames of videos with at "
        "least "
        f"{p['min_frames']}; {len(res['videos'])} videos used, {len(res['skipped'])} skipped. "
        '"pixels" is the same curvature of the raw frames.</p>',
        _table(["encoder", "curvature (deg)", "95% CI ±", "videos"], rows),
        _img(out / res["figures"]["summary"], "mean curvature with 95% intervals"),
    ]
    for key in [k for k in res["figures"] if k.startswith("pca/")][:plots]:
        parts.append(_img(out / res["figures"][key], f"PCA of the trajectory: {key[4:]}"))
    return "\n".join(parts)


def section_probe(res: dict, out: Path) -> str:
    rows = []
    for lb, m in res["results"].items():
        mo = m.get("motion", {})
        rows.append(
            [
                lb,
                _f(m["positions"]["r2"], ".3f"),
                _f(m["positions"]["error_px"], ".1f"),
                _f(m["positions"]["baseline_error_px"], ".1f"),
                _f(m["grid_color"]["accuracy"], ".1%"),
                _f(m["grid_color"]["baseline"], ".1%"),
                _f(m["grid_shape"]["accuracy"], ".1%"),
                _f(m["grid_shape"]["baseline"], ".1%"),
                _f(m["count"]["accuracy"], ".1%"),
                _f(m["count"]["baseline"], ".1%"),
                _f(mo.get("r2"), ".3f"),
                _f(mo.get("error_px"), ".1f"),
                _f(mo.get("baseline_error_px"), ".1f"),
            ]
        )
    head = [
        "encoder",
        "pos R²",
        "pos err px",
        "(mean guess)",
        "colour grid",
        "(majority)",
        "shape grid",
        "(majority)",
        "count",
        "(majority)",
        "motion R²",
        "motion err px",
        "(no motion)",
    ]
    g = res["grid"]
    parts = [
        "<h2>What is where (linear probes on CLEVR-style videos)</h2>",
        '<p class="note">Ridge probes on frozen [CLS] features; fitted on '
        f"{len(res['videos']['train'])} training "
        f"videos, scored on {len(res['videos']['test'])} held-out videos. Grid: {g}x{g} cells, "
        'each "none" or the '
        "colour / shape of its most visible object. Position and motion targets: "
        f"{html.escape(res['slots'])}. "
        "Bracketed columns: baselines that ignore the image.</p>",
        _table(head, rows),
    ]
    parts += [_img(out / f, f"probe predictions: {k}") for k, f in res["figures"].items()]
    return "\n".join(parts)


def section_recon(results: dict[str, dict | str], out: Path) -> str:
    rows, figs = [], []
    for lb, r in results.items():
        if isinstance(r, str):
            rows.append([lb, "n/a", r])
            continue
        rows.append(
            [
                lb,
                _f(r["masked_mse"]["mean"], ".4f"),
                f"mask {r['mask_ratio']:.0%}, {len(r['samples'])} samples",
            ]
        )
        figs.append(
            _img(
                out / "recon" / r["dir"] / r["figures"]["grid"],
                f"{lb}: reference | masked target | reconstruction | ground truth",
            )
        )
    return "\n".join(
        [
            "<h2>Reconstructions from the reference [CLS]</h2>",
            '<p class="note">The training setup at inference: reference view [CLS] + masked '
            "target crop "
            "through the run's own decoder. Error: MSE on the removed patches, in the loss's "
            "target space.</p>",
            _table(["encoder", "masked-patch MSE", "notes"], rows),
            *figs,
        ]
    )


def section_bc(folder: Path) -> str:
    """A `crobo eval bc` output folder: its summary table, notes and learning curves."""
    path = folder / "summary.json"
    try:
        res = json.loads(path.read_text())
        tasks, table = res["tasks"], res["table"]
    except FileNotFoundError:
        raise CroboError(
            f"--bc {folder}: no summary.json; it should be the --out of `crobo eval bc`"
        ) from None
    except (json.JSONDecodeError, KeyError, TypeError) as err:
        raise CroboError(f"--bc {folder}: {path} is not a `crobo eval bc` summary ({err})") from err
    cols, rows = table_cells(table, tasks)
    metric = res.get("metric", "score")
    notes = "".join(f"<li>{html.escape(n)}</li>" for n in res.get("notes", []))
    figs = [
        _img(f, f"learning curve: {f.stem[len('curves_') :]}")
        for f in sorted(folder.glob("curves_*.png"))
    ]
    return "\n".join(
        [
            f"<h2>Behavior cloning: {html.escape(folder.name)}</h2>",
            f'<p class="note">{html.escape(metric)}: peak over evaluations, mean ± 95% CI over '
            "runs.</p>",
            _table(["model", *cols], rows),
            f'<ul class="note">{notes}</ul>',
            *figs,
        ]
    )


def write_report(out: Path, title: str, sections: list[str], meta: dict) -> Path:
    doc = (
        "<!doctype html><html><head><meta "
        f"charset='utf-8'><title>{html.escape(title)}</title><style>{CSS}</style>"
        f"</head><body><h1>{html.escape(title)}</h1><p "
        f"class='note'>{html.escape(json.dumps(meta))}</p>" + "\n".join(sections) + "</body></html>"
    )
    out.mkdir(parents=True, exist_ok=True)
    path = out / "report.html"
    tmp = out / ".report.html.tmp"
    tmp.write_text(doc)
    tmp.replace(path)
    return path


def parse_analyses(text: str) -> list[str]:
    names = [n.strip() for n in text.split(",") if n.strip()]
    bad = [n for n in names if n not in ANALYSES]
    if bad or not names:
        raise CroboError(
            f"--analyses {text!r}: unknown {', '.join(bad) or '(none given)'}; valid: "
            f"{', '.join(ANALYSES)}"
        )
    return names


def compare(
    specs: list[str],
    out: Path,
    analyses: list[str],
    videos: list[str] | None = None,
    data: str | None = None,
    images: list[str] | None = None,
    bc: tuple[str, ...] = (),
    frames: int = 50,
    min_frames: int | None = None,
    max_videos: int = 0,
    plots: int = 4,
    stride: int = 2,
    gap: int = 4,
    grid: int = 3,
    samples: int = 6,
    mask_ratio: float | None = None,
    seed: int = 0,
    device: str = "cpu",
    threads: int = 0,
    force: bool = False,
) -> Path:
    """Run `analyses` for the encoders of `specs` and write out/report.html and summary.json.

    Inputs: straightness reads `videos`, the probe the CLEVR-style set `data`, recon `images` or
    else `videos`; `bc` are finished `crobo eval bc` folders. Everything is checked before an
    encoder is loaded or a file written."""
    for folder in bc:
        if not (Path(folder) / "summary.json").is_file():
            raise CroboError(
                f"--bc {folder}: no summary.json; it should be the --out of `crobo eval bc`"
            )
    needs = {"straightness": videos, "probe": data, "recon": videos or images}
    missing = [a for a in analyses if not needs[a]]
    if missing:
        raise CroboError(
            f"analyses {', '.join(missing)} need inputs: straightness --videos, probe --data, "
            "recon --images or --videos"
        )
    if (out / "report.html").exists() and not force:
        raise CroboError(
            f"{out}/report.html exists; choose another --out or pass --force to replace it"
        )
    start = time.time()
    encoders = load_encoders(specs, device, threads)
    labels = labels_for(encoders)
    sections = [section_encoders(labels, encoders)]
    summary: dict = {"encoders": dict(zip(labels, specs))}
    if "straightness" in analyses:
        print("== straightness")
        res = straightness.run(
            encoders,
            videos,
            out / "straightness",
            frames,
            min_frames,
            max_videos=max_videos,
            plots=plots,
        )
        sections.append(section_straightness(res, out / "straightness", plots))
        summary["straightness"] = {k: v["mean"] for k, v in res["summary"].items()}
    if "probe" in analyses:
        print("== probe")
        res = probe.run(encoders, data, out / "probe", grid, stride, gap, max_videos)
        sections.append(section_probe(res, out / "probe"))
        summary["probe"] = {k: v["positions"]["r2"] for k, v in res["results"].items()}
    if "recon" in analyses:
        print("== recon")
        clips = image_clips(images) if images else find_clips(videos)
        recs: dict[str, dict | str] = {}
        for i, (lb, spec) in enumerate(zip(labels, specs)):
            sub = out / "recon" / f"{i:02d}"
            try:
                recon.load_pretrain_model(spec)
            except CheckpointError:
                recs[lb] = "not a crobo pre-training run: no decoder to reconstruct with"
                continue
            sub.mkdir(parents=True, exist_ok=True)
            try:
                recs[lb] = {
                    **recon.run(spec, clips, sub, samples, seed, mask_ratio),
                    "dir": sub.name,
                }
            except CroboError as err:  # e.g. an MAE-style run without a source view
                recs[lb] = str(err)
        sections.append(section_recon(recs, out))
    for folder in bc:
        sections.append(section_bc(Path(folder)))
        summary.setdefault("bc", {})[str(folder)] = json.loads(
            (Path(folder) / "summary.json").read_text()
        )["table"]
    meta = {"analyses": analyses, "seconds": round(time.time() - start, 1), "crobo": "compare"}
    path = write_report(out, "crobo: encoders compared", sections, meta)
    write_json(out / "summary.json", summary)
    return path
