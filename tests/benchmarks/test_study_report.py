"""The family study's report: the orderings' verdicts, the gain-against-positions section and
its figure."""

import sys

from conftest import REPO

sys.path.insert(0, str(REPO / "benchmarks"))
from study_orderings import difference, difference_text, over_seeds, verdict  # noqa: E402
from study_plan import Scale, run_summary, study_runs  # noqa: E402
from study_report import gain_vs_positions, write_report  # noqa: E402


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


def _seeds(key, *values, first=0):
    return [{"seed": first + i, key: v} for i, v in enumerate(values)]


def test_verdict_names_the_order_measured_when_a_claim_fails():
    claim, pos = ("mask95", "mask90", "mask75"), "positions_r2"
    apart = {"mask95": _seeds(pos, 0.50, 0.51), "mask90": _seeds(pos, 0.40, 0.41),
             "mask75": _seeds(pos, 0.30, 0.31)}  # fmt: skip
    assert verdict(apart, pos, claim, higher=True)["verdict"] == "holds"
    near = {**apart, "mask90": _seeds(pos, 0.30, 0.50)}  # differences of 0.20 and 0.01
    assert verdict(near, pos, claim, higher=True)["verdict"] == "in order, not apart"
    reversed_ = {"mask95": _seeds(pos, 0.33, 0.33), "mask90": _seeds(pos, 0.30, 0.42),
                 "mask75": _seeds(pos, 0.38, 0.38)}  # fmt: skip
    assert verdict(reversed_, pos, claim, higher=True)["verdict"] == (
        "does not hold: CroBo mask 75% > CroBo mask 90% > CroBo mask 95%, not apart"
    )
    # lower is better (curvature): the measured order is listed from the lowest
    curve = "curvature_deg"
    curved = {"crobo_cpu": _seeds(curve, 80.0, 81.0), "mae": _seeds(curve, 75.0, 76.0)}
    got = verdict(curved, curve, ("crobo_cpu", "mae"), higher=False)
    assert got["verdict"] == "does not hold: MAE < CroBo (Crop), apart"
    ((a, b, d),) = got["differences"]
    assert (a, b, d["paired"], d["mean"]) == ("mae", "crobo_cpu", True, -5.0)
    one = {"crobo_cpu": _seeds(curve, 70.0), "mae": _seeds(curve, 75.0, 76.0)}
    assert verdict(one, curve, ("crobo_cpu", "mae"), higher=False)["verdict"] == (
        "in order (one seed: no interval)"
    )
    assert verdict({"mae": _seeds(pos, 1.0)}, pos, ("crobo_cpu", "mae"), True)["verdict"] == (
        "not measured"
    )


def test_methods_sharing_seeds_are_compared_by_their_per_seed_differences():
    """The same seeds train every method from one initialisation on one clip order: MAE beats
    CroBo by 0.010 +- 0.002 on each seed while the seeds themselves spread by 0.05, so the
    methods' intervals over seeds overlap and the paired interval stays clear of 0."""
    pos = "positions_r2"
    runs = {"mae": _seeds(pos, 0.310, 0.412, 0.358), "crobo_cpu": _seeds(pos, 0.300, 0.400, 0.350)}
    a, b = over_seeds(runs["mae"], pos), over_seeds(runs["crobo_cpu"], pos)
    assert a["mean"] - a["ci95"] < b["mean"] + b["ci95"]  # unpaired: the intervals overlap
    d = difference(runs["mae"], runs["crobo_cpu"], pos)
    assert d["paired"] and d["n"] == 3 and abs(d["mean"] - 0.010) < 1e-12
    # t(2) = 4.303 times the differences' sd (0.002) over sqrt(3): [0.0050, 0.0150]
    assert abs(d["lo"] - (0.010 - 4.3027 * 0.002 / 3**0.5)) < 1e-4 and d["lo"] > 0
    claim = ("crobo_cpu", "mae")
    got = verdict(runs, pos, claim, higher=True)
    assert got["verdict"] == "does not hold: MAE > CroBo (Crop), apart"
    assert difference_text(*got["differences"][0], ".3f") == (
        "MAE − CroBo (Crop) +0.010 [+0.005, +0.015], paired over 3 seeds"
    )
    # runs on other seeds share nothing to pair: their own intervals decide, which overlap here
    apart_seeds = {"mae": runs["mae"], "crobo_cpu": _seeds(pos, 0.30, 0.40, 0.35, first=3)}
    got = verdict(apart_seeds, pos, claim, higher=True)
    assert got["verdict"] == "does not hold: MAE > CroBo (Crop), not apart"
    assert "unpaired: 0.360 ± 0.127 (3 seeds) against 0.350" in difference_text(
        *got["differences"][0], ".3f"
    )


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


def test_the_page_states_each_methods_mask_gap_and_compute(tmp_path):
    scale = Scale()
    runs = study_runs(["crobo_cpu", "mae", "siammae", "mask95"], 1, 1, scale.max_gap)
    study = _study({r.method: [_run(0, 0.1, 0.3)] for r in runs})
    study["what_ran"] = {r.method: run_summary(r, scale) for r in runs}
    mae, crobo = study["what_ran"]["mae"], study["what_ran"]["crobo_cpu"]
    assert mae["pairs"] == crobo["pairs"] == 64 * 1100  # equal view pairs...
    assert 0.35 < mae["flops_per_pair"] / crobo["flops_per_pair"] < 0.45  # ...not equal FLOPs
    page = write_report(study, tmp_path, 0.0).read_text()
    assert "| MAE | 16 of 64 (75%; nominal 75%) | visible_int | - | 64 x 1,100 = 70,400 |" in page
    text = " ".join(page.split())  # the paragraph as read, not as wrapped
    assert 'left 7 of 64 visible at "90%" (89.06% masked) and 4 of 64 visible at "95%" ' in text
    assert "SiamMAE: 4-48 frames become [1, 3]" in text and "not at equal compute" in text
    assert "from 0.41x CroBo's (MAE) to 1.05x (SiamMAE)" in text
