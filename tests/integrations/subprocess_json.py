"""Running the integration helpers in another environment: a command that must succeed, and
the JSON answer a helper prints as its last line."""

import json
import subprocess


def run(cmd: list[str], env: dict, timeout: int = 900) -> subprocess.CompletedProcess:
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=timeout)
    assert proc.returncode == 0, f"{' '.join(cmd[:3])} failed:\n{proc.stderr[-4000:]}"
    return proc


def last_json(proc: subprocess.CompletedProcess) -> dict:
    """The helper's answer: the last line it printed to stdout."""
    return json.loads(proc.stdout.strip().splitlines()[-1])
