"""The family study's report: the orderings' verdicts, the gain-against-positions section and
its figure."""

import sys

from conftest import REPO

sys.path.insert(0, str(REPO / "benchmarks"))
from study_report import gain_vs_positions, verdict, write_report  # noqa: E402


def _run(seed, gain, pos):
    return {"seed": seed, "context_gain": gain, "context_gain_ci95": [gain - 0.01, gain + 0.01],
            "positions_r2": pos, "positions_r2_ci95": [pos - 0.02, pos + 0.02],
            "bc": {"reacher/easy": 1.0, "sdoor_open": 0.0}}  # fmt: skip


def _study(runs):
    return {
        "recipe": {"preset": "crobo_cpu", "overrides": [], "pre_videos": 3, "pre_frames": 2,
                   "size": 32, "probe_videos": 4, "curve_videos": 1, "scale": {}, "machine": "x"},
        "controls": {"random": {"positions_r2": 0.1}, "pixels": {"positions_r2": 0.12}},
        "runs": runs, "results_file": "r.json", "pending": [],
    }  # fmt: skip


def test_gain_against_positions_ranks_only_cls_bottleneck_runs(tmp_path):
    runs = {
        "crobo_cpu": [_run(0, 0.10, 0.37), _run(1, 0.09, 0.35)],
        "time": [_run(0, 0.21, 0.26)],
        "mask75": [_run(0, 0.05, 0.39)],
        "siammae": [_run(0, 0.50, 0.36)],  # the whole source view's gain: left out
        "mae": [{**_run(0, 0.0, 0.41), "context_gain": None}],  # no source view: left out
    }
    g = gain_vs_positions(_study(runs))
    assert sorted((m, s) for m, s, _, _ in g["points"]) == [
        ("crobo_cpu", 0), ("crobo_cpu", 1), ("mask75", 0), ("time", 0)]  # fmt: skip
    # gains 0.10, 0.09, 0.21, 0.05 against positions 0.37, 0.35, 0.26, 0.39: ranks 3 2 4 1 vs
    # 3 2 1 4 -> rho = 1 - 6 * (0 + 0 + 9 + 9) / (4 * 15) = -0.8; all 24 pairings enumerated
    assert abs(g["rho"] + 0.8) < 1e-9
    assert abs(g["p"] - 8 / 24) < 1e-9  # |rho| >= 0.8 in 8 of the 24 pairings
    page = write_report(_study(runs), tmp_path, 0.0).read_text()
    assert "rho = -0.80" in page and "over the 4 runs" in page
    assert (tmp_path / "study_gain_positions.png").stat().st_size > 1000


def test_too_few_runs_say_so_and_draw_nothing(tmp_path):
    runs = {"crobo_cpu": [_run(0, 0.10, 0.37)], "time": [_run(0, 0.2, 0.3)]}
    assert gain_vs_positions(_study(runs))["rho"] is None
    page = write_report(_study(runs), tmp_path, 0.0).read_text()
    assert "needs 3 or more" in page and not (tmp_path / "study_gain_positions.png").exists()


def _stats(**means):
    return {m: {"mean": v[0], "ci95": v[1], "n": 2} for m, v in means.items()}


def test_verdict_names_the_order_measured_when_a_claim_fails():
    claim = ("mask95", "mask90", "mask75")
    apart = _stats(mask95=(0.5, 0.01), mask90=(0.4, 0.01), mask75=(0.3, 0.01))
    assert verdict(apart, claim, higher=True) == "holds"
    near = _stats(mask95=(0.5, 0.1), mask90=(0.4, 0.1), mask75=(0.3, 0.01))
    assert verdict(near, claim, higher=True) == "in order, intervals overlap"
    reversed_ = _stats(mask95=(0.33, 0.01), mask90=(0.36, 0.2), mask75=(0.38, 0.01))
    assert verdict(reversed_, claim, higher=True) == (
        "does not hold: CroBo mask 75% > CroBo mask 90% > CroBo mask 95%, intervals overlap"
    )
    # lower is better (curvature): the measured order is listed from the lowest
    curved = _stats(crobo_cpu=(80.0, 1.0), mae=(75.0, 1.0))
    assert verdict(curved, ("crobo_cpu", "mae"), higher=False) == (
        "does not hold: MAE < CroBo (Crop), intervals apart"
    )
    one = _stats(crobo_cpu=(70.0, None), mae=(75.0, 1.0))
    assert verdict(one, ("crobo_cpu", "mae"), higher=False) == "in order (one seed: no interval)"
    assert verdict(_stats(mae=(1.0, None)), ("crobo_cpu", "mae"), higher=True) == "not measured"


def test_the_scale_line_reads_as_text_and_a_complete_study_drops_so_far(tmp_path):
    runs = {"crobo_cpu": [_run(0, 0.10, 0.37)]}
    study = _study(runs)
    study["recipe"]["scale"] = {"seeds": 3, "overrides": (), "ceiling_epochs": None,
                                "bc_args": ("--budget", "quick")}  # fmt: skip
    page = write_report(study, tmp_path, 3600.0).read_text()
    assert "Scale: seeds 3, overrides none, ceiling_epochs none, bc_args --budget quick." in page
    assert "Wall time of the measurements: 1.00 h" in page
    study["pending"] = ["time_s0"]
    page = write_report(study, tmp_path, 3600.0).read_text()
    assert "Wall time of the measurements so far: 1.00 h" in page and "Part-way" in page
