"""What the LeRobot integration tests share: `.venv-lerobot`'s commands, the environment they
run in, a `lerobot-train` of crobo's policy, a row of scripts/lerobot_agreement.py, a command
that must succeed and the JSON answer a helper prints as its last line."""

import json
import os
import subprocess
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
LEROBOT_BIN = REPO / ".venv-lerobot" / "bin"


# this checkout's crobo and plugins, whatever checkout .venv-lerobot's editable installs name
SOURCES = [REPO / "src", *sorted((REPO / "plugins").glob("lerobot_*/src"))]
AGREEMENT = REPO / "scripts" / "lerobot_agreement.py"


def lerobot_env(tmp_path: Path) -> dict:
    """Offline, a LeRobot home of the test's own, headless MuJoCo, and this checkout's crobo and
    plugins first on the path (not this process's PYTHONPATH: the other environment has its own
    packages)."""
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "HF_LEROBOT_HOME": str(tmp_path / "home")}
    env.setdefault("MUJOCO_GL", "egl")
    env["PYTHONPATH"] = os.pathsep.join(str(p) for p in SOURCES)
    return env


def agreement_row(tmp_path: Path, *args: str) -> dict:
    """One row of scripts/lerobot_agreement.py (demos, export, lerobot-train, lerobot-eval,
    crobo's rollout) in tmp_path/agreement: its row.json."""
    cmd = [
        str(LEROBOT_BIN / "python"),
        str(AGREEMENT),
        "row",
        "--cache",
        str(tmp_path / "agreement"),
    ]
    proc = run([*cmd, *args], lerobot_env(tmp_path), timeout=1800)
    row = Path(proc.stdout.strip().splitlines()[-1].removeprefix("row: "))
    return json.loads(row.read_text())


def train_command(root: Path, out: Path, repo_id: str, steps: int, batch: int, *extra: str):
    """`lerobot-train` of crobo's policy on a random ViT-Ti/16 at 64 px, on the CPU, no hub, no
    wandb, one checkpoint at the end."""
    return [
        str(LEROBOT_BIN / "lerobot-train"),
        "--policy.type=crobo",
        "--policy.encoder=random:tiny/16@64",
        "--policy.device=cpu",
        "--policy.push_to_hub=false",
        f"--dataset.repo_id={repo_id}",
        f"--dataset.root={root}",
        f"--output_dir={out}",
        f"--steps={steps}",
        f"--batch_size={batch}",
        *extra,
        f"--save_freq={steps}",
        "--num_workers=0",
        "--wandb.enable=false",
    ]


def run(cmd: list[str], env: dict, timeout: int = 900) -> subprocess.CompletedProcess:
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=timeout)
    assert proc.returncode == 0, f"{' '.join(cmd[:3])} failed:\n{proc.stderr[-4000:]}"
    return proc


def last_json(proc: subprocess.CompletedProcess) -> dict:
    """The helper's answer: the last line it printed to stdout."""
    return json.loads(proc.stdout.strip().splitlines()[-1])
