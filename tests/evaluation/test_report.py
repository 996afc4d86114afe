import base64
import json
import re

import pytest
from analysis_inputs import write_images, write_tiny_run
from clevr_writer import write_clevr_set
from conftest import run_cli, run_cli_here

from crobo.errors import CroboError
from crobo.evaluation.report import parse_analyses


def test_compare_writes_one_self_contained_report_naming_every_encoder(tmp_path):
    run = write_tiny_run(tmp_path / "run", seed=1)
    images = write_images(tmp_path / "imgs", 2)
    clevr = write_clevr_set(tmp_path / "clevr", videos=5, frames=6, test=2)
    from straightness_inputs import frames_folder

    videos = tmp_path / "clips"
    frames_folder(videos / "a", 5, 0)
    frames_folder(videos / "b", 5, 1)
    out = tmp_path / "cmp"
    run_cli(
        "compare",
        "--encoders",
        str(run),
        "random:tiny",
        "--out",
        str(out),
        "--videos",
        str(videos),
        "--frames",
        "5",
        "--data",
        str(clevr),
        "--stride",
        "1",
        "--gap",
        "2",
        "--images",
        str(images),
        "--samples",
        "2",
        "--threads",
        "1",
    )
    doc = (out / "report.html").read_text()
    for name in (
        "crobo@0",
        "random-tiny",
        "pixels",
        "Perceptual straightness",
        "What is where",
        "Reconstructions",
    ):
        assert name in doc
    assert "no decoder" in doc  # random:tiny has none
    images_in = re.findall(r'src="data:image/png;base64,([^"]+)"', doc)
    assert len(images_in) >= 6 and all(
        base64.b64decode(i)[:8] == b"\x89PNG\r\n\x1a\n" for i in images_in
    )
    assert 'src="http' not in doc and "<script" not in doc  # nothing to fetch
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["straightness"]) == {"crobo@0", "random-tiny", "pixels"}
    again = run_cli_here(
        "compare",
        "--encoders",
        "random:tiny",
        "--out",
        str(out),
        "--analyses",
        "recon",
        "--images",
        str(images),
        check=False,
    )
    assert again.returncode == 1 and "--force" in again.stderr


def test_analyses_are_checked():
    assert parse_analyses("probe, recon") == ["probe", "recon"]
    with pytest.raises(CroboError, match="valid: straightness, probe, recon"):
        parse_analyses("straightness,pca")


def test_compare_includes_bc_results(tmp_path):
    from crobo.evaluation.bc.summary import plot_curves, summarize, write_summary
    from crobo.evaluation.command import compare_main

    bc = tmp_path / "bc_dmc"
    bc.mkdir()
    runs = [
        {
            "encoder_spec": enc,
            "task": "reacher/easy",
            "normalized_peak": peak,
            "curve": [[10, peak * 9], [20, peak * 10]],
        }
        for enc, peak in (("random:tiny", 12.0), ("random:tiny", 14.0), ("state", 80.0))
    ]
    table = summarize(runs, ["reacher/easy"], ["random:tiny", "state"])
    write_summary(bc, table, ["reacher/easy"], ["suite dmc, budget quick"], "normalized score")
    plot_curves(
        "reacher/easy",
        {e: [r for r in runs if r["encoder_spec"] == e] for e in ("random:tiny", "state")},
        bc / "curves_reacher_easy.png",
        "epoch",
        lambda s: s / 10,
        "normalized score",
    )
    out = tmp_path / "report"
    assert (
        compare_main(
            ["--encoders", "random:tiny", "--analyses", "none", "--bc", str(bc), "--out", str(out)]
        )
        == 0
    )
    doc = (out / "report.html").read_text()
    assert "Behavior cloning: bc_dmc" in doc and "13.0 ± " in doc and "80.0" in doc
    assert (
        "suite dmc, budget quick" in doc
        and "learning curve: reacher_easy" in doc
        and "base64," in doc
    )
    with pytest.raises(CroboError, match="--out of `crobo eval bc`"):
        compare_main(
            [
                "--encoders",
                "random:tiny",
                "--analyses",
                "none",
                "--bc",
                str(tmp_path),
                "--out",
                str(tmp_path / "r2"),
            ]
        )


def test_a_refused_input_leaves_no_output_folder(tmp_path):
    out = tmp_path / "report"
    r = run_cli_here("compare", "--encoders", str(tmp_path / "no_such_run"), "--out", str(out),
                "--analyses", "none", check=False)  # fmt: skip
    assert r.returncode == 1 and "does not exist" in r.stderr
    assert not out.exists()
