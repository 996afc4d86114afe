import pytest
import torch

from crobo.config import RunConfig, load_config
from crobo.errors import ConfigError
from crobo.evaluation.ceiling import CeilingRecipe
from crobo.precision import resolve_precision

CPU, CUDA = torch.device("cpu"), torch.device("cuda")


def cpu_bf16(monkeypatch, amx: bool, avx512_bf16: bool) -> None:
    monkeypatch.setattr(torch.cpu, "_is_amx_tile_supported", lambda: amx)
    monkeypatch.setattr(torch.cpu, "_is_avx512_bf16_supported", lambda: avx512_bf16)


@pytest.mark.parametrize(
    ("amx", "avx", "want"),
    [(False, False, "fp32"), (True, False, "bf16"), (False, True, "bf16"), (True, True, "bf16")],
)
def test_auto_on_cpu_follows_native_bf16(monkeypatch, amx, avx, want):
    cpu_bf16(monkeypatch, amx, avx)
    got, why = resolve_precision("auto", CPU)
    assert got == want
    assert why.startswith("auto")


@pytest.mark.parametrize(("bf16", "want"), [(True, "bf16"), (False, "fp16")])
def test_auto_on_cuda_follows_the_gpu(monkeypatch, bf16, want):
    monkeypatch.setattr(torch.cuda, "is_bf16_supported", lambda *a, **k: bf16)
    assert resolve_precision("auto", CUDA)[0] == want


@pytest.mark.parametrize("explicit", ["bf16", "fp32"])
def test_explicit_precision_is_kept_on_any_cpu(monkeypatch, explicit):
    cpu_bf16(monkeypatch, False, False)
    assert resolve_precision(explicit, CPU) == (explicit, "as configured")


def test_bad_precisions_are_refused_with_the_valid_ones():
    with pytest.raises(ConfigError, match="auto, bf16, fp16, fp32"):
        resolve_precision("half", CPU)
    with pytest.raises(ConfigError, match="fp16 needs a CUDA device"):
        resolve_precision("fp16", CPU)
    with pytest.raises(ConfigError, match="run.precision 'half'"):
        RunConfig(precision="half")


def test_presets_leave_the_choice_to_the_hardware():
    assert RunConfig().precision == "auto"
    for preset in ("crobo_vits16", "crobo_cpu", "crobo_cpu96", "crobo_demo"):
        assert load_config(preset).run.precision == "auto", preset
    assert load_config("tiny_test").run.precision == "fp32"  # the tests pin fp32
    assert CeilingRecipe().precision == "auto"
    with pytest.raises(ValueError, match="auto, bf16 or fp32"):
        CeilingRecipe(precision="fp16")


def test_the_training_log_names_the_resolved_precision(tmp_path, monkeypatch, capsys, video_folder):
    """A run on a CPU without native bf16 trains in fp32 and says why."""
    from crobo.training.loop import train

    cpu_bf16(monkeypatch, False, False)
    overrides = [f"data.path={video_folder}", f"run.out_dir={tmp_path}", "run.precision=auto"]
    overrides += ["optim.epochs=1", "optim.warmup_epochs=0"]
    train(load_config("tiny_test", overrides))
    assert "fp32 (auto: the CPU has no native bf16" in capsys.readouterr().err


def test_autocast_is_none_for_fp32_and_refuses_an_unresolved_precision():
    from crobo.precision import autocast

    x = torch.randn(4, 4)
    with autocast("cpu", "fp32"):
        assert (x @ x).dtype == torch.float32
    with autocast(torch.device("cpu"), "bf16"):
        assert (x @ x).dtype == torch.bfloat16
    with pytest.raises(ConfigError, match="resolved precision"):
        autocast("cpu", "auto")


def scaler_steps(scaler, finite: list[bool]) -> None:
    """One optimiser step per entry of `finite`: a skipped (inf gradient) or a taken one."""
    p = torch.nn.Parameter(torch.ones(2))
    opt = torch.optim.SGD([p], lr=0.1)
    for ok in finite:
        scaler.scale((p * (1.0 if ok else float("inf"))).sum()).backward()
        scaler.step(opt)
        scaler.update()
        opt.zero_grad(set_to_none=True)


def test_a_loss_scaler_survives_a_weights_only_checkpoint(tmp_path):
    """Three inf steps back the scale off, two good ones advance the growth tracker; a fresh
    scaler given the saved state continues identically."""
    from crobo.precision import loss_scaler, restore_scaler, scaler_state

    used = loss_scaler("cpu", "fp16")
    scaler_steps(used, [False, False, False, True, True])
    assert used.get_scale() == 65536.0 / 8 and used.state_dict()["_growth_tracker"] == 2
    torch.save({"scaler": scaler_state(used)}, tmp_path / "c.pt")
    saved = torch.load(tmp_path / "c.pt", weights_only=True)["scaler"]

    fresh = loss_scaler(torch.device("cpu"), "fp16")
    assert restore_scaler(fresh, saved) == "loss scale 8192 restored"
    assert fresh.state_dict() == used.state_dict()
    scaler_steps(used, [True, False])
    scaler_steps(fresh, [True, False])
    assert fresh.state_dict() == used.state_dict()


def test_without_a_saved_scaler_a_resume_starts_as_before():
    from crobo.errors import CheckpointError
    from crobo.precision import loss_scaler, restore_scaler, scaler_state

    for precision in ("bf16", "fp32"):
        off = loss_scaler("cpu", precision)
        assert not off.is_enabled() and scaler_state(off) is None
        assert restore_scaler(off, None) == ""
        assert "unused" in restore_scaler(off, {"scale": 2.0})  # an fp16 run resumed in bf16
    fresh = loss_scaler("cpu", "fp16")
    assert "initial one: the checkpoint holds no scaler state" in restore_scaler(fresh, None)
    assert fresh.get_scale() == 65536.0
    with pytest.raises(CheckpointError, match="lacks growth_factor, backoff_factor"):
        restore_scaler(fresh, {"scale": 2.0, "growth_interval": 10, "_growth_tracker": 1})
