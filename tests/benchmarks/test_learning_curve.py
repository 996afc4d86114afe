"""benchmarks/learning_curve.py reads every point from the run folders and probe results."""

import json
import sys

import pytest
import yaml
from conftest import REPO

sys.path.insert(0, str(REPO / "benchmarks"))
import learning_curve  # noqa: E402


def _run(root, name, lr, last, mask=0.9, norm_pix=False, decoder=(4, 192), views=None):
    run = root / name
    (run / "checkpoints").mkdir(parents=True)
    cfg = {"method": "crobo", "optim": {"lr": lr},
           "model": {"mask_ratio": mask, "norm_pix_loss": norm_pix,
                     "decoder_depth": decoder[0], "decoder_dim": decoder[1]},
           "views": views or {}}  # fmt: skip
    (run / "config.yaml").write_text(yaml.safe_dump(cfg))
    steps = range(10, last + 1, 10)
    (run / "metrics.jsonl").write_text("".join(json.dumps({"step": s}) + "\n" for s in steps))
    return run


def _probe(root, name, entries):
    d = root / name
    d.mkdir()
    res = {"encoders": {}, "results": {}}
    for label, spec, role, value in entries:
        res["encoders"][label] = {"name": label, "spec": str(spec)}
        res["results"][label] = {"role": role, "positions_r2": value,
                                 "positions_r2_ci95": [value - 0.01, value + 0.02]}  # fmt: skip
    (d / "results.json").write_text(json.dumps(res))
    return d


def test_points_come_from_the_files(tmp_path, capsys):
    a = _run(tmp_path, "a", 5e-4, 1100)
    b = _run(tmp_path, "b", 5e-4, 400, mask=0.75)
    c = _run(tmp_path, "c", 5e-4, 1100, decoder=(8, 192))
    d = _run(tmp_path, "d", 5e-4, 1100, views={"global_scale": [1.0, 1.0]})
    p1 = _probe(tmp_path, "p1", [
        ("a", a, "encoder", 0.37), ("a200", a / "checkpoints" / "step_0000200.pt", "encoder", 0.2),
        ("rnd", "random:tiny/8@64", "encoder", 0.25), ("ceil", "ceiling", "ceiling", 0.84),
    ])  # fmt: skip
    p2 = _probe(tmp_path, "p2", [("a", a, "encoder", 0.99), ("b", b, "encoder", 0.3),
                                 ("c", c, "encoder", 0.4), ("d", d, "encoder", 0.35)])  # fmt: skip
    points, lines = learning_curve.collect([p1, p2])
    got = {(p["series"], p["step"], p["end"]): p["value"] for p in points}
    # a's end point is taken from the first probe that measured it, not the second
    assert got == {("crobo, lr 0.0005", 1100, True): 0.37,
                   ("crobo, lr 0.0005", 200, False): 0.2,
                   ("crobo, lr 0.0005, mask 0.75", 400, True): 0.3,
                   ("crobo, lr 0.0005, decoder 8x192", 1100, True): 0.4,
                   ("crobo, lr 0.0005, source crop 1-1", 1100, True): 0.35}  # fmt: skip
    assert lines == {"random": 0.25, "ceiling": 0.84}
    out = tmp_path / "curve.png"
    assert learning_curve.main([str(p1), str(p2), "--out", str(out)]) == 0
    assert out.stat().st_size > 1000
    assert "1100  yes         0.370" in capsys.readouterr().out


def test_a_missing_probe_folder_is_named(tmp_path, capsys):
    with pytest.raises(SystemExit):
        learning_curve.main([str(tmp_path / "nope"), "--out", str(tmp_path / "x.png")])
    assert "no results.json in:" in capsys.readouterr().err
