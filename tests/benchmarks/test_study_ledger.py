"""The family study's ledger and stages: entries round-trip under their key; a stale or broken
entry is refused with its path named, and left on disk as it was; a stage's output is served
only to the recipe that made it, and output of another recipe is moved aside and made again."""

import json
import sys
from dataclasses import replace

import pytest
from conftest import REPO

sys.path.insert(0, str(REPO / "benchmarks"))
from study_plan import Scale, run_recipe, study_runs  # noqa: E402
from study_stages import Ledger, Progress, recipe_key, shown, stage  # noqa: E402


def test_ledger_round_trip_and_seconds(tmp_path):
    ledger = Ledger(tmp_path / "runs")
    assert ledger.get("crobo_cpu_s0", "k") is None and ledger.seconds() == 0.0
    ledger.put("crobo_cpu_s0", "k", {"positions_r2": 0.5}, 120.0)
    ledger.put("controls", "c", {"ceiling": {}}, 30.0)
    assert ledger.get("crobo_cpu_s0", "k") == {"positions_r2": 0.5}
    assert ledger.seconds() == 150.0


def test_median_seconds_of_named_entries(tmp_path):
    ledger = Ledger(tmp_path)
    assert ledger.median_seconds({"a"}) is None
    for name, sec in (("a", 100.0), ("b", 1000.0), ("c", 1200.0), ("controls", 5000.0)):
        ledger.put(name, "k", {}, sec)
    assert ledger.median_seconds({"a", "b", "c"}) == 1000.0  # a resumed run (100 s) barely counts
    assert ledger.median_seconds({"a", "b"}) == 550.0
    assert ledger.median_seconds({"controls", "missing"}) == 5000.0
    assert ledger.names() == {"a", "b", "c", "controls"}


def test_eta_sums_each_kind_of_stage_at_its_own_pace(capsys):
    # 2 render stages, 12 run stages (2 runs of 6) with a ledger prior of 200 s a run stage
    # from two runs measured earlier (12 stages)
    progress = Progress(totals={"data": 2, "run": 12}, prior={"run": (200.0, 12)})
    progress.begin("data")
    progress.stage("render pre", 1200.0)  # one slow render must not make every run stage slow
    assert progress.eta() == 1200.0 + 12 * 200.0
    progress.ledger("data", 1)
    progress.begin("run")
    progress.ledger("a_s0", 6)  # done in an earlier run of the command: no time of its own
    assert progress.eta() == 6 * 200.0
    # measured now: one long stage joins the prior's 12 instead of pricing the 5 short ones left
    progress.stage("b_s0: pre-train", 600.0)
    assert progress.eta() == pytest.approx(5 * (600.0 + 12 * 200.0) / 13)
    line = capsys.readouterr().out.strip().splitlines()[-1]
    assert line.startswith("[study 9/14] b_s0: pre-train: 10.0 min") and "ETA 0.32 h" in line
    for name in ("probe", "gain", "curvature", "curvature iscc", "bc"):
        progress.stage(f"b_s0: {name}", 20.0)
    assert progress.eta() == 0.0
    with pytest.raises(ValueError, match="controls"):
        progress.begin("controls")


def test_recipe_key_depends_on_every_part():
    base = recipe_key(scale={"seeds": 3}, preset="crobo_cpu", overrides=("a=1",), seed=0)
    assert base == recipe_key(scale={"seeds": 3}, preset="crobo_cpu", overrides=["a=1"], seed=0)
    assert base != recipe_key(scale={"seeds": 3}, preset="crobo_cpu", overrides=("a=1",), seed=1)
    assert base != recipe_key(scale={"seeds": 2}, preset="crobo_cpu", overrides=("a=1",), seed=0)


@pytest.mark.parametrize("text", ["{not json", '{"metrics": {}}', "[1, 2]"])
def test_broken_entry_is_refused_and_kept(tmp_path, text):
    path = tmp_path / "mae_s1.json"
    path.write_text(text)
    with pytest.raises(SystemExit, match="mae_s1.json.*unreadable"):
        Ledger(tmp_path).get("mae_s1", "k")
    assert path.read_text() == text


def test_entry_under_another_key_is_refused(tmp_path):
    Ledger(tmp_path).put("mae_s1", "old", {"positions_r2": 0.1}, 1.0)
    before = (tmp_path / "mae_s1.json").read_text()
    with pytest.raises(SystemExit, match="recipe key old.*delete the entry"):
        Ledger(tmp_path).get("mae_s1", "new")
    assert json.loads((tmp_path / "mae_s1.json").read_text()) == json.loads(before)


def test_printed_commands_cut_long_video_lists():
    videos = [f"data/v{i:03d}.mp4" for i in range(128)]
    line = shown(["eval", "recon", "--videos", *videos, "--out", "r", "--force"])
    assert line == (
        "eval recon --videos data/v000.mp4 data/v001.mp4 data/v002.mp4 ... (125 more) "
        "--out r --force"
    )
    short = ["eval", "straightness", "--videos", "a.mp4", "b.mp4", "--frames", "24"]
    assert shown(short) == " ".join(short)


def _work(calls, name, out, made_by=1):
    """A stage's work: note the call, write its output folder and done file."""

    def work():
        calls.append(name)
        out.mkdir(parents=True, exist_ok=True)
        (out / "results.json").write_text(json.dumps({"made_by": made_by}))

    return work


def _run_stages(work_dir, recipes, calls, made_by):
    """Pre-train and probe stages of each run, as measure_run lays them out."""
    progress = Progress(totals={"run": 2 * len(recipes)})
    got = {}
    for name, recipe in recipes.items():
        root = work_dir / name
        for part in ("pretrain", "probe"):
            got[name, part] = stage(
                progress, f"{name}: {part}", root / part / "results.json",
                _work(calls, f"{name}: {part}", root / part, made_by),
                {**recipe, "measure": [part]}, made=root / part,
            )["made_by"]  # fmt: skip
    return got


def test_a_changed_recipe_reruns_only_its_methods_stages(tmp_path, capsys):
    scale = Scale()
    runs = {r.method: r for r in study_runs(["crobo_cpu", "mae"], 1, 1, scale.max_gap)}
    recipes = {m: run_recipe(r, scale) for m, r in runs.items()}
    calls: list[str] = []
    _run_stages(tmp_path, recipes, calls, made_by="first")
    assert len(calls) == 4 and (tmp_path / "mae" / "pretrain.recipe.json").exists()
    calls.clear()
    got = _run_stages(tmp_path, recipes, calls, made_by="second")
    assert calls == [] and set(got.values()) == {"first"}  # the same recipes: served from disk
    # One override of MAE's changes: its two stages run again, CroBo's are reused.
    old_key = recipe_key(**{**recipes["mae"], "measure": ["pretrain"]})
    mae = runs["mae"]
    recipes["mae"] = run_recipe(
        replace(mae, overrides=(*mae.overrides, "model.mask_ratio=0.8")), scale
    )
    capsys.readouterr()
    got = _run_stages(tmp_path, recipes, calls, made_by="third")
    assert calls == ["mae: pretrain", "mae: probe"]
    assert got == {("crobo_cpu", "pretrain"): "first", ("crobo_cpu", "probe"): "first",
                   ("mae", "pretrain"): "third", ("mae", "probe"): "third"}  # fmt: skip
    out = capsys.readouterr().out
    assert "mae: pretrain: made by another recipe (config.model.mask_ratio 0.75 -> 0.8)" in out
    stale = tmp_path / "mae" / f"pretrain.stale-{old_key}"
    assert json.loads((stale / "results.json").read_text()) == {"made_by": "first"}  # kept


def test_output_without_a_recorded_recipe_is_moved_aside_and_made_again(tmp_path, capsys):
    out = tmp_path / "probe"
    out.mkdir()
    (out / "results.json").write_text('{"old": true}')  # made before recipes were kept
    calls: list[str] = []
    progress = Progress(totals={"run": 1})
    got = stage(progress, "probe", out / "results.json", _work(calls, "probe", out), {"a": 1},
                made=out)  # fmt: skip
    assert calls == ["probe"] and got == {"made_by": 1}
    assert json.loads((tmp_path / "probe.stale-unrecorded" / "results.json").read_text()) == {
        "old": True
    }
    assert "no recipe is recorded" in capsys.readouterr().out


def test_a_stopped_stage_of_the_same_recipe_keeps_its_partial_output(tmp_path):
    """A pre-training killed part-way (its recipe recorded, no done file) resumes in place; of
    another recipe, its folder is moved aside first and the run starts afresh."""
    pre, done = tmp_path / "pretrain", tmp_path / "pretrain.json"
    progress = Progress(totals={"run": 3})
    seen = []

    def killed():
        pre.mkdir()
        (pre / "last.pt").write_text("step 200")
        raise KeyboardInterrupt

    def pretrain():
        seen.append((pre / "last.pt").read_text() if (pre / "last.pt").exists() else None)
        pre.mkdir(exist_ok=True)
        done.write_text("{}")

    with pytest.raises(KeyboardInterrupt):
        stage(progress, "pre-train", done, killed, {"lr": 1}, made=pre)
    stage(progress, "pre-train", done, pretrain, {"lr": 1}, made=pre)
    assert seen == ["step 200"]  # resumed from the checkpoint of its own recipe
    done.unlink()
    (pre / "last.pt").write_text("step 400")
    stage(progress, "pre-train", done, pretrain, {"lr": 2}, made=pre)
    assert seen == ["step 200", None]  # another recipe: a fresh folder
    stale = tmp_path / f"pretrain.stale-{recipe_key(lr=1)}"
    assert (stale / "last.pt").read_text() == "step 400"
    assert (tmp_path / f"pretrain.stale-{recipe_key(lr=1)}.recipe.json").exists()


def test_a_setting_added_since_is_named_and_can_be_taken_as_measured(tmp_path, capsys):
    """A config field added to crobo changes every resolved recipe: the entry is refused with
    the new setting named, and `rekey` takes it as what the entry measured; a changed setting it
    refuses, leaving the entry as it was."""
    ledger = Ledger(tmp_path)
    old = {"config": {"lr": 1, "views": {"target": "crop"}}, "seed": 0}
    ledger.put("crobo_cpu_s0", recipe_key(**old), {"positions_r2": 0.36}, 60.0, old)
    grown = {**old, "config": {**old["config"], "views": {"target": "crop", "mode": "box"}}}
    with pytest.raises(SystemExit, match=r'new settings: config.views.mode = "box".*--rekey'):
        ledger.get("crobo_cpu_s0", recipe_key(**grown), grown)
    changed = {**grown, "config": {**grown["config"], "lr": 2}}
    before = (tmp_path / "crobo_cpu_s0.json").read_text()
    with pytest.raises(SystemExit, match=r"cannot be re-keyed \(changed: config.lr 1 -> 2"):
        ledger.rekey("crobo_cpu_s0", changed)
    assert (tmp_path / "crobo_cpu_s0.json").read_text() == before
    assert ledger.rekey("crobo_cpu_s0", grown) == ['config.views.mode = "box"']
    assert ledger.get("crobo_cpu_s0", recipe_key(**grown), grown) == {"positions_r2": 0.36}
    entry = json.loads((tmp_path / "crobo_cpu_s0.json").read_text())
    assert entry["legacy_key"] == recipe_key(**old) and entry["recipe"]["config"] == grown["config"]
    assert ledger.rekey("crobo_cpu_s0", grown) is None  # already under this key
    ledger.put("mae_s0", "k", {}, 1.0)  # no recipe kept: nothing to compare, nothing re-keyed
    with pytest.raises(SystemExit, match="keeps no recipe"):
        ledger.rekey("mae_s0", grown)
